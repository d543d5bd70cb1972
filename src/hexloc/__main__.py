"""``python -m hexloc`` and the ``hexloc`` command.

``hexloc --version`` answers here, without loading the command-line machinery (typer and
rich cost more than the rest of the answer); everything else, and a version that cannot
be written, goes to :func:`hexloc.cli.main` and its error contract.
"""

from __future__ import annotations

import os
import sys


def main() -> None:
    """The console entry point."""
    if sys.argv[1:] == ["--version"]:
        import hexloc

        try:  # unbuffered: a closed or full stdout fails here, not at exit
            os.write(1, (hexloc.version_text() + "\n").encode())
            return
        except OSError:
            pass  # the command reports it in its own words
    from hexloc.cli import main as cli_main

    cli_main()


if __name__ == "__main__":
    main()
