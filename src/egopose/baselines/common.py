"""What the three baselines share: output heads, the output type, clip / window indexing.

Every baseline ends like the paper's stage 1 (:mod:`egopose.models.stage1`): fully connected heads
for the 17 keypoints in the body-local frame (m) and the head's forward / up vectors ``f``, ``u``
in the body-local frame, trained with :func:`egopose.losses.total_loss` (stage 1 terms: ``L_d``,
``L_o``, ``L_s``; no ``L_c``). ``f`` and ``u`` are returned unnormalised, as stage 1's are (``L_o``
pulls them to unit, orthogonal vectors; angle metrics do not depend on the norm). Geometry:
docs/conventions.md.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from jaxtyping import Float, Int
from torch import Tensor, nn

from egopose.models.blocks import mlp
from egopose.skeleton.keypoints import KEYPOINTS

__all__ = ["BaselineOutput", "PoseHeads", "window_frame_indices"]

NUM_KEYPOINTS = len(KEYPOINTS)


class BaselineOutput(NamedTuple):
    """What a baseline network returns (fits :class:`egopose.losses.PoseOutput`).

    Attributes:
        keypoints: ``(*b, 17, 3)`` body-local keypoints (m).
        f, u: ``(*b, 3)`` head forward / up vectors in the body-local frame (unnormalised).
        heatmaps: xr-egopose's reconstructed heat maps ``(B, 17, S, S)``, else ``None``.
    """

    keypoints: Tensor
    f: Tensor
    u: Tensor
    heatmaps: Tensor | None = None


class PoseHeads(nn.Module):
    """Three two-layer heads on one feature vector: keypoints, ``f``, ``u``."""

    def __init__(self, d_in: int, hidden: int) -> None:
        super().__init__()
        self.keypoints = mlp(d_in, hidden, NUM_KEYPOINTS * 3)
        self.f = mlp(d_in, hidden // 2, 3)
        self.u = mlp(d_in, hidden // 2, 3)

    def forward(self, x: Float[Tensor, "*b d"]) -> tuple[Tensor, Tensor, Tensor]:
        kp = self.keypoints(x)
        return kp.reshape(*kp.shape[:-1], NUM_KEYPOINTS, 3), self.f(x), self.u(x)


def window_frame_indices(
    frames: Int[np.ndarray, " n"], first_frame: Int[np.ndarray, " n"], length: int
) -> Int[np.ndarray, "n length"]:
    """Indices of the ``length`` frames ending at each of ``frames`` (oldest first), clamped to
    the sequence's first frame ``first_frame`` (that frame repeats before the start: the wearer
    stood still, as the motion history image's own padding).

    Example:
        >>> window_frame_indices(np.array([5, 1]), np.array([3, 0]), 4).tolist()
        [[3, 3, 4, 5], [0, 0, 0, 1]]
    """
    if length < 1:
        raise ValueError(f"window length must be >= 1, got {length}")
    frames = np.asarray(frames, dtype=np.int64)
    offsets = np.arange(-length + 1, 1, dtype=np.int64)
    return np.maximum(frames[:, None] + offsets[None, :], np.asarray(first_frame)[:, None])
