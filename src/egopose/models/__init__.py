"""The networks of the pipeline (paper 3.2–3.3): shape net, motion feature net, shape feature net
with the balancer, stage-1 fusion (and its recurrent ablation), stage-2 refinement.

Layers, sizes and costs of every network at both presets: docs/models.md. Geometry conventions:
docs/conventions.md.
"""

from egopose.models.config import PRESETS, VARIANTS, ModelConfig, Variant
from egopose.models.motion_net import MotionFeatureNet
from egopose.models.shape_net import (
    ShapeFeatureNet,
    ShapeNet,
    coordinate_maps,
    hand_heatmaps,
    mask_to_shape_input,
)
from egopose.models.stage1 import Stage1, Stage1Features, Stage1Output, Stage1RNN, build_stage1
from egopose.models.stage2 import Stage2

__all__ = [
    "PRESETS",
    "VARIANTS",
    "ModelConfig",
    "MotionFeatureNet",
    "ShapeFeatureNet",
    "ShapeNet",
    "Stage1",
    "Stage1Features",
    "Stage1Output",
    "Stage1RNN",
    "Stage2",
    "Variant",
    "build_stage1",
    "coordinate_maps",
    "hand_heatmaps",
    "mask_to_shape_input",
]
