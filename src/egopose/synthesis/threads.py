"""One thread in every native thread pool a build uses: torch's, numpy's OpenBLAS, OpenCV's.

Design. A build renders one sequence per process (``--workers`` processes for as many cores),
so more threads inside a process only compete with the other workers, and OpenBLAS's threads
spin while they wait: an ``(n, 3) @ (3, 3)`` product costs about ten times the CPU time with
two threads than with one. One thread changes no result: the pools split the work by rows, and
every row is computed by the same kernel either way (the dataset's bytes are the same, which
the synthesis tests check for torch and ``tests/synthesis/test_dataset.py`` for a whole build).

:func:`use_one_thread` sets torch, OpenBLAS and OpenCV to one thread (a worker process calls
it when it starts) and returns what they had; :func:`single_threaded` does the same for the time
of a block and then restores them (the in-process build). OpenBLAS has no Python interface: its
``*openblas_set_num_threads*`` C function is looked up in the OpenBLAS libraries the process
has loaded (numpy's wheels bundle one); without one it is left alone.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
from collections.abc import Iterator
from pathlib import Path

__all__ = ["single_threaded", "use_one_thread"]

_SET_NAMES = (
    "scipy_openblas_set_num_threads64_",
    "scipy_openblas_set_num_threads",
    "openblas_set_num_threads64_",
    "openblas_set_num_threads",
)


def _loaded_libraries() -> list[str]:
    """Paths of the shared libraries with ``openblas`` in their name that this process has
    mapped (Linux), else those in numpy's bundled-library folder."""
    try:
        maps = Path("/proc/self/maps").read_text(encoding="utf-8", errors="replace")
        paths = {line.split()[-1] for line in maps.splitlines() if "openblas" in line.lower()}
        return sorted(p for p in paths if p.startswith("/"))
    except OSError:
        import numpy as np

        root = Path(np.__file__).resolve().parent
        return sorted(
            str(p)
            for folder in (root.parent / "numpy.libs", root / ".dylibs")
            if folder.is_dir()
            for p in folder.iterdir()
            if "openblas" in p.name.lower()
        )


@functools.lru_cache(maxsize=1)
def _openblas() -> tuple[object, object] | None:
    """``(set_num_threads, get_num_threads)`` C functions of numpy's OpenBLAS, if loaded."""
    import numpy  # noqa: F401  (loads numpy's BLAS)

    for path in _loaded_libraries():
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in _SET_NAMES:
            setter = getattr(lib, name, None)
            getter = getattr(lib, name.replace("set_num", "get_num"), None)
            if setter is not None and getter is not None:
                setter.argtypes, setter.restype = [ctypes.c_int], None
                getter.argtypes, getter.restype = [], ctypes.c_int
                return setter, getter
    return None


def _blas_threads(n: int | None) -> int | None:
    """Set OpenBLAS to ``n`` threads (``None``: leave it); the count it had, or ``None``."""
    fns = _openblas()
    if fns is None:
        return None
    setter, getter = fns
    before = int(getter())  # type: ignore[operator]
    if n is not None:
        setter(int(n))  # type: ignore[operator]
    return before


def use_one_thread() -> tuple[int, int, int | None]:
    """One torch, OpenBLAS and OpenCV thread from now on; returns the counts they had
    (OpenBLAS's ``None`` when it was not found)."""
    import cv2
    import torch

    before = (torch.get_num_threads(), cv2.getNumThreads(), _blas_threads(1))
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    return before


@contextlib.contextmanager
def single_threaded() -> Iterator[None]:
    """Run the block with one torch, OpenBLAS and OpenCV thread; restore them afterwards."""
    import cv2
    import torch

    torch_before, cv_before, blas_before = use_one_thread()
    try:
        yield
    finally:
        torch.set_num_threads(torch_before)
        cv2.setNumThreads(cv_before)
        if blas_before is not None:
            _blas_threads(blas_before)
