"""The interface every method of the benchmark is scored through: :class:`Predictor`.

Frames: predictions are body-local keypoints (metres) and head vectors ``f``/``u`` in the same
frame, for the frames of a :class:`~egopose.data.SyntheticDataset` (docs/conventions.md).

A predictor has a ``name`` (the column of the table) and ``predict(dataset, indices) ->
Prediction`` for flat frame ``indices`` of the dataset's side, in any order; it batches internally
and reads from the dataset only what it needs. The paper's methods
(:mod:`egopose.evaluation.run_predictor`), the constant baselines
(:mod:`egopose.evaluation.constant`) and the trainable baselines (``egopose.baselines``) implement
it; the evaluation never looks past it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from egopose.data import SyntheticDataset
from egopose.evaluation.temporal import consecutive_runs
from egopose.skeleton.keypoints import NUM_KEYPOINTS

__all__ = [
    "PoseArrays",
    "Prediction",
    "Predictor",
    "by_sequence",
    "check_indices",
    "evenly_spaced",
    "frame_runs",
]


@runtime_checkable
class PoseArrays(Protocol):
    """What the constant baselines read of a dataset side (a
    :class:`~egopose.data.SyntheticDataset` is one): its name, its frame count and whole
    per-frame arrays by name."""

    side: str

    def __len__(self) -> int: ...

    def array(self, name: str) -> np.ndarray: ...


@dataclass(frozen=True)
class Prediction:
    """One method's estimates for ``N`` frames (body-local frame, docs/conventions.md).

    Attributes:
        keypoints: ``(N, 17, 3)`` metres, ``KEYPOINTS`` order.
        f: ``(N, 3)`` facing direction (need not be unit length).
        u: ``(N, 3)`` head up direction (need not be unit length).
    """

    keypoints: np.ndarray
    f: np.ndarray
    u: np.ndarray

    def __post_init__(self) -> None:
        n = np.shape(self.keypoints)[0] if np.ndim(self.keypoints) == 3 else -1
        if np.shape(self.keypoints) != (n, NUM_KEYPOINTS, 3):
            raise ValueError(
                f"Prediction.keypoints: want (N, 17, 3), got {np.shape(self.keypoints)}"
            )
        for name in ("f", "u"):
            if np.shape(getattr(self, name)) != (n, 3):
                raise ValueError(
                    f"Prediction.{name}: want ({n}, 3), got {np.shape(getattr(self, name))}"
                )

    def __len__(self) -> int:
        return int(np.shape(self.keypoints)[0])


@runtime_checkable
class Predictor(Protocol):
    """A method of the benchmark table."""

    @property
    def name(self) -> str:
        """The method's column name (the paper's, e.g. ``"FullModel"``); read-only here, so a
        frozen dataclass's field fits."""
        ...

    def predict(self, dataset: SyntheticDataset, indices: np.ndarray) -> Prediction:
        """Estimates for the flat frame ``indices`` of ``dataset`` (in the order given)."""
        ...


def evenly_spaced(n: int, max_frames: int | None) -> np.ndarray:
    """All of ``range(n)``, or ``max_frames`` evenly spaced indices of it (first and last kept)."""
    if max_frames is None or n <= max_frames:
        return np.arange(n)
    if max_frames < 1:
        raise ValueError(f"max_frames must be >= 1, got {max_frames}")
    return np.unique(np.linspace(0, n - 1, max_frames).round().astype(np.int64))


def by_sequence(dataset: SyntheticDataset, indices: np.ndarray) -> dict[int, np.ndarray]:
    """``{sequence number: positions in indices}``, sequences in dataset order."""
    starts = np.asarray(dataset._starts)
    seq = np.searchsorted(starts, indices, side="right") - 1
    return {int(s): np.flatnonzero(seq == s) for s in np.unique(seq)}


def frame_runs(dataset: SyntheticDataset, indices: np.ndarray) -> list[np.ndarray]:
    """Positions in ``indices`` grouped into runs of consecutive frames of one sequence, each in
    time order (:func:`egopose.evaluation.temporal.consecutive_runs`)."""
    idx = np.asarray(indices, dtype=np.int64)
    starts = np.asarray(dataset._starts)
    seq = np.searchsorted(starts, idx, side="right") - 1
    return consecutive_runs(seq, idx - starts[seq])


def check_indices(dataset: PoseArrays, indices: Any) -> np.ndarray:
    idx = np.asarray(indices, dtype=np.int64).reshape(-1)
    if idx.size and (idx.min() < 0 or idx.max() >= len(dataset)):
        raise IndexError(f"frame indices outside [0, {len(dataset)}) of the {dataset.side} side")
    return idx
