"""Output paths checked before any work starts: one check for every command that writes.

A command's ``--out`` (a folder, or a file such as a PNG or a JSON report) is checked first, so
a bad one fails in a second with one line, not after minutes of work or with a traceback:

* a folder is wanted and the path is a file (or the other way round);
* the path (or a folder on its way) cannot be created because something on the way is a file;
* the path, or the nearest folder above it that exists, is not writable.

Each is a :class:`~egopose.commands.errors.BadArgument` (exit 2) naming the option and the path.
Nothing is created here: the commands create their outputs as they always did (the writes
themselves are atomic, :mod:`egopose.atomic`, so a full disk or a kill leaves the previous
outputs whole); :func:`write_failures` turns a full disk (or a read-only or over-quota one) met
while writing into one line that names the file and says what is still intact (exit 1).
"""

from __future__ import annotations

import errno
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from egopose.commands.errors import BadArgument, BadData

__all__ = ["check_output_dir", "check_output_file", "write_failures"]

_WRITE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS})


def _writable_ancestor(path: Path, option: str) -> None:
    """The nearest existing folder above ``path`` must be a writable folder."""
    for parent in path.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise BadArgument(
                    f"{option} {path}: cannot be created, {parent} is a file, not a folder"
                )
            if not os.access(parent, os.W_OK | os.X_OK):
                raise BadArgument(f"{option} {path}: cannot be created, {parent} is not writable")
            return


def check_output_dir(path: Path, *, option: str = "--out") -> None:
    """Check that ``path`` is a writable folder, or can be created as one.

    Raises:
        BadArgument: ``path`` is a file; a folder above it is a file; not writable.
    """
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise BadArgument(f"{option} {path}: is a file, want a folder (give a folder path)")
        if not os.access(path, os.W_OK | os.X_OK):
            raise BadArgument(f"{option} {path}: the folder is not writable")
        return
    _writable_ancestor(path, option)


def check_output_file(path: Path, *, option: str = "--out") -> None:
    """Check that ``path`` can be written as a file (its folder exists or can be created).

    Raises:
        BadArgument: ``path`` is a folder; a folder above it is a file; not writable.
    """
    path = Path(path)
    if path.is_dir():
        raise BadArgument(f"{option} {path}: is a folder, want a file path")
    if path.exists() and not os.access(path, os.W_OK):
        raise BadArgument(f"{option} {path}: the file is not writable")
    _writable_ancestor(path, option)


@contextmanager
def write_failures(intact: str) -> Iterator[None]:
    """Run a command's writes: a full, over-quota or read-only disk is a :class:`BadData`
    ``<file>: could not write: <why> (<intact>)``; any other ``OSError`` passes through."""
    try:
        yield
    except OSError as exc:
        if exc.errno not in _WRITE_ERRNOS:
            raise
        why = exc.strerror or os.strerror(exc.errno or 0)
        raise BadData(f"could not write: {why}", file=exc.filename, hint=intact) from exc
