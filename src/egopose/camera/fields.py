"""Checked conversion of camera fields (one set of rules for every lens model's constructor and
``from_dict``): a named :class:`ValueError` for a value that is not what the field holds."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["finite_float", "positive_int"]


def finite_float(name: str, value: Any) -> float:
    """``value`` as a finite float (a bool is refused: ``True`` is no focal length)."""
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a number, got {value!r}")
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return out


def positive_int(name: str, value: Any) -> int:
    """``value`` as an int ≥ 1 (Python or numpy integer; a bool is refused)."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value <= 0:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)
