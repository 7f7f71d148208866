"""The typed records a dataset reader gives: one frame (:class:`Sample`) and a batch of them.

Design. A :class:`Sample` holds numpy views of one frame of a sequence file (docs/dataset.md;
geometry: docs/conventions.md); the per-pixel fields a reader was not asked for are ``None``.
:func:`collate_samples` stacks samples into a :class:`SampleBatch` of torch tensors, images
channels-first as the models take them (torch is imported only there).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from jaxtyping import Bool, Float, UInt8

__all__ = ["Sample", "SampleBatch", "collate_samples"]


@dataclass(frozen=True, eq=False)
class Sample:
    """One frame of a synthetic sequence (docs/dataset.md; geometry: docs/conventions.md).

    Attributes:
        sequence_id, subject, source: provenance.
        frame_index: frame number in the sequence; ``time_s = frame_index / fps``.
        time_s: the frame's time.
        keypoints_body_m: ``(17, 3)`` keypoints in the body-local frame.
        keypoints_cam_m: ``(17, 3)`` keypoints in the camera frame.
        f_body, u_body: ``(3,)`` the camera's forward and up axes in the body-local frame.
        T_world_cam, T_world_body: ``(4, 4)`` camera and body-local frame in the world.
        cam_height_m: camera height above the floor.
        g: camera height / standing camera height.
        uv: ``(17, 2)`` keypoint pixels; ``in_fov`` / ``visible`` ``(17,)`` bool.
        hand_uv: ``(2, 2)`` left/right hand centre pixels; ``hand_in_fov`` / ``hand_visible``.
        mask: ``(H, W)`` bool foreground, or ``None`` when not requested.
        labels: ``(H, W)`` uint8 part labels, or ``None``.
        rgb: ``(H, W, 3)`` uint8 composite, or ``None``.
        motion: ``(13, window)`` motion history window ending at this frame, or ``None``.
    """

    sequence_id: str
    subject: str
    source: str
    frame_index: int
    time_s: float
    keypoints_body_m: Float[np.ndarray, "17 3"]
    keypoints_cam_m: Float[np.ndarray, "17 3"]
    f_body: Float[np.ndarray, "xyz=3"]
    u_body: Float[np.ndarray, "xyz=3"]
    T_world_cam: Float[np.ndarray, "4 4"]
    T_world_body: Float[np.ndarray, "4 4"]
    cam_height_m: float
    g: float
    uv: Float[np.ndarray, "17 2"]
    in_fov: Bool[np.ndarray, "k=17"]
    visible: Bool[np.ndarray, "k=17"]
    hand_uv: Float[np.ndarray, "2 2"]
    hand_in_fov: Bool[np.ndarray, "hand=2"]
    hand_visible: Bool[np.ndarray, "hand=2"]
    mask: Bool[np.ndarray, "h w"] | None = None
    labels: UInt8[np.ndarray, "h w"] | None = None
    rgb: UInt8[np.ndarray, "h w 3"] | None = None
    motion: Float[np.ndarray, "13 window"] | None = None


@dataclass(frozen=True, eq=False)
class SampleBatch:
    """A batch of samples as torch tensors (images channels-first, as models take them).

    ``rgb`` is float32 ``(B, 3, H, W)`` in [0, 1]; ``mask`` bool ``(B, H, W)``; ``labels`` int64
    ``(B, H, W)``; ``motion`` ``(B, 13, window)``; the pose fields keep their per-sample shapes
    with a leading ``B``. Per-pixel fields not read are ``None``.
    """

    keypoints_body_m: Any
    f_body: Any
    u_body: Any
    g: Any
    T_world_cam: Any
    uv: Any
    visible: Any
    in_fov: Any
    hand_uv: Any
    hand_visible: Any
    mask: Any = None
    labels: Any = None
    rgb: Any = None
    motion: Any = None
    sequence_ids: tuple[str, ...] = ()
    frame_indices: tuple[int, ...] = ()


def _stack_field(samples: Sequence[Sample], name: str, dtype: Any = None) -> Any:
    """Field ``name`` of every sample stacked into a tensor (``None`` if any sample lacks it).

    Module level, not a closure: the jaxtyping test hook would re-decorate a closure per batch.
    """
    import torch

    values = [getattr(s, name) for s in samples]
    if any(v is None for v in values):
        return None
    t = torch.from_numpy(np.stack([np.asarray(v) for v in values]))
    return t if dtype is None else t.to(dtype)


def collate_samples(samples: Sequence[Sample]) -> SampleBatch:
    """Stack :class:`Sample` records into a :class:`SampleBatch` (``collate_fn`` for DataLoader)."""
    import torch

    stack = functools.partial(_stack_field, samples)
    rgb = stack("rgb")
    if rgb is not None:
        rgb = rgb.permute(0, 3, 1, 2).to(torch.float32).div_(255.0)
    return SampleBatch(
        keypoints_body_m=stack("keypoints_body_m"),
        f_body=stack("f_body"),
        u_body=stack("u_body"),
        g=torch.tensor([s.g for s in samples], dtype=torch.float32),
        T_world_cam=stack("T_world_cam"),
        uv=stack("uv"),
        visible=stack("visible"),
        in_fov=stack("in_fov"),
        hand_uv=stack("hand_uv"),
        hand_visible=stack("hand_visible"),
        mask=stack("mask"),
        labels=stack("labels", torch.int64),
        rgb=rgb,
        motion=stack("motion"),
        sequence_ids=tuple(s.sequence_id for s in samples),
        frame_indices=tuple(s.frame_index for s in samples),
    )
