"""Features computed from camera poses and images: the motion history image (paper 3.2.1)."""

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
)

__all__ = [
    "HEIGHT_ROW",
    "MHI_ROW_LABELS",
    "NUM_MHI_ROWS",
    "ROTATION_ROWS",
    "TRANSLATION_ROWS",
    "MotionHistoryConfig",
    "mhi_windows",
    "motion_history_image",
    "motion_history_windows",
]
