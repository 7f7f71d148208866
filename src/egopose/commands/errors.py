"""One error style for every command: one line, one exit code, no traceback.

Every expected failure ends the process with one line on stderr::

    error: <file>[:<line>]: <what is wrong> (<what to do>)

(the file part only when a file is concerned) and an exit code:

* **2, a bad argument**: the command line cannot work as given: an unknown choice, a value a
  config's ``__post_init__`` refuses, options that do not go together, a path that does not
  exist. Nothing has been read or written yet.
* **1, bad data**: an input that exists but cannot be used (a malformed BVH, trajectory, camera
  JSON, dataset or run folder; inputs that do not fit together), or a failure while working.

Commands raise :class:`BadArgument` or :class:`BadData`; :func:`config_arguments` turns a
config's ``ValueError`` into a :class:`BadArgument` (values are validated once, in the configs);
the library's own error classes (``_DATA_ERRORS``: BVH, rig mapping, trajectory,
calibration, camera file, video, dataset, checkpoint, synthesis, inference) are bad data, with
messages that already start with ``<file>[:<line>]:``. :func:`report` maps any exception to its
``(exit code, line)`` (``None``: not an expected failure, a bug: the traceback is shown), and the
root command (:mod:`egopose.cli`) applies it to every command. ``EGOPOSE_DEBUG=1`` or
``egopose --debug ...`` re-raises expected failures too, to show where they came from.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

import typer
from typer import _click as click
from typer._click.globals import get_current_context

__all__ = [
    "EXIT_BAD_ARGUMENT",
    "EXIT_BAD_DATA",
    "BadArgument",
    "BadData",
    "CommandError",
    "config_arguments",
    "debug_requested",
    "error_line",
    "report",
]

EXIT_BAD_DATA = 1
EXIT_BAD_ARGUMENT = 2


def error_line(what: str, *, file: object = None, line: int | None = None, hint: str = "") -> str:
    """``error: <file>[:<line>]: <what> (<hint>)``, the parts given."""
    where = "" if file is None else f"{file}:" + ("" if line is None else f"{line}:") + " "
    text = what.strip().rstrip(".")
    return f"error: {where}{text}" + (f" ({hint})" if hint else "")


class CommandError(Exception):
    """An expected failure of a command: what is wrong, where, and what to do."""

    exit_code = EXIT_BAD_DATA

    def __init__(
        self, what: str, *, file: object = None, line: int | None = None, hint: str = ""
    ) -> None:
        super().__init__(what)
        self.what, self.file, self.line, self.hint = what, file, line, hint

    def line_text(self) -> str:
        return error_line(self.what, file=self.file, line=self.line, hint=self.hint)


class BadArgument(CommandError):
    """The command line cannot work as given (exit 2); the hint defaults to the command's help."""

    exit_code = EXIT_BAD_ARGUMENT

    def __init__(
        self, what: str, *, file: object = None, line: int | None = None, hint: str = ""
    ) -> None:
        super().__init__(what, file=file, line=line, hint=hint or _help_hint())


class BadData(CommandError):
    """An input that exists but cannot be used, or a failure while working (exit 1)."""

    exit_code = EXIT_BAD_DATA


@contextmanager
def config_arguments() -> Iterator[None]:
    """Build configs inside: a ``ValueError`` from their ``__post_init__`` is a bad argument."""
    try:
        yield
    except ValueError as exc:
        raise BadArgument(str(exc)) from exc


def debug_requested() -> bool:
    """Whether ``EGOPOSE_DEBUG`` asks for tracebacks of expected failures."""
    return os.environ.get("EGOPOSE_DEBUG", "").strip().lower() not in ("", "0", "false", "no")


def _help_hint(ctx: click.Context | None = None) -> str:
    ctx = ctx or get_current_context(silent=True)
    return f"see '{ctx.command_path} --help'" if ctx is not None else "see 'egopose --help'"


_DATA_ERRORS = (
    ("egopose.skeleton", "BVHError", "docs/skeleton.md describes what the reader accepts"),
    ("egopose.skeleton", "AsfAmcError", "docs/skeleton.md describes what the reader accepts"),
    ("egopose.skeleton", "RigMappingError", "pass --rig or --mapping"),
    ("egopose.device", "TrajectoryError", "check --format; docs/trajectories.md"),
    ("egopose.device", "CalibrationError", "see docs/trajectories.md"),
    ("egopose.device", "CameraFileError", "docs/runtime.md describes the camera JSON"),
    ("egopose.device", "VideoError", "check that OpenCV/FFmpeg can play the video"),
    ("egopose.data.manifest", "DamagedSequenceError", ""),  # its message says what to do
    ("egopose.data.manifest", "DatasetError", "give a folder written by 'egopose synth'"),
    ("egopose.runs", "CheckpointError", "give a run written by 'egopose train'"),
    ("egopose.synthesis.dataset", "SynthError", ""),
    ("egopose.runtime.infer", "InferError", ""),
)
"""The library's error classes (bad data) by module and name, with what to do about each."""


def _data_error_hint(exc: BaseException) -> str | None:
    """The hint of ``exc``'s library error class, ``None`` if it is none of them. The modules are
    imported only here, on failure, and one that does not import is skipped."""
    import importlib

    for module, name, hint in _DATA_ERRORS:
        try:
            cls = getattr(importlib.import_module(module), name, None)
        except ImportError:
            continue
        if isinstance(cls, type) and isinstance(exc, cls):
            return hint
    return None


def report(exc: BaseException) -> tuple[int, str] | None:
    """``(exit code, error line)`` of an expected failure; ``None`` for anything else (a bug)."""
    if isinstance(exc, CommandError):
        return exc.exit_code, exc.line_text()
    if isinstance(exc, click.exceptions.UsageError):
        what = exc.format_message().replace("Value error, ", "")  # pydantic's prefix (Literal)
        what = what[:1].lower() + what[1:]
        return EXIT_BAD_ARGUMENT, error_line(what, hint=_help_hint(exc.ctx))
    if isinstance(exc, click.exceptions.ClickException):
        return exc.exit_code, error_line(exc.format_message())
    if isinstance(exc, typer.Abort):
        if isinstance(exc.__cause__, EOFError):  # click takes any EOFError for a user's abort
            what = f"a file ends early ({exc.__cause__ or 'EOFError'})"
            return EXIT_BAD_DATA, error_line(what, hint="rerun with --debug to see which")
        return EXIT_BAD_DATA, error_line("aborted")
    if isinstance(exc, FileNotFoundError):
        name = exc.filename if exc.filename is not None else ""
        return EXIT_BAD_ARGUMENT, error_line("no such file or folder", file=name or None)
    if isinstance(exc, OSError) and exc.filename is not None:
        return EXIT_BAD_DATA, error_line(exc.strerror or str(exc), file=exc.filename)
    hint = _data_error_hint(exc)
    if hint is not None:
        return EXIT_BAD_DATA, error_line(str(exc), hint=hint)
    if isinstance(exc, ValueError):
        return EXIT_BAD_DATA, error_line(str(exc))
    return None
