"""The smoother of the streaming estimate: a One-Euro filter (Casiez, Roussel and Vogel,
CHI 2012) per keypoint coordinate and per component of the head vectors ``f`` and ``u``, then
one frame of lookahead.

The filter is a first-order low-pass whose cutoff rises with the signal's speed: slow motion is
smoothed hard (less jitter), fast motion lightly (less lag). For each scalar ``x_t`` sampled at
``t`` (``Δt = t − t_prev``)::

    α(fc) = r / (r + 1),  r = 2π · fc · Δt              (= 1 / (1 + τ/Δt), τ = 1 / (2π fc))
    ẋ_t   = (x_t − x̂_{t−1}) / Δt
    ẋ̂_t   = α(d_cutoff) ẋ_t + (1 − α(d_cutoff)) ẋ̂_{t−1}
    fc_t  = min_cutoff + beta · |ẋ̂_t|
    x̂_t   = α(fc_t) x_t + (1 − α(fc_t)) x̂_{t−1}

and ``x̂ = x``, ``ẋ̂ = 0`` at the first sample after a reset. The output at ``t`` depends only on
inputs up to ``t``: the filter alone has no lookahead and zero frames of latency (the price is
the lag of a low-pass).

**One frame of lookahead** (``latency_frames = 1``, the default). The One-Euro outputs ``x̂``
then pass a centred binomial step, ``y_t = (x̂_{t−1} + 2 x̂_t + x̂_{t+1}) / 4``, so the estimate
of frame ``t`` is final when frame ``t + 1`` has come in: one frame of latency. At a run's first
or last frame the missing neighbour is the frame itself. Its gain ``cos²(ω/2)`` is 0 at the
frame rate's Nyquist frequency, where frame-to-frame noise and its third difference (the jitter)
live, and close to 1 for motion, with no phase lag about ``t``: on the shipped model's held-out
frames it cuts the jitter 3.7 times more than the One-Euro filter alone with the same settings
(docs/runtime.md, "Smoothing"). :class:`Lookahead` holds the frame back in a stream;
:func:`smooth_track` applies both over a recorded track.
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
from typing import Any

import numpy as np
from jaxtyping import Float

from egopose.skeleton.keypoints import NUM_KEYPOINTS

__all__ = [
    "Lookahead",
    "OneEuroFilter",
    "PoseSmoother",
    "SmoothingConfig",
    "centred_step",
    "smooth_track",
    "smoothing_factor",
]


@dataclass(frozen=True)
class SmoothingConfig:
    """Smoother settings (module docstring). The defaults were measured by
    ``benchmarks/smoothing.py`` on the shipped model over 24 held-out sequences (docs/runtime.md,
    "Smoothing"): jitter 0.97 × the truth's (raw 15.7 ×), acceleration error −83 %, keypoint
    error −0.10 cm.

    Attributes:
        min_cutoff_hz: the cutoff at rest (Hz); lower: less jitter, more lag.
        beta: how fast the cutoff rises with speed (Hz per unit/s); higher: less lag in fast
            motion.
        d_cutoff_hz: the cutoff of the speed estimate's own low-pass (Hz).
        latency_frames: ``1``: the centred step after the filter (module docstring), the pose
            of a frame is returned one frame later; ``0``: the One-Euro filter alone.
    """

    min_cutoff_hz: float = 1.0
    beta: float = 3.0
    d_cutoff_hz: float = 1.0
    latency_frames: int = 1

    def __post_init__(self) -> None:
        for name in ("min_cutoff_hz", "d_cutoff_hz"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (math.isfinite(v) and v > 0):
                raise ValueError(f"SmoothingConfig.{name} must be positive, got {v!r}")
        if isinstance(self.beta, bool) or not (math.isfinite(self.beta) and self.beta >= 0):
            raise ValueError(f"SmoothingConfig.beta must be >= 0, got {self.beta!r}")
        if type(self.latency_frames) is not int or self.latency_frames not in (0, 1):
            raise ValueError(
                f"SmoothingConfig.latency_frames must be 0 or 1, got {self.latency_frames!r}"
            )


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


def centred_step(
    before: np.ndarray | None, current: np.ndarray, after: np.ndarray | None
) -> np.ndarray:
    """``(before + 2 current + after) / 4``; a missing neighbour (``None``) is ``current``."""
    b = current if before is None else before
    a = current if after is None else after
    return (np.asarray(b, np.float64) + 2.0 * np.asarray(current, np.float64) + a) / 4.0


class Lookahead:
    """Holds one frame back for :func:`centred_step` in a stream.

    ``push(context, vector, continues)`` takes a frame's One-Euro output (``vector``; ``None`` for
    a frame without an estimate) with whatever the caller needs to finish the frame
    (``context``), and whether it continues the previous frame's run (``False`` after a restart);
    it returns the previous frame, ``(context, smoothed vector or None)``, or ``None`` when no
    frame was held. :meth:`flush` returns the held frame, finished without its successor.
    """

    def __init__(self) -> None:
        self._held: tuple[Any, np.ndarray | None, np.ndarray | None] | None = None

    def reset(self) -> None:
        """Drop the held frame (call :meth:`flush` first to keep it)."""
        self._held = None

    @property
    def holding(self) -> bool:
        """Whether a frame is held back."""
        return self._held is not None

    def push(
        self, context: Any, vector: np.ndarray | None, continues: bool
    ) -> tuple[Any, np.ndarray | None] | None:
        """Hold this frame and return the previous one (class docstring)."""
        joined = continues and vector is not None
        out = None
        before = None
        if self._held is not None:
            out = self._finish(vector if joined else None)
            if joined:
                before = self._held[1]
        self._held = (context, None if vector is None else np.asarray(vector, np.float64), before)
        return out

    def flush(self) -> tuple[Any, np.ndarray | None] | None:
        """The held frame, finished with no successor (``None``: nothing held)."""
        out = None if self._held is None else self._finish(None)
        self._held = None
        return out

    def _finish(self, after: np.ndarray | None) -> tuple[Any, np.ndarray | None]:
        assert self._held is not None
        context, vector, before = self._held
        return context, None if vector is None else centred_step(before, vector, after)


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
    ``k`` sees frames ``0 … k`` only, as in a stream; with ``config.latency_frames == 1`` then
    :func:`centred_step` over the filtered track (frame ``k`` also sees frame ``k + 1``), the
    head vectors made unit again."""
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    smoother = PoseSmoother(config)
    kp, fo, uo = np.zeros(np.shape(keypoints_m)), np.zeros(np.shape(f)), np.zeros(np.shape(u))
    for k in range(len(kp)):
        kp[k], fo[k], uo[k], _ = smoother(k / fps, keypoints_m[k], f[k], u[k])
    if config.latency_frames == 1 and len(kp) > 1:
        kp, fo, uo = (_centred_track(a) for a in (kp, fo, uo))
        fo, uo = (a / np.linalg.norm(a, axis=-1, keepdims=True).clip(1e-12) for a in (fo, uo))
    return kp, fo, uo


def _centred_track(x: np.ndarray) -> np.ndarray:
    """:func:`centred_step` at every frame of a track (its ends repeat themselves)."""
    return centred_step(np.concatenate([x[:1], x[:-1]]), x, np.concatenate([x[1:], x[-1:]]))
