"""The ``egopose`` command line. Each subcommand group lives in its own module under
``egopose.commands`` (the demo in :mod:`egopose.demo`) and is mounted here; ``egopose --help``
lists them, docs/cli.md holds the one vocabulary of their options.

The root command runs every subcommand under the one error style of
:mod:`egopose.commands.errors`: an expected failure prints ``error: <file>[:<line>]: <what> (<what
to do>)`` and exits 2 (bad argument) or 1 (bad data), without a traceback unless ``--debug`` or
``EGOPOSE_DEBUG=1`` asks for it.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

import typer
from typer import _click as click
from typer.core import TyperGroup

from egopose import __version__
from egopose.commands.errors import debug_requested, report

_state = {"debug": False}


class _Root(TyperGroup):
    """The root group: runs the command in non-standalone mode and reports its failure once."""

    def main(  # type: ignore[override]
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        **extra: Any,
    ) -> Any:
        prog_name = prog_name or "egopose"
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, False, **extra)
        _state["debug"] = debug_requested()
        try:
            rv = super().main(args, prog_name, complete_var, False, **extra)
        except click.exceptions.NoArgsIsHelpError as exc:
            exc.show()  # a group called without a subcommand: its help
            sys.exit(exc.exit_code)
        except Exception as exc:
            mapped = report(exc)
            usage = isinstance(exc, click.exceptions.UsageError)
            if mapped is None or (_state["debug"] and not usage):
                raise
            code, line = mapped
            typer.echo(line, err=True)
            sys.exit(code)
        sys.exit(rv if isinstance(rv, int) else 0)


app = typer.Typer(
    name="egopose",
    cls=_Root,
    help="Egocentric body and head pose from a front-facing head-mounted fisheye camera.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> bool:
    # An option callback's return value becomes the option's value: hand ``value`` back.
    if value:
        typer.echo(f"egopose {__version__}")
        raise typer.Exit()
    return value


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
    debug: bool = typer.Option(
        False, "--debug", help="Show the traceback of an expected failure (or EGOPOSE_DEBUG=1)."
    ),
) -> None:
    """Egocentric body and head pose from a front-facing head-mounted fisheye camera."""
    _state["debug"] = _state["debug"] or debug


def _mount() -> None:
    from egopose.commands import register_all
    from egopose.demo import register as register_demo

    register_all(app)
    register_demo(app)


_mount()


def main() -> None:
    app()


if __name__ == "__main__":
    main()
