"""Camera models: the fisheye camera (equidistant / Kannala–Brandt) and, later, the head rig.

Conventions (OpenCV camera frame, pixel centres at integers): docs/conventions.md.
"""

from egopose.camera.fisheye import (
    FisheyeCamera,
    equidistant_project,
    equidistant_unproject,
    kb_distort,
    kb_distort_theta,
    kb_undistort,
    kb_undistort_theta,
    normalized_to_pixels,
    pixels_to_normalized,
    ray_theta,
)

__all__ = [
    "FisheyeCamera",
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
    REFERENCE_HEIGHT_M,
    CameraTrajectory,
    HeadRigConfig,
    head_camera,
    sample_mount_jitter,
)

__all__ += [
    "REFERENCE_HEIGHT_M",
    "CameraTrajectory",
    "HeadRigConfig",
    "head_camera",
    "sample_mount_jitter",
]
