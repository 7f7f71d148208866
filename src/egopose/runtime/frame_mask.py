"""One frame of a user's camera through the training camera and a run's shape net: what the
networks would see of the wearer (``egopose show mask``, docs/runtime.md "See what it sees").

The frame goes the way ``egopose infer`` takes it: :class:`~egopose.device.LensRemap` into the
run's training camera (through the camera's mounting rotation ``R_train_cam``), then the
streaming estimator's own steps: :func:`~egopose.runtime.frame_input.image_to_tensor`,
:func:`~egopose.runs.inputs.resize_rgb` to the shape net's input and
:func:`~egopose.runs.inputs.mask_from_logits`. The mask is at the shape net's image size (the
training camera scaled to it, :func:`~egopose.runs.inputs.mask_camera`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from jaxtyping import Bool, Float, UInt8

from egopose.camera import CameraModel, FisheyeCamera
from egopose.device import LensRemap
from egopose.models import ShapeNet
from egopose.runs import RunShapeNet
from egopose.runs.inputs import mask_camera, mask_from_logits, resize_rgb
from egopose.runtime.frame_input import image_to_tensor

__all__ = ["FrameMask", "frame_mask", "shape_net_mask"]


@dataclass(frozen=True, eq=False)
class FrameMask:
    """A user's frame, remapped, and the shape net's mask of it.

    Attributes:
        frame: ``(H_s, W_s, 3)`` uint8 RGB, the frame as the camera gave it.
        remapped: ``(H_t, W_t, 3)`` uint8 RGB, the frame in the training camera.
        mask: ``(n, n)`` bool, the predicted foreground at the shape net's image size ``n``.
        mask_camera: the training camera scaled to ``n`` (the mask's pixels).
        remap: the lens remap (its ``coverage``: the share of the training camera's image
            circle the real lens sees).
        shape_run: the shape run whose net predicted the mask.
    """

    frame: UInt8[np.ndarray, "hs ws 3"]
    remapped: UInt8[np.ndarray, "ht wt 3"]
    mask: Bool[np.ndarray, "n n"]
    mask_camera: FisheyeCamera
    remap: LensRemap
    shape_run: Path


def shape_net_mask(
    net: ShapeNet, image: UInt8[np.ndarray, "h w 3"], camera: FisheyeCamera
) -> Bool[np.ndarray, "n n"]:
    """The shape net's foreground of a frame already in the training ``camera`` (the streaming
    estimator's steps; module docstring)."""
    rgb = image_to_tensor(image, camera.height, camera.width)
    with torch.no_grad():
        logits = net(resize_rgb(rgb, net.cfg.image_size))
    return mask_from_logits(logits)[0].cpu().numpy()


def frame_mask(
    frame: UInt8[np.ndarray, "h w 3"],
    camera: CameraModel,
    shape: RunShapeNet,
    *,
    R_train_cam: Float[np.ndarray, "3 3"] | None = None,
) -> FrameMask:
    """Remap ``frame`` into the run's training camera and predict the wearer's mask.

    Args:
        frame: ``(H, W, 3)`` uint8 RGB at ``camera``'s size.
        camera: the real camera's lens.
        shape: the run's shape net and training camera (:func:`egopose.runs.load_run_shape_net`:
            a shape run, or a stage-1 / stage-2 run that records its shape run).
        R_train_cam: the camera's orientation in the training camera's frame (``None``: it looks
            where the training camera looks).

    Raises:
        ValueError: the frame's size is not the camera's, or the lens sees none of the training
            camera's image circle.
    """
    if frame.shape[:2] != (camera.height, camera.width):
        raise ValueError(
            f"the frame is {frame.shape[1]}x{frame.shape[0]} but the camera calibration is "
            f"{camera.width}x{camera.height} (W x H)"
        )
    remap = LensRemap.between(camera, shape.camera, R_train_cam)
    if remap.coverage <= 0.0:
        raise ValueError(
            "the camera's lens sees none of the training camera's image circle (check the camera "
            "JSON: its centre, focal length, fov_deg and R_train_cam)"
        )
    remapped = np.ascontiguousarray(remap(frame))
    mask = shape_net_mask(shape.net, remapped, shape.camera)
    return FrameMask(
        frame=frame,
        remapped=remapped,
        mask=mask,
        mask_camera=mask_camera(shape.camera, int(mask.shape[0])),
        remap=remap,
        shape_run=shape.shape_run,
    )
