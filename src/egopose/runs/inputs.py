"""The one builder of network inputs: frames (of a dataset or a live stream) → the tensors each
network of a run takes.

Design. Pure functions, shared by training (:mod:`egopose.training.frame_inputs`), evaluation
(:class:`egopose.evaluation.run_predictor.RunPredictor`) and streaming
(:class:`egopose.runtime.streaming.StreamingEstimator`), so the three cannot drift apart
(``tests/runs/test_inputs_parity.py`` asserts that evaluation and streaming agree frame by frame):

1. RGB: ``uint8 (B, H, W, 3)`` → ``(B, 3, H, W)`` float32 in [0, 1] (:func:`rgb_to_tensor`),
   resized to the shape net's input by :func:`resize_rgb` (area averaging when shrinking);
2. mask: shape-net logits > 0 (:func:`mask_from_logits`), or a rendered mask resized with
   :func:`resize_mask`; it lives at the shape net's resolution, with the camera scaled to it
   (:func:`mask_camera`);
3. shape input of stage 1 (:func:`shape_input`): the mask downsampled to ``mask_size``
   (:func:`egopose.models.mask_to_shape_input`), or the hand heat maps of the ``hand_map``
   variant;
4. motion window of stage 1: the dataset's stored motion history windows, or, live,
   :func:`motion_window` over the last camera poses (the same columns); with
   ``ModelConfig.attitude`` both append the attitude rows by
   :func:`egopose.features.with_attitude` from the current camera pose;
5. pose volume of stage 2 (:func:`volume_input`): the camera placed by stage 1's head pose
   (:func:`stage1_camera`) and :func:`egopose.features.pose_volume.pose_volume` of the mask.

Frames and axes: docs/conventions.md.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from jaxtyping import Bool, Float, UInt8
from torch import Tensor

from egopose.camera import FisheyeCamera
from egopose.features import mhi_windows, motion_history_image, with_attitude
from egopose.features.motion_history import MotionHistoryConfig
from egopose.features.pose_volume import camera_pose_from_head, pose_volume
from egopose.models import ModelConfig, hand_heatmaps, mask_to_shape_input
from egopose.skeleton.keypoints import HEAD

__all__ = [
    "mask_camera",
    "mask_from_logits",
    "motion_window",
    "resize_mask",
    "resize_rgb",
    "rgb_to_tensor",
    "shape_input",
    "stage1_camera",
    "volume_input",
]


def rgb_to_tensor(frames: UInt8[np.ndarray, "b h w 3"]) -> Float[Tensor, "b 3 h w"]:
    """``uint8 (B, H, W, 3)`` RGB frames → ``(B, 3, H, W)`` float32 in [0, 1] (``/ 255``)."""
    return torch.from_numpy(frames).permute(0, 3, 1, 2).to(torch.float32).div_(255.0)


def _shrink(x: Tensor, size: int) -> Tensor:
    """Area averaging of ``(B, C, H, W)`` to ``size × size``: the mean of each ``k × k`` cell
    when the sides are ``k`` times ``size`` (the same cells as ``interpolate(mode="area")``),
    else ``interpolate``.

    The cell means of a float32 CPU frame are OpenCV's ``INTER_AREA`` per image, on the
    frame's own memory when it is channels-last (as :func:`rgb_to_tensor` makes it) or has one
    channel: bitwise the ``avg_pool2d`` of the same cells for ``k = 2`` (to the last bit of
    float32 for larger ``k``) and 3-4× faster on one thread, which is a fifth of a shape-net
    training batch's preparation."""
    h, w = x.shape[-2:]
    if not (h == w and h % size == 0):
        return F.interpolate(x, size=(size, size), mode="area")
    if (
        x.device.type == "cpu"
        and x.dtype == torch.float32
        and x.shape[1] in (1, 3)
        and not x.requires_grad
    ):
        hwc = x[:, 0] if x.shape[1] == 1 else x.permute(0, 2, 3, 1)
        if hwc.is_contiguous() and len(hwc):
            frames = hwc.numpy()
            out = np.empty((len(frames), size, size, *frames.shape[3:]), np.float32)
            for k, frame in enumerate(frames):
                out[k] = cv2.resize(frame, (size, size), interpolation=cv2.INTER_AREA)
            t = torch.from_numpy(out)
            return t[:, None] if x.shape[1] == 1 else t.permute(0, 3, 1, 2)
    return F.avg_pool2d(x, h // size)


def resize_rgb(rgb: Float[Tensor, "b 3 h w"], size: int) -> Float[Tensor, "b 3 s s"]:
    """``(B, 3, H, W)`` → ``(B, 3, size, size)`` (area averaging when shrinking)."""
    if rgb.shape[-1] == size and rgb.shape[-2] == size:
        return rgb
    if rgb.shape[-1] > size:
        return _shrink(rgb, size)
    return F.interpolate(rgb, size=(size, size), mode="bilinear")


def resize_mask(mask: Bool[Tensor, "b h w"], size: int) -> Bool[Tensor, "b s s"]:
    """``(B, H, W)`` bool → ``(B, size, size)`` bool: foreground where the area fraction > 1/2
    (nearest when enlarging)."""
    if mask.shape[-1] == size and mask.shape[-2] == size:
        return mask
    x = mask[:, None].float()
    if mask.shape[-1] > size:
        return _shrink(x, size)[:, 0] > 0.5
    return F.interpolate(x, size=(size, size), mode="nearest")[:, 0] > 0.5


def mask_from_logits(logits: Float[Tensor, "b 1 n n"]) -> Bool[Tensor, "b n n"]:
    """The shape net's foreground: probability > 1/2 (logit > 0)."""
    return logits[:, 0] > 0.0


def mask_camera(camera: FisheyeCamera, mask_px: int) -> FisheyeCamera:
    """The camera at the mask's (square) resolution, for ``L_c`` and the pose volume."""
    return camera.scaled(mask_px, mask_px) if mask_px != camera.width else camera


def shape_input(
    cfg: ModelConfig,
    mask: Bool[Tensor, "b n n"] | None,
    *,
    hand_uv: Float[Tensor, "b 2 2"] | None = None,
    hand_visible: Bool[Tensor, "b 2"] | None = None,
    image_px: int | None = None,
) -> Float[Tensor, "b c s s"] | None:
    """Stage 1's shape input: ``(B, C, S, S)``, or ``None`` for a variant without the branch.

    ``hand_map``: the hand heat maps of ``hand_uv``/``hand_visible`` (pixels of an
    ``image_px`` image); other variants that use the shape branch: the mask downsampled to
    ``cfg.mask_size``.
    """
    if cfg.variant == "hand_map":
        assert hand_uv is not None and hand_visible is not None and image_px is not None
        return hand_heatmaps(
            hand_uv,
            hand_visible,
            image_size=image_px,
            size=cfg.mask_size,
            sigma_px=cfg.hand_map_sigma_px,
        )
    if cfg.uses_shape:
        assert mask is not None
        return mask_to_shape_input(mask, cfg.mask_size)
    return None


def motion_window(
    Ts_world_cam: Float[np.ndarray, "k 4 4"],
    config: MotionHistoryConfig,
    *,
    height_m: float,
    standing_cam_m: float,
    full: bool,
    attitude: bool = False,
) -> Float[np.ndarray, "r w"]:
    """The motion history window ending at the last of ``Ts_world_cam`` (float64).

    ``Ts_world_cam`` are the last ``k <= window + 1`` camera poses; ``full``: there are
    ``window + 1`` of them, and the first column (the motion *into* the oldest pose, unknown
    here) is dropped, so the columns equal those of the whole sequence. Fewer poses are padded
    as at a sequence's start (:func:`egopose.features.mhi_windows`). ``attitude`` appends the
    three attitude rows from the last pose (:func:`egopose.features.with_attitude`, the rule
    the training pool uses): ``(16, window)`` instead of ``(13, window)``.
    """
    cols = motion_history_image(
        Ts_world_cam, height_m, standing_cam_m, a=config.a, m=config.m, c=config.c
    )
    if full:
        cols = cols[:, 1:]
    window = mhi_windows(cols, config.window)[-1:]
    if attitude:
        window = with_attitude(window, np.asarray(Ts_world_cam, np.float64)[-1:])
    return window[0]


def stage1_camera(
    keypoints: Float[Tensor, "b 17 3"],
    f: Float[Tensor, "b 3"],
    u: Float[Tensor, "b 3"],
    head_to_camera_m: tuple[float, float, float],
) -> tuple[Float[Tensor, "b 3 3"], Float[Tensor, "b 3"]]:
    """``(R_body_cam, p_body_cam)``: the camera placed by stage 1's head keypoint and vectors."""
    return camera_pose_from_head(keypoints[:, HEAD], f, u, head_to_camera_m)


def volume_input(
    mask: Bool[Tensor, "b n n"],
    R_body_cam: Float[Tensor, "b 3 3"],
    p_body_cam: Float[Tensor, "b 3"],
    camera: FisheyeCamera,
    cfg: ModelConfig,
) -> Float[Tensor, "b 1 v v v"]:
    """Stage 2's pose volume of ``mask`` seen from the placed camera (``camera`` at the mask's
    resolution, :func:`mask_camera`); binary, ``cfg.volume_size`` voxels per side."""
    volume = pose_volume(
        mask, R_body_cam, p_body_cam, camera, size=cfg.volume_size, extent_m=cfg.volume_extent_m
    )
    return volume[:, None]
