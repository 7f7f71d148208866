"""Runtime: the streaming estimator, ONNX export and latency (docs/runtime.md), device
trajectories and calibration (docs/trajectories.md).

Readers convert TUM, Project Aria MPS, COLMAP and EuRoC / ORB-SLAM3 trajectories into a
:class:`Trajectory` in our conventions (docs/conventions.md); :func:`calibrate_squat` recovers up,
scale, the wearer's height and the floor of a monocular SLAM trajectory from a stand-then-squat
segment (paper 3.2.1).
"""

from egopose.runtime.calibration import (
    SQUAT_DROP_RATIO,
    SQUAT_DROP_RATIO_STD,
    SQUAT_LEAN_DEG,
    STANDING_CAM_HEIGHT_RATIO,
    Calibration,
    CalibrationError,
    calibrate_squat,
    floor_from_standing,
)
from egopose.runtime.latency import measure_latency
from egopose.runtime.onnx_export import export_run
from egopose.runtime.streaming import (
    EgoPose,
    StreamConfig,
    StreamingEstimator,
    load_run_networks,
    reposition_to_world,
)
from egopose.runtime.trajectory import (
    FORMATS,
    Trajectory,
    TrajectoryError,
    read_aria_mps,
    read_colmap_images,
    read_euroc,
    read_trajectory,
    read_tum,
)

__all__ = [
    "EgoPose",
    "StreamConfig",
    "StreamingEstimator",
    "export_run",
    "load_run_networks",
    "measure_latency",
    "reposition_to_world",
    "FORMATS",
    "SQUAT_DROP_RATIO",
    "SQUAT_DROP_RATIO_STD",
    "SQUAT_LEAN_DEG",
    "STANDING_CAM_HEIGHT_RATIO",
    "Calibration",
    "CalibrationError",
    "Trajectory",
    "TrajectoryError",
    "calibrate_squat",
    "floor_from_standing",
    "read_aria_mps",
    "read_colmap_images",
    "read_euroc",
    "read_trajectory",
    "read_tum",
]
