"""Camera models: the fisheye camera (equidistant / Kannala–Brandt), the OCamCalib
omnidirectional camera and the head rig.

Conventions (OpenCV camera frame, pixel centres at integers): docs/conventions.md.
"""

from egopose.camera.distortion import (
    kb_distort,
    kb_distort_theta,
    kb_undistort,
    kb_undistort_theta,
)
from egopose.camera.fisheye import FisheyeCamera
from egopose.camera.intrinsics import normalized_to_pixels, pixels_to_normalized
from egopose.camera.ocam import OCamCamera
from egopose.camera.projection import equidistant_project, equidistant_unproject, ray_theta

CameraModel = FisheyeCamera | OCamCamera
"""A real camera's lens as egopose reads it (docs/camera.md); the training camera is always a
:class:`FisheyeCamera`. Both give ``project``, ``unproject``, ``pixel_rays``, ``valid_mask``,
``scaled``, ``pixels_per_radian`` and ``to_dict``."""

__all__ = [
    "CameraModel",
    "FisheyeCamera",
    "OCamCamera",
    "equidistant_project",
    "equidistant_unproject",
    "kb_distort",
    "kb_distort_theta",
    "kb_undistort",
    "kb_undistort_theta",
    "normalized_to_pixels",
    "pixels_to_normalized",
    "ray_theta",
]

from egopose.camera.rig import (  # noqa: E402
    CameraTrajectory,
    HeadRigConfig,
    head_camera,
    sample_mount_jitter,
)
from egopose.skeleton.height import REFERENCE_HEIGHT_M  # noqa: E402

__all__ += [
    "REFERENCE_HEIGHT_M",
    "CameraTrajectory",
    "HeadRigConfig",
    "head_camera",
    "sample_mount_jitter",
]
