"""The ``egopose`` command line. Each subcommand group lives in its own module under
``egopose.commands`` and is mounted here; ``egopose --help`` lists them.
"""

from __future__ import annotations

import typer

from egopose import __version__

app = typer.Typer(
    name="egopose",
    help="Egocentric body and head pose from a front-facing head-mounted fisheye camera.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"egopose {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Egocentric body and head pose from a front-facing head-mounted fisheye camera."""


def _mount() -> None:
    from egopose.commands import register_all

    register_all(app)


_mount()


def main() -> None:
    app()


if __name__ == "__main__":
    main()
