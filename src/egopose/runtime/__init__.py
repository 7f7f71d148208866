"""Runtime: the streaming estimator, ONNX export and latency, and the real-video path
(``egopose infer``); docs/runtime.md. What a user's device gives (trajectories, calibration,
camera files, video I/O) is :mod:`egopose.device`.
"""

from egopose.runtime.backends import load_run_networks
from egopose.runtime.latency import measure_latency
from egopose.runtime.onnx_export import export_run
from egopose.runtime.reposition import reposition_to_world
from egopose.runtime.stream_config import EgoPose, StreamConfig
from egopose.runtime.streaming import StreamingEstimator

__all__ = [
    "EgoPose",
    "StreamConfig",
    "StreamingEstimator",
    "export_run",
    "load_run_networks",
    "measure_latency",
    "reposition_to_world",
]
