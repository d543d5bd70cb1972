"""How the ``hexloc`` command ends: one error line and an exit code per failure.

The contract is the one in :mod:`hexloc.cli`'s docstring: a user's mistake exits with 2, a
failure while running with 1 (naming the path, with a hint to resume if chunks are kept),
Ctrl-C with 130 and SIGTERM with 143.
"""

from __future__ import annotations

import errno
import os
import signal
import sys
from pathlib import Path

from rich.text import Text

from hexloc._cli_output import UserError, _state, console


def _on_sigterm(signum: int, frame: object) -> None:
    if os.getpid() != _state.get("pid"):
        # A forked worker inherited this handler: die quietly, as SIGTERM means.
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTERM)
        return
    _state["signal"] = "SIGTERM"
    raise KeyboardInterrupt


def _one_line(msg: object) -> str:
    return " ".join(str(msg).split())


def _error(msg: object) -> None:
    """Print ``hexloc: error: <msg>`` as one line on stderr (no markup, no emoji)."""
    line = Text.assemble(("hexloc: error:", "red"), " ", _one_line(msg))
    console.print(line, soft_wrap=True, highlight=False)


def _os_error_message(err: OSError) -> str:
    """``<path>: <what> [ERRNO]``, with the path the command was writing if the error has
    none (unless it was the standard output that failed), and what to do about the common
    faults."""
    path = err.filename or (None if _state.get("stdout_failed") else _state["path"])
    what = err.strerror or _one_line(err) or type(err).__name__
    code = errno.errorcode.get(err.errno or 0, "")
    if path is None:  # no file involved: the output itself (a full or closed stdout)
        return f"cannot write the output: {what}" + (f" [{code}]" if code else "")
    msg = f"{path}: {what}" + (f" [{code}]" if code else "")
    if err.filename2:
        msg += f" (with {err.filename2})"
    if _state["running"]:
        hints = {
            errno.ENOSPC: "free some space",
            errno.EDQUOT: "free some space",
            errno.EROFS: "choose a writable folder",
            errno.EACCES: "choose a folder you may write to",
            errno.EPERM: "choose a folder you may write to",
        }
        hint = hints.get(err.errno or 0)
        if hint:
            msg += f"; {hint}"
    return msg


def _resumable_hint() -> str:
    """``; N stored chunks are kept, ...`` if the interrupted run stored any."""
    from hexloc.experiment.store import RunStore, StoreError

    path = _state["path"]
    if not (_state["running"] and isinstance(path, Path)):
        return ""
    if _state.get("complete"):
        return f"; the run is complete in {path}"
    try:
        chunks = RunStore(path).records()
    except (OSError, ValueError, StoreError):
        return ""
    if not chunks:
        return ""
    n = len(chunks)
    return f"; {n} stored chunk{'s' if n > 1 else ''} kept, rerun with --resume --out {path}"


def _interrupted() -> int:
    sig = _state["signal"] or "SIGINT"
    _error(f"interrupted by {sig}{_resumable_hint()}")
    return 143 if sig == "SIGTERM" else 130


def _dispatch(app, argv: list[str] | None) -> int:
    """Run the command line of the typer ``app``; the exit code, after at most one error
    line."""
    try:  # typer >= 0.2x vendors click
        from typer._click import exceptions as click_exc
    except ImportError:  # pragma: no cover - older typer on the click package
        from click import exceptions as click_exc

    from hexloc.errors import ConfigError

    debug = bool(os.environ.get("HEXLOC_DEBUG"))
    try:
        rv = app(args=argv, prog_name="hexloc", standalone_mode=False)
    except click_exc.NoArgsIsHelpError as err:
        print(err.ctx.get_help() if err.ctx else "")
        return 0
    except click_exc.UsageError as err:
        hint = f" (see '{err.ctx.command_path} --help')" if err.ctx else ""
        _error(err.format_message() + hint)
        return 2
    except click_exc.ClickException as err:
        _error(err.format_message())
        return 2
    except (getattr(click_exc, "Abort", KeyboardInterrupt), KeyboardInterrupt):
        return _interrupted()
    except SystemError as err:
        # Ctrl-C or SIGTERM while a compiled kernel ran: the handler's KeyboardInterrupt
        # surfaces when the kernel returns, as the cause of a SystemError
        if isinstance(err.__cause__, KeyboardInterrupt) and not debug:
            return _interrupted()
        raise
    except (ConfigError, UserError) as err:
        if debug:
            raise
        _error(err)
        return 2
    except MemoryError:
        if debug:
            raise
        _error(f"{_state['path'] or 'hexloc'}: out of memory{_resumable_hint()}")
        return 1
    except OSError as err:
        if debug:
            raise
        _error(_os_error_message(err) + _resumable_hint())
        return 1 if _state["running"] else 2
    except ValueError as err:
        if debug:
            raise
        from hexloc.plugins import PluginError

        if isinstance(err, PluginError) and int(_state.get("verbosity") or 0) > 0:
            import traceback

            traceback.print_exception(err, file=sys.stderr)  # where in the plugin
        _error(f"{err}{_resumable_hint()}")
        return 1 if _state["running"] else 2
    if rv == 130:  # typer turns a KeyboardInterrupt (Ctrl-C, SIGTERM) into exit code 130
        return _interrupted()
    return rv if isinstance(rv, int) else 0
