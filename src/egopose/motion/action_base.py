"""The shared machinery of the actions: what an action gets, what it returns, small helpers.

Design: an action is a pure function ``(ctx, n, params) -> ActionResult`` (the families are in
:mod:`egopose.motion.standing`, :mod:`egopose.motion.locomotion`, :mod:`egopose.motion.lowering`
and :mod:`egopose.motion.gestures`; the registry in :mod:`egopose.motion.actions`). Randomness
comes only from ``ctx.rng``; ``params`` overrides any drawn value (:func:`param`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from egopose.motion.pose import Channels
from egopose.motion.skeleton import BodyDims, SubjectParams

__all__ = [
    "D",
    "ActionContext",
    "ActionResult",
    "fit_factor",
    "param",
    "segment_time",
    "stance_toe",
    "there_and_back",
]

D = np.deg2rad
"""Degrees to radians (the actions write angles in degrees for readability)."""


@dataclass(frozen=True)
class ActionContext:
    """What every action needs: the body, the style, the frame rate and a random stream."""

    dims: BodyDims
    subject: SubjectParams
    fps: float
    rng: np.random.Generator


@dataclass
class ActionResult:
    """One segment's channels (anchor frame), where the anchor moves to, and its provenance.

    Attributes:
        channels: the segment's channels in the anchor frame.
        end: ``(x_m, z_m, yaw)`` of the next anchor in this anchor's frame.
        params: the parameters used (drawn or given), JSON-ready.
        props: scene objects the motion implies (a chair), anchor frame.
        steady: ``(first, last)`` frame of steady locomotion, if any.
    """

    channels: Channels
    end: tuple[float, float, float] = (0.0, 0.0, 0.0)
    params: dict[str, Any] = field(default_factory=dict)
    props: list[dict[str, Any]] = field(default_factory=list)
    steady: tuple[int, int] | None = None


def param(params: Mapping[str, Any], key: str, default: Callable[[], Any]) -> Any:
    """``params[key]`` if given, else ``default()`` (a draw from ``ctx.rng``)."""
    return params[key] if key in params else default()


def segment_time(ctx: ActionContext, n: int) -> tuple[np.ndarray, float]:
    """Frame times ``(n,)`` of a segment from 0 s, and its last time ``T``."""
    t = np.arange(n) / ctx.fps
    return t, float(t[-1]) if n > 1 else 0.0


def fit_factor(needed_s: float, available_s: float) -> float:
    """Factor (<= 1) that shrinks transition times to fit a segment."""
    return min(1.0, available_s / needed_s) if needed_s > 0 else 1.0


def there_and_back(
    t: np.ndarray, T: float, profile: Callable[[np.ndarray], np.ndarray]
) -> np.ndarray:
    """``profile(t)`` on the way in and ``profile(T - t)`` on the way out (a time mirror).

    ``profile`` must reach its final value by ``T / 2``.
    """
    tau = np.minimum(t, T - t)
    return profile(tau)


def stance_toe(dims: BodyDims) -> np.ndarray:
    """``(2, 3)`` balls of the feet in the neutral stance (left, right)."""
    return Channels.neutral(1, dims).toe_pos[0]
