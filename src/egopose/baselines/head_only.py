"""HeadOnly: the body from the head's 6-DoF trajectory alone (AvatarPoser / EgoAllo style).

Design. The modern head-trajectory family estimates the body from the head pose over a window
(AvatarPoser from VR head and hand trackers, EgoAllo from the SLAM poses of smart glasses),
conditioned so that the estimate cannot depend on where the wearer stands or faces in the world.
This baseline uses the camera poses ``T_world_cam`` of the dataset (the head's 6-DoF trajectory,
no image at all), so the paper's table shows what seeing the body adds.

Conditioning (:func:`head_trajectory_features`, a pure float64 function, as EgoAllo's is):
every pose of the window is expressed in the **current frame's canonical frame** ``canon``:

* its origin is the current camera's position dropped to the floor (``x``, ``0``, ``z``; the floor
  is world ``y = 0``, docs/conventions.md), so horizontal translation cancels while the camera's
  **height above the floor** stays as the ``y`` of every position (the current one is
  ``(0, h, 0)``);
* its axes are the world's rotated about ``+y`` by the current heading (:func:`canonical_frames`),
  so a rotation of the whole trajectory about the vertical cancels; pitch and roll remain.

The heading is the horizontal part of ``f + u`` (camera forward ``+z`` plus camera up ``−y``):
defined for any head pitch between looking 45° up and straight down (forward alone vanishes when
looking down). Per window frame the feature is ``R_canon_cam`` (9 numbers, row-major) and
``p_canon_cam`` (3, metres): ``12 · window`` numbers, oldest frame first. Frames before the start
of a sequence repeat the first (:func:`egopose.baselines.common.window_frame_indices`).

Network (:class:`HeadOnly`): an MLP (``layers`` hidden layers with LayerNorm and ReLU) → the
keypoints in the body-local frame and the head's ``f``/``u``; trained with the paper's stage-1 loss.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from jaxtyping import Float
from torch import Tensor, nn

from egopose.baselines.common import BaselineConfig, BaselineOutput, PoseHeads
from egopose.models.blocks import check_shape

__all__ = [
    "FEATURES_PER_FRAME",
    "HeadOnly",
    "HeadOnlyConfig",
    "canonical_frames",
    "head_trajectory_features",
]

FEATURES_PER_FRAME = 12
"""``R_canon_cam`` (9) and ``p_canon_cam`` (3) per window frame."""


@dataclass(frozen=True)
class HeadOnlyConfig(BaselineConfig):
    """Sizes of :class:`HeadOnly`.

    Attributes:
        window: camera poses per estimate, ending at the current frame (30 = 1 s at 30 fps, the
            motion history image's window).
        hidden: width of the MLP.
        layers: hidden layers of the MLP.
    """

    window: int = 30
    hidden: int = 256
    layers: int = 3

    def __post_init__(self) -> None:
        self._check_positive_ints(("window", "hidden", "layers"))

    @property
    def feature_dim(self) -> int:
        return FEATURES_PER_FRAME * self.window


def canonical_frames(Ts_world_cam: Float[np.ndarray, "*b 4 4"]) -> Float[np.ndarray, "*b 4 4"]:
    """``T_world_canon`` of each camera pose: yaw-only axes, origin on the floor below the camera.

    Example:
        >>> T = np.eye(4); T[:3, 3] = [1.0, 1.6, 2.0]
        >>> canonical_frames(T)[:3, 3].tolist()
        [1.0, 0.0, 2.0]
    """
    Ts = np.asarray(Ts_world_cam, dtype=np.float64)
    if Ts.shape[-2:] != (4, 4):
        raise ValueError(f"Ts_world_cam has shape {Ts.shape}, want (..., 4, 4)")
    heading = Ts[..., :3, 2] - Ts[..., :3, 1]  # f + u in the world (camera +z and −y)
    yaw = np.arctan2(heading[..., 0], heading[..., 2])
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.zeros(Ts.shape, dtype=np.float64)
    out[..., 0, 0], out[..., 0, 2] = c, s
    out[..., 1, 1] = 1.0
    out[..., 2, 0], out[..., 2, 2] = -s, c
    out[..., 0, 3], out[..., 2, 3] = Ts[..., 0, 3], Ts[..., 2, 3]
    out[..., 3, 3] = 1.0
    return out


def head_trajectory_features(
    Ts_world_cam: Float[np.ndarray, "*b w 4 4"],
) -> Float[np.ndarray, "*b f"]:
    """The yaw- and translation-invariant conditioning of a window of camera poses.

    Args:
        Ts_world_cam: ``(..., W, 4, 4)`` camera poses, oldest first; the last is the current one.

    Returns:
        ``(..., 12 W)`` float64: per frame ``R_canon_cam`` (row-major) then ``p_canon_cam``, in
        the current frame's canonical frame (:func:`canonical_frames`).
    """
    Ts = np.asarray(Ts_world_cam, dtype=np.float64)
    if Ts.ndim < 3 or Ts.shape[-2:] != (4, 4):
        raise ValueError(f"Ts_world_cam has shape {Ts.shape}, want (..., W, 4, 4)")
    T_world_canon = canonical_frames(Ts[..., -1, :, :])
    R_canon_world = np.swapaxes(T_world_canon[..., :3, :3], -1, -2)
    R = R_canon_world[..., None, :, :] @ Ts[..., :3, :3]
    offset = Ts[..., :3, 3] - T_world_canon[..., None, :3, 3]
    p = (R_canon_world[..., None, :, :] @ offset[..., None])[..., 0]
    feats = np.concatenate([R.reshape(*R.shape[:-2], 9), p], axis=-1)
    return feats.reshape(*feats.shape[:-2], -1)


class HeadOnly(nn.Module):
    """MLP on :func:`head_trajectory_features` → keypoints, ``f``, ``u``."""

    def __init__(self, cfg: HeadOnlyConfig) -> None:
        super().__init__()
        self.cfg = cfg
        layers: list[nn.Module] = []
        d = cfg.feature_dim
        for _ in range(cfg.layers):
            layers += [nn.Linear(d, cfg.hidden), nn.LayerNorm(cfg.hidden), nn.ReLU(inplace=True)]
            d = cfg.hidden
        self.trunk = nn.Sequential(*layers)
        self.heads = PoseHeads(cfg.hidden, cfg.hidden)

    def forward(self, features: Float[Tensor, "b f"]) -> BaselineOutput:
        check_shape(features, (None, self.cfg.feature_dim), "HeadOnly features")
        keypoints, f, u = self.heads(self.trunk(features))
        return BaselineOutput(keypoints, f, u)
