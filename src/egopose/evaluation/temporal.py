"""Temporal metrics: the acceleration error and the jitter of a keypoint track (pure numpy).

Frames: keypoints in the body-local (hip-centred) frame of the 1.70 m body, as the keypoint error
(:mod:`egopose.evaluation.metrics`); inputs are metres, outputs centimetres per frame² / frame³.

Definitions (per keypoint ``x_t``, inside one run of consecutive frames only):

* **acceleration error**: the mean over frames and keypoints of ``‖â_t − a_t‖``, with the second
  difference ``a_t = x_{t+1} − 2 x_t + x_{t−1}`` of the truth and ``â_t`` that of the prediction
  (cm/frame², as the human-motion literature reports it); a run of ``n`` frames gives ``n − 2``
  terms, so runs shorter than 3 frames contribute nothing;
* **jitter**: the mean of ``‖x_{t+2} − 3 x_{t+1} + 3 x_t − x_{t−1}‖`` (the third difference,
  cm/frame³), of the prediction and of the truth alike (the truth's own jitter is the yardstick a
  smoothed prediction is read against); ``n − 3`` terms per run.

A **run** is a stretch of scored frames of one sequence whose in-sequence frame numbers follow
each other by 1 (:func:`consecutive_runs`): differences never reach across a sequence boundary or
across frames left out of the scoring (``egopose eval --max-frames`` scores evenly spaced frames,
which are rarely consecutive: then the temporal metrics have no terms and are ``None``).

Each term is the mean over the 17 keypoints of one frame, so the mean over terms is the mean over
frames and keypoints; ``mean_std`` of the terms gives the ``{"mean", "std"}`` cells of the table.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from jaxtyping import Float, Int

from egopose.evaluation.metrics import mean_std
from egopose.skeleton.keypoints import NUM_KEYPOINTS

__all__ = [
    "TEMPORAL_METRICS",
    "TemporalErrors",
    "acceleration_error_cm",
    "consecutive_runs",
    "finite_difference",
    "jitter_cm",
    "temporal_errors",
    "temporal_summary",
]

TEMPORAL_METRICS: tuple[str, ...] = ("accel_error_cm", "jitter_cm")
"""The per-method temporal metrics of ``results.json`` (each ``{"mean", "std"}`` over terms)."""

_BINOMIAL = {2: np.array([1.0, -2.0, 1.0]), 3: np.array([-1.0, 3.0, -3.0, 1.0])}


def consecutive_runs(
    sequence: Int[np.ndarray, " n"], frame: Int[np.ndarray, " n"]
) -> list[Int[np.ndarray, " m"]]:
    """Positions of the scored frames grouped into runs of consecutive frames, each in time order.

    Args:
        sequence: the sequence number of every scored frame.
        frame: its frame number inside the sequence.

    Returns:
        One array of positions (into ``sequence``) per run: same sequence, frame numbers ``k,
        k + 1, …``; runs in (sequence, first frame) order. A frame scored twice starts a new run.

    Example:
        >>> [r.tolist() for r in consecutive_runs(np.array([0, 0, 0, 1, 1]),
        ...                                       np.array([4, 5, 7, 0, 1]))]
        [[0, 1], [2], [3, 4]]
    """
    seq = np.asarray(sequence, dtype=np.int64).reshape(-1)
    frm = np.asarray(frame, dtype=np.int64).reshape(-1)
    if seq.shape != frm.shape:
        raise ValueError(f"sequence has shape {seq.shape}, frame {frm.shape}")
    if seq.size == 0:
        return []
    order = np.lexsort((frm, seq))
    s, f = seq[order], frm[order]
    breaks = np.flatnonzero((s[1:] != s[:-1]) | (f[1:] != f[:-1] + 1)) + 1
    return [order[a:b] for a, b in zip([0, *breaks], [*breaks, len(order)], strict=True)]


def finite_difference(x: Float[np.ndarray, "n ..."], order: int) -> Float[np.ndarray, "m ..."]:
    """The forward difference of ``order`` 2 (``x_{t+1} − 2x_t + x_{t−1}``) or 3
    (``x_{t+2} − 3x_{t+1} + 3x_t − x_{t−1}``) along axis 0; ``n − order`` rows (none when
    ``n ≤ order``)."""
    if order not in _BINOMIAL:
        raise ValueError(f"order must be 2 or 3, got {order}")
    a = np.asarray(x, dtype=np.float64)
    m = a.shape[0] - order
    if m <= 0:
        return np.zeros((0, *a.shape[1:]))
    w = _BINOMIAL[order]
    return sum((w[k] * a[k : k + m] for k in range(order + 1)), np.zeros((m, *a.shape[1:])))


def _check_track(name: str, x: np.ndarray) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 3 or a.shape[1:] != (NUM_KEYPOINTS, 3):
        raise ValueError(f"{name}: want shape (N, {NUM_KEYPOINTS}, 3), got {a.shape}")
    return a


def _per_run(
    x: np.ndarray, runs: Sequence[np.ndarray], order: int, ref: np.ndarray | None = None
) -> np.ndarray:
    """Mean over keypoints of ``‖Δ^order x − Δ^order ref‖`` (cm), every run's terms in turn."""
    terms = []
    for r in runs:
        d = finite_difference(x[r], order)
        if ref is not None:
            d = d - finite_difference(ref[r], order)
        terms.append(100.0 * np.linalg.norm(d, axis=-1).mean(-1))
    return np.concatenate(terms) if terms else np.zeros(0)


def acceleration_error_cm(
    pred_m: Float[np.ndarray, "n 17 3"],
    gt_m: Float[np.ndarray, "n 17 3"],
    runs: Sequence[np.ndarray],
) -> Float[np.ndarray, " m"]:
    """Per term (module docstring) the mean over keypoints of ``‖â_t − a_t‖``, cm/frame²."""
    pred, gt = _check_track("pred_m", pred_m), _check_track("gt_m", gt_m)
    if pred.shape != gt.shape:
        raise ValueError(f"pred_m has shape {pred.shape}, gt_m {gt.shape}")
    return _per_run(pred, runs, 2, gt)


def jitter_cm(
    x_m: Float[np.ndarray, "n 17 3"], runs: Sequence[np.ndarray]
) -> Float[np.ndarray, " m"]:
    """Per term (module docstring) the mean over keypoints of the third difference's norm,
    cm/frame³."""
    return _per_run(_check_track("x_m", x_m), runs, 3)


@dataclass(frozen=True)
class TemporalErrors:
    """The terms of one method's temporal metrics (module docstring), and the truth's jitter."""

    accel_error_cm: Float[np.ndarray, " a"]
    jitter_cm: Float[np.ndarray, " j"]
    gt_jitter_cm: Float[np.ndarray, " j"]


def temporal_errors(
    pred_m: Float[np.ndarray, "n 17 3"],
    gt_m: Float[np.ndarray, "n 17 3"],
    runs: Sequence[np.ndarray],
) -> TemporalErrors:
    """The acceleration error and the jitter terms of ``pred_m`` against ``gt_m`` over ``runs``
    (:func:`consecutive_runs`)."""
    return TemporalErrors(
        accel_error_cm=acceleration_error_cm(pred_m, gt_m, runs),
        jitter_cm=jitter_cm(pred_m, runs),
        gt_jitter_cm=jitter_cm(gt_m, runs),
    )


def temporal_summary(errors: TemporalErrors) -> dict[str, Any]:
    """``{"accel_error_cm", "jitter_cm": {"mean", "std"}, "jitter_ratio": float | None}``: the
    method entry's temporal keys (``jitter_ratio`` = prediction jitter / truth jitter; ``None``
    without terms or for a truth without jitter)."""
    jit, gt = mean_std(errors.jitter_cm), mean_std(errors.gt_jitter_cm)
    ratio = None
    if jit["mean"] is not None and gt["mean"] is not None and gt["mean"] > 0:
        ratio = float(jit["mean"] / gt["mean"])
    return {
        "accel_error_cm": mean_std(errors.accel_error_cm),
        "jitter_cm": jit,
        "jitter_ratio": ratio,
    }
