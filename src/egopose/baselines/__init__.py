"""The trainable baselines of the paper's table (docs/baselines.md).

* ``xr_egopose`` (:mod:`~egopose.baselines.xr_egopose`): ground-truth 2D keypoint heat maps in the
  fisheye view → encoder → 3D pose and head, with the heat-map reconstruction branch;
* ``pd_egopose`` (:mod:`~egopose.baselines.pd_egopose`): CNN + GRU on the enlarged motion history
  image, the paper's surrogate for optical flow, without the physics simulator;
* ``head_only`` (:mod:`~egopose.baselines.head_only`): the body from the head's 6-DoF trajectory
  with yaw- and translation-invariant conditioning (AvatarPoser / EgoAllo style).

Each is a network, a :class:`~egopose.baselines.tasks.BaselineTask` for
:func:`egopose.training.loop.train` (``egopose train xr_egopose|pd_egopose|head_only``) and a
predictor (:func:`~egopose.baselines.predictor.load_baseline`).
"""

from egopose.baselines.common import BaselineOutput, PoseHeads, window_frame_indices
from egopose.baselines.head_only import (
    HeadOnly,
    HeadOnlyConfig,
    canonical_frames,
    head_trajectory_features,
)
from egopose.baselines.pd_egopose import PDEgoPose, PDEgoPoseConfig, enlarge_mhi
from egopose.baselines.predictor import BaselinePredictor, load_baseline
from egopose.baselines.tasks import (
    BASELINE_STAGES,
    SPECS,
    BaselineSpec,
    BaselineTask,
    baseline_train_config,
    sequence_arrays,
)
from egopose.baselines.xr_egopose import (
    XREgoPose,
    XREgoPoseConfig,
    heatmap_reconstruction_loss,
    keypoint_heatmaps,
)

__all__ = [
    "BASELINE_STAGES",
    "SPECS",
    "BaselineOutput",
    "BaselinePredictor",
    "BaselineSpec",
    "BaselineTask",
    "HeadOnly",
    "HeadOnlyConfig",
    "PDEgoPose",
    "PDEgoPoseConfig",
    "PoseHeads",
    "XREgoPose",
    "XREgoPoseConfig",
    "baseline_train_config",
    "canonical_frames",
    "enlarge_mhi",
    "head_trajectory_features",
    "heatmap_reconstruction_loss",
    "keypoint_heatmaps",
    "load_baseline",
    "sequence_arrays",
    "window_frame_indices",
]
