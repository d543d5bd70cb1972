"""The ``hexloc`` command."""


def main() -> None:  # replaced by the typer app
    pass
