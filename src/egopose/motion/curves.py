"""Smooth scalar time curves the action generators are written in.

Every transition uses the quintic *smootherstep* ``q(x) = 6x^5 - 15x^4 + 10x^3``: zero velocity
and zero acceleration at both ends, peak velocity ``1.875 / T`` and peak acceleration
``5.77 / T^2`` for a transition of duration ``T``. Curves built from it are C2 across segment
boundaries, so the motion has no velocity jumps and bounded joint accelerations.
"""

from __future__ import annotations

import numpy as np

__all__ = ["bump", "keyframes", "ramp", "smooth_noise", "smootherstep", "window"]


def smootherstep(x: np.ndarray) -> np.ndarray:
    """``q(x)`` clipped to ``[0, 1]`` outside ``[0, 1]``."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


def ramp(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """0 before ``t0``, 1 after ``t1``, smootherstep in between."""
    if t1 <= t0:
        return (t >= t0).astype(np.float64)
    return smootherstep((t - t0) / (t1 - t0))


def window(t: np.ndarray, t0: float, t1: float, t2: float, t3: float) -> np.ndarray:
    """Rises over ``[t0, t1]``, holds 1, falls over ``[t2, t3]``."""
    return ramp(t, t0, t1) * (1.0 - ramp(t, t2, t3))


def bump(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """``16 s^2 (1 - s)^2`` over ``[t0, t1]`` (peak 1 at the middle, zero slope at the ends)."""
    if t1 <= t0:
        return np.zeros_like(t, dtype=np.float64)
    s = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    return 16.0 * s * s * (1.0 - s) ** 2


def keyframes(t: np.ndarray, times: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Piecewise smootherstep through ``values`` at ``times`` (held outside the range).

    Args:
        t: ``(N,)`` query times.
        times: ``(K,)`` increasing key times.
        values: ``(K, ...)`` key values.

    Returns:
        ``(N, ...)`` values; C2 (every key is reached with zero velocity).
    """
    times = np.asarray(times, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    if len(times) != len(values) or len(times) == 0:
        raise ValueError(f"{len(times)} key times for {len(values)} key values")
    if np.any(np.diff(times) <= 0):
        raise ValueError(f"key times must increase, got {times}")
    if len(times) == 1:
        return np.broadcast_to(values[0], (len(t), *values.shape[1:])).copy()
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    s = smootherstep((t - times[i]) / (times[i + 1] - times[i]))
    s = s.reshape(-1, *([1] * (values.ndim - 1)))
    return values[i] + (values[i + 1] - values[i]) * s


def smooth_noise(
    rng: np.random.Generator, t: np.ndarray, *, f_min_hz: float, f_max_hz: float, k: int = 3
) -> np.ndarray:
    """A band-limited random signal of unit peak bound: the mean of ``k`` random sinusoids.

    Its value stays in ``[-1, 1]``; its derivatives are bounded by ``2 pi f_max`` (and its
    square) times that.
    """
    freqs = rng.uniform(f_min_hz, f_max_hz, size=k)
    phases = rng.uniform(0.0, 2.0 * np.pi, size=k)
    return np.mean(np.sin(2.0 * np.pi * freqs[:, None] * t[None, :] + phases[:, None]), axis=0)
