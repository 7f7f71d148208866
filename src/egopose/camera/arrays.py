"""The numpy / torch boundary of the camera maps.

Design: every camera map is implemented once in torch. :func:`array_boundary` lets such a
function also take numpy arrays (or Python sequences): numpy in gives numpy (float64) out, torch
in gives torch out with dtype and device preserved and gradients flowing. Integer tensors are
promoted to torch's default float dtype.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor

__all__ = [
    "ArrayInput",
    "ArrayLike",
    "Coeffs",
    "Scalar",
    "array_boundary",
    "as_tensor",
    "check_last_dim",
    "coeffs_like",
    "to_numpy",
]

ArrayLike = np.ndarray | Tensor
# What the boundary accepts besides arrays: nested Python sequences and scalars (``np.float64``
# is a ``float``). Only ``Tensor`` in stays a tensor out.
ArrayInput = np.ndarray | Tensor | Sequence[Any] | float
Coeffs = Sequence[float] | np.ndarray | Tensor
Scalar = float | Tensor


def as_tensor(x: ArrayInput) -> tuple[Tensor, bool]:
    """``x`` as a floating tensor, and whether it came from numpy (or a Python sequence)."""
    if isinstance(x, Tensor):
        if not x.is_floating_point():
            x = x.to(torch.get_default_dtype())
        return x, False
    return torch.as_tensor(np.asarray(x, dtype=np.float64)), True


def to_numpy(x: Any) -> Any:
    if isinstance(x, Tensor):
        return x.detach().cpu().numpy()
    if isinstance(x, tuple):
        return tuple(to_numpy(v) for v in x)
    return x


def array_boundary(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Let a torch function whose first argument is the array also take numpy (float64 out)."""

    @functools.wraps(fn)
    def wrapper(x: ArrayInput, *args: Any, **kwargs: Any) -> Any:
        t, from_numpy = as_tensor(x)
        out = fn(t, *args, **kwargs)
        return to_numpy(out) if from_numpy else out

    return wrapper


def check_last_dim(x: Tensor, size: int, name: str) -> None:
    if x.ndim == 0 or x.shape[-1] != size:
        raise ValueError(f"{name} must have shape (..., {size}), got {tuple(x.shape)}")


def coeffs_like(k: Coeffs, like: Tensor) -> Tensor:
    """Distortion coefficients as a tensor ``(..., 4)`` with ``like``'s dtype and device."""
    kt = torch.as_tensor(k, dtype=like.dtype, device=like.device)
    if kt.ndim == 0 or kt.shape[-1] != 4:
        raise ValueError(f"k must hold 4 coefficients (k1..k4), got shape {tuple(kt.shape)}")
    return kt
