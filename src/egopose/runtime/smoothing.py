"""The causal smoother of the streaming estimate: a One-Euro filter (Casiez, Roussel and Vogel,
CHI 2012) per keypoint coordinate and per component of the head vectors ``f`` and ``u``.

The filter is a first-order low-pass whose cutoff rises with the signal's speed: slow motion is
smoothed hard (less jitter), fast motion lightly (less lag). For each scalar ``x_t`` sampled at
``t`` (``Δt = t − t_prev``)::

    α(fc) = r / (r + 1),  r = 2π · fc · Δt              (= 1 / (1 + τ/Δt), τ = 1 / (2π fc))
    ẋ_t   = (x_t − x̂_{t−1}) / Δt
    ẋ̂_t   = α(d_cutoff) ẋ_t + (1 − α(d_cutoff)) ẋ̂_{t−1}
    fc_t  = min_cutoff + beta · |ẋ̂_t|
    x̂_t   = α(fc_t) x_t + (1 − α(fc_t)) x̂_{t−1}

and ``x̂ = x``, ``ẋ̂ = 0`` at the first sample after a reset. The output at ``t`` depends only on
inputs up to ``t``: no lookahead, zero frames of latency (the price is the lag of a low-pass).
Units: cutoffs in Hz, ``Δt`` in seconds, so ``beta`` is Hz per (metre per second) for keypoints
and Hz per (1/s) for the unit head vectors; one setting serves both.

:class:`PoseSmoother` filters one pose per call: the 17 keypoints (metres, body-local frame), the
head vectors ``f`` and ``u`` (made unit before filtering and re-normalised after; the streaming
estimator then re-orthogonalises ``u`` to ``f``) and any extra points (the streaming estimator's
eye point, so that global repositioning uses the smoothed head). The settings are
:class:`SmoothingConfig` (``StreamConfig.smoothing``; docs/runtime.md has the values measured by
``benchmarks/smoothing.py``). :func:`smooth_track` runs it over a recorded track.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from jaxtyping import Float

from egopose.skeleton.keypoints import NUM_KEYPOINTS

__all__ = ["OneEuroFilter", "PoseSmoother", "SmoothingConfig", "smooth_track", "smoothing_factor"]


@dataclass(frozen=True)
class SmoothingConfig:
    """One-Euro settings (module docstring). The defaults are those ``benchmarks/smoothing.py``
    suggested (docs/runtime.md, "Smoothing": measured on the truth plus frame-to-frame noise, as
    the runs at hand were too weakly trained to show a network's jitter).

    Attributes:
        min_cutoff_hz: the cutoff at rest (Hz); lower: less jitter, more lag.
        beta: how fast the cutoff rises with speed (Hz per unit/s); higher: less lag in fast
            motion.
        d_cutoff_hz: the cutoff of the speed estimate's own low-pass (Hz).
    """

    min_cutoff_hz: float = 0.3
    beta: float = 3.0
    d_cutoff_hz: float = 1.0

    def __post_init__(self) -> None:
        for name in ("min_cutoff_hz", "d_cutoff_hz"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (math.isfinite(v) and v > 0):
                raise ValueError(f"SmoothingConfig.{name} must be positive, got {v!r}")
        if isinstance(self.beta, bool) or not (math.isfinite(self.beta) and self.beta >= 0):
            raise ValueError(f"SmoothingConfig.beta must be >= 0, got {self.beta!r}")


def smoothing_factor(dt_s: float, cutoff_hz: np.ndarray | float) -> np.ndarray:
    """``α = r / (r + 1)`` with ``r = 2π · cutoff · Δt``: the weight of the new sample."""
    r = 2.0 * math.pi * np.asarray(cutoff_hz, dtype=np.float64) * dt_s
    return np.asarray(r / (r + 1.0))


class OneEuroFilter:
    """The One-Euro filter (module docstring), element-wise over arrays of one fixed shape.

    ``filter(x, t)`` takes a sample and its time (s, increasing) and returns the filtered sample;
    :meth:`reset` forgets the state (the next sample passes through unchanged).
    """

    def __init__(self, config: SmoothingConfig) -> None:
        self.config = config
        self._x: np.ndarray | None = None
        self._dx: np.ndarray | None = None
        self._t = 0.0

    def reset(self) -> None:
        """Forget the filtered value, its speed and the last time."""
        self._x = None
        self._dx = None

    def filter(self, x: np.ndarray, t: float) -> np.ndarray:
        """The filtered value of sample ``x`` at time ``t`` (a new array).

        Raises:
            ValueError: ``t`` not after the previous sample's time, or ``x`` of another shape.
        """
        a = np.array(x, dtype=np.float64)
        t = float(t)
        if self._x is None or self._dx is None:
            self._x, self._dx, self._t = a, np.zeros_like(a), t
            return a.copy()
        if a.shape != self._x.shape:
            raise ValueError(f"sample has shape {a.shape}, the filter's is {self._x.shape}")
        dt = t - self._t
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"time {t} is not after the previous sample's {self._t}")
        c = self.config
        a_d = smoothing_factor(dt, c.d_cutoff_hz)
        dx = np.asarray(a_d * (a - self._x) / dt + (1.0 - a_d) * self._dx)
        alpha = smoothing_factor(dt, c.min_cutoff_hz + c.beta * np.abs(dx))
        self._x = np.asarray(alpha * a + (1.0 - alpha) * self._x)
        self._dx, self._t = dx, t
        return self._x.copy()


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 0 else v


class PoseSmoother:
    """One-Euro over one pose per call: keypoints, unit head vectors and extra points.

    Args:
        config: the filter settings.
    """

    def __init__(self, config: SmoothingConfig) -> None:
        self.config = config
        self._filter = OneEuroFilter(config)

    def reset(self) -> None:
        """Forget the state: the next pose passes through unchanged."""
        self._filter.reset()

    def __call__(
        self,
        t: float,
        keypoints_m: Float[np.ndarray, "17 3"],
        f: Float[np.ndarray, " 3"],
        u: Float[np.ndarray, " 3"],
        extra_m: Float[np.ndarray, "e 3"] | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """``(keypoints, f, u, extra)`` filtered at time ``t`` (s): ``f``, ``u`` unit length
        (made unit before filtering, re-normalised after); ``extra`` ``None`` when not given."""
        kp = np.asarray(keypoints_m, dtype=np.float64)
        if kp.shape != (NUM_KEYPOINTS, 3):
            raise ValueError(f"keypoints_m: want ({NUM_KEYPOINTS}, 3), got {kp.shape}")
        ex = np.zeros((0, 3)) if extra_m is None else np.asarray(extra_m, dtype=np.float64)
        head = np.stack([_unit(np.asarray(f, np.float64)), _unit(np.asarray(u, np.float64))])
        out = self._filter.filter(np.concatenate([kp, head, ex]), t)
        k = NUM_KEYPOINTS
        return out[:k], _unit(out[k]), _unit(out[k + 1]), None if extra_m is None else out[k + 2 :]


def smooth_track(
    keypoints_m: Float[np.ndarray, "n 17 3"],
    f: Float[np.ndarray, "n 3"],
    u: Float[np.ndarray, "n 3"],
    fps: float,
    config: SmoothingConfig,
) -> tuple[Float[np.ndarray, "n 17 3"], Float[np.ndarray, "n 3"], Float[np.ndarray, "n 3"]]:
    """:class:`PoseSmoother` over ``n`` consecutive frames at ``fps`` from a fresh state: frame
    ``k`` sees frames ``0 … k`` only, as in a stream."""
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    smoother = PoseSmoother(config)
    kp, fo, uo = np.zeros(np.shape(keypoints_m)), np.zeros(np.shape(f)), np.zeros(np.shape(u))
    for k in range(len(kp)):
        kp[k], fo[k], uo[k], _ = smoother(k / fps, keypoints_m[k], f[k], u[k])
    return kp, fo, uo
