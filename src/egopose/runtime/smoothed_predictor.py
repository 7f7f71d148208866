"""A benchmark method's estimates passed through the streaming smoother, as a method of its own
(``egopose eval --smooth``: ``FullModel+smooth`` beside ``FullModel``; docs/evaluation.md).

:class:`SmoothedPredictor` asks the wrapped :class:`~egopose.evaluation.prediction.Predictor`
for the frames, groups them into runs of consecutive frames of one sequence
(:func:`~egopose.evaluation.prediction.frame_runs`) and runs
:func:`~egopose.runtime.smoothing.smooth_track` over each run in time order, from a fresh filter
at the run's first frame, at the dataset's frame rate: what :class:`StreamingEstimator` does to
its own estimates, frame by frame, when ``StreamConfig.smoothing`` is set. A frame without a
scored neighbour is a run of one and passes unchanged. :class:`MemoPredictor` lets the raw and
the smoothed column share one set of network passes.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import numpy as np

from egopose.data import SyntheticDataset
from egopose.evaluation.prediction import Prediction, Predictor, frame_runs
from egopose.runtime.smoothing import SmoothingConfig, smooth_track

__all__ = ["SMOOTH_SUFFIX", "MemoPredictor", "SmoothedPredictor"]

SMOOTH_SUFFIX = "+smooth"
"""Appended to a method's name for its smoothed column."""


class MemoPredictor:
    """``inner``, remembering its last answer: asked again for the same frames of the same
    dataset, it returns the stored :class:`Prediction` instead of predicting twice."""

    def __init__(self, inner: Predictor) -> None:
        self.inner = inner
        self.name = inner.name
        self._last: tuple[int, bytes, Prediction] | None = None

    def source(self) -> dict[str, Any]:
        """The wrapped predictor's provenance."""
        source = getattr(self.inner, "source", None)
        return source() if callable(source) else {"kind": type(self.inner).__name__}

    def predict(self, dataset: SyntheticDataset, indices: np.ndarray) -> Prediction:
        """The wrapped predictor's estimates (stored for the next call with the same frames)."""
        key = np.asarray(indices, dtype=np.int64).tobytes()
        if self._last is not None and self._last[:2] == (id(dataset), key):
            return self._last[2]
        pred = self.inner.predict(dataset, indices)
        self._last = (id(dataset), key, pred)
        return pred


class SmoothedPredictor:
    """``inner``'s estimates smoothed along each run of consecutive frames (module
    docstring).

    Args:
        inner: the method smoothed (wrap it in :class:`MemoPredictor` when it is scored too).
        config: the One-Euro settings.
        name: the column name; default ``inner.name + "+smooth"``.
    """

    def __init__(
        self, inner: Predictor, config: SmoothingConfig, *, name: str | None = None
    ) -> None:
        self.inner = inner
        self.config = config
        self.name = name or inner.name + SMOOTH_SUFFIX

    def source(self) -> dict[str, Any]:
        """The wrapped predictor's provenance plus the smoother's settings."""
        source = getattr(self.inner, "source", None)
        out = dict(source()) if callable(source) else {"kind": type(self.inner).__name__}
        kind = "one_euro+lookahead" if self.config.latency_frames else "one_euro"
        out["smoothing"] = {"filter": kind, **asdict(self.config)}
        return out

    def predict(self, dataset: SyntheticDataset, indices: np.ndarray) -> Prediction:
        """The smoothed estimates of the flat frame ``indices`` (in the order given)."""
        idx = np.asarray(indices, dtype=np.int64)
        raw = self.inner.predict(dataset, idx)
        kp, f, u = raw.keypoints.copy(), raw.f.copy(), raw.u.copy()
        for run in frame_runs(dataset, idx):
            kp[run], f[run], u[run] = smooth_track(
                raw.keypoints[run], raw.f[run], raw.u[run], dataset.fps, self.config
            )
        return Prediction(kp, f, u)
