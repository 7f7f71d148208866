"""Features computed from camera poses and images: the motion history image (paper 3.2.1) and
the pose volume of stage 2 (paper 3.3)."""

from egopose.features.attitude import (
    ATTITUDE_ROWS,
    NUM_ATTITUDE_ROWS,
    attitude_rows,
    gravity_in_camera,
    with_attitude,
)
from egopose.features.motion_history import (
    HEIGHT_ROW,
    MHI_ROW_LABELS,
    NUM_MHI_ROWS,
    ROTATION_ROWS,
    TRANSLATION_ROWS,
    MotionHistoryConfig,
    mhi_windows,
    motion_history_image,
    motion_history_windows,
    padded_window_frames,
    window_frame_indices,
)
from egopose.features.pose_volume import (
    HEAD_TO_CAMERA_M,
    camera_pose_from_head,
    head_to_camera_offsets_m,
    pose_volume,
    voxel_centres_body_m,
)

__all__ = [
    "ATTITUDE_ROWS",
    "NUM_ATTITUDE_ROWS",
    "attitude_rows",
    "gravity_in_camera",
    "with_attitude",
    "HEAD_TO_CAMERA_M",
    "HEIGHT_ROW",
    "MHI_ROW_LABELS",
    "NUM_MHI_ROWS",
    "ROTATION_ROWS",
    "TRANSLATION_ROWS",
    "MotionHistoryConfig",
    "camera_pose_from_head",
    "head_to_camera_offsets_m",
    "mhi_windows",
    "motion_history_image",
    "motion_history_windows",
    "padded_window_frames",
    "pose_volume",
    "voxel_centres_body_m",
    "window_frame_indices",
]
