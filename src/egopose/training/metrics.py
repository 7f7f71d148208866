"""Validation helpers shared by the training tasks (and the baselines'): per-frame pose errors,
evenly spaced validation frames in forward-pass chunks, running per-frame sums, and the
held-out-and-training report every task's ``validate`` returns."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping

import numpy as np
import torch
import torch.nn.functional as F
from jaxtyping import Float, Int
from torch import Tensor

from egopose.training.data import FramePool, TrainingData

__all__ = [
    "VAL_BATCH",
    "MetricSums",
    "evenly",
    "pose_metrics",
    "validate_pools",
    "validation_chunks",
]

VAL_BATCH = 64
"""Frames per validation forward pass."""


def evenly(n: int, k: int) -> Int[np.ndarray, " m"]:
    """``min(n, k)`` evenly spaced indices of ``range(n)``."""
    if n <= k:
        return np.arange(n)
    return np.linspace(0, n - 1, k).round().astype(np.int64)


def validation_chunks(indices: np.ndarray) -> Iterator[np.ndarray]:
    """``indices`` split into consecutive non-empty chunks of at most :data:`VAL_BATCH`."""
    for chunk in np.array_split(indices, max(1, math.ceil(len(indices) / VAL_BATCH))):
        if len(chunk):
            yield chunk


def pose_metrics(
    kp: Float[Tensor, "b 17 3"],
    kp_gt: Float[Tensor, "b 17 3"],
    f: Float[Tensor, "b 3"] | None = None,
    u: Float[Tensor, "b 3"] | None = None,
    f_gt: Float[Tensor, "b 3"] | None = None,
    u_gt: Float[Tensor, "b 3"] | None = None,
) -> dict[str, Float[Tensor, " b"]]:
    """Per-frame errors: ``mpjpe_cm`` (mean keypoint distance) and, with head vectors, the
    angles ``f_deg``/``u_deg`` between predicted and true ``f``/``u``."""
    out = {"mpjpe_cm": 100.0 * (kp - kp_gt).norm(dim=-1).mean(-1)}
    for name, a, b in (("f_deg", f, f_gt), ("u_deg", u, u_gt)):
        if a is not None and b is not None:
            cos = F.cosine_similarity(a, b.to(a), dim=-1).clamp(-1.0, 1.0)
            out[name] = torch.rad2deg(torch.acos(cos))
    return out


class MetricSums:
    """Running sums over validation chunks: the mean loss and the per-frame metrics' means."""

    def __init__(self) -> None:
        self._sums: dict[str, float] = {}
        self._frames = 0

    def add(self, loss: float, per_frame: Mapping[str, Tensor]) -> None:
        """One chunk: its mean ``loss`` and per-frame metrics (``mpjpe_cm`` among them)."""
        k = len(per_frame["mpjpe_cm"])
        self._sums["loss"] = self._sums.get("loss", 0.0) + loss * k
        for name, v in per_frame.items():
            self._sums[name] = self._sums.get(name, 0.0) + float(v.sum())
        self._frames += k

    def means(self) -> dict[str, float]:
        """``{"loss": ..., metric: ...}`` averaged over the frames added."""
        return {k: v / max(self._frames, 1) for k, v in self._sums.items()}


def validate_pools(
    score: Callable[[FramePool], dict[str, float]], data: TrainingData, train_key: str
) -> dict[str, float]:
    """A task's validation report: ``score`` of the held-out pool, plus ``train_<train_key>``
    of the training pool (how far the two are apart shows over-fitting)."""
    val = score(data.val)
    train = score(data.train)
    return {**val, f"train_{train_key}": train[train_key]}
