"""What a user's device gives: camera trajectories, calibration, camera files, video.

Readers convert TUM, Project Aria MPS, COLMAP and EuRoC / ORB-SLAM3 trajectories into a
:class:`Trajectory` in our conventions (docs/conventions.md, docs/trajectories.md);
:func:`calibrate_squat` recovers up, scale, the wearer's height and the floor of a monocular
SLAM trajectory from a stand-then-squat segment (paper 3.2.1); :func:`read_camera_file` reads a
camera calibration (fisheye or OCamCalib) and its mounting (:mod:`egopose.device.mount`);
:class:`LensRemap` resamples a real lens into the training camera;
:func:`iter_video` / :class:`VideoWriter` decode and write video. Everything here converts at the
boundary into our conventions and depends only on ``geometry``, ``camera`` and ``atomic``.
"""

from egopose.device.aria import read_aria_mps
from egopose.device.calibration import (
    SQUAT_DROP_RATIO,
    SQUAT_DROP_RATIO_STD,
    SQUAT_LEAN_DEG,
    STANDING_CAM_HEIGHT_RATIO,
    Calibration,
    CalibrationError,
    calibrate_squat,
    floor_from_standing,
)
from egopose.device.camera_file import (
    CameraFile,
    CameraFileError,
    read_camera_file,
    read_camera_json,
)
from egopose.device.colmap import read_colmap_images
from egopose.device.euroc import read_euroc
from egopose.device.lens import LensRemap
from egopose.device.mount import (
    tilt_rotation,
    training_camera_poses,
    training_camera_trajectory,
)
from egopose.device.readers import FORMATS, TrajectoryFormat, read_trajectory
from egopose.device.trajectory import R_OURS_ZUP, Trajectory, TrajectoryError
from egopose.device.tum import read_tum
from egopose.device.video import VideoError, VideoWriter, iter_video, read_frame, video_info

__all__ = [
    "FORMATS",
    "R_OURS_ZUP",
    "SQUAT_DROP_RATIO",
    "SQUAT_DROP_RATIO_STD",
    "SQUAT_LEAN_DEG",
    "STANDING_CAM_HEIGHT_RATIO",
    "Calibration",
    "CalibrationError",
    "CameraFile",
    "CameraFileError",
    "LensRemap",
    "Trajectory",
    "TrajectoryError",
    "TrajectoryFormat",
    "VideoError",
    "VideoWriter",
    "calibrate_squat",
    "floor_from_standing",
    "iter_video",
    "read_aria_mps",
    "read_camera_file",
    "read_camera_json",
    "read_colmap_images",
    "read_euroc",
    "read_frame",
    "read_trajectory",
    "read_tum",
    "tilt_rotation",
    "training_camera_poses",
    "training_camera_trajectory",
    "video_info",
]
