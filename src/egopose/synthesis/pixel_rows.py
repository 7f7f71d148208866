"""Gathering and scattering whole pixels (rows of a ``(N, C)`` array) as single items.

Design. numpy's fancy indexing of rows (``out[rows] = values``, ``x[rows]``) copies a row
element by element, which costs ~20 ns per 3-channel pixel. Viewed as one ``C·itemsize``-byte
item per row (a ``np.void`` dtype), the same copy is one item per row, 2-4x faster. The
bytes moved are exactly those of the fancy-indexing versions.
"""

from __future__ import annotations

import numpy as np

__all__ = ["put_rows", "take_rows"]


def _items(a: np.ndarray) -> np.ndarray:
    """``a (N, C)``, C-contiguous, as ``(N,)`` items of one row each (a view)."""
    if a.ndim != 2 or not a.flags.c_contiguous:
        raise ValueError(f"want a C-contiguous (N, C) array, got {a.shape} {a.strides}")
    return a.view(np.dtype((np.void, a.dtype.itemsize * a.shape[1]))).reshape(-1)


def put_rows(out: np.ndarray, rows: np.ndarray, values: np.ndarray) -> None:
    """``out[rows] = values`` (``out`` C-contiguous ``(N, C)``; ``values`` ``(K, C)`` of its
    dtype, or one ``(C,)`` row written to all ``rows``)."""
    values = np.ascontiguousarray(values, dtype=out.dtype)
    if values.ndim == 1:
        values = values[None]
    np.put(_items(out), rows, _items(values))


def take_rows(a: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``a[rows]`` (``a`` C-contiguous ``(N, C)``) as a new ``(K, C)`` array."""
    return np.take(_items(a), rows).view(a.dtype).reshape(len(rows), a.shape[1])
