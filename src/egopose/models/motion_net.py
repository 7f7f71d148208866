"""The motion feature net: a 2D CNN over the motion history image (paper 3.2.1).

The motion history image's rows and columns are defined in docs/conventions.md ("Motion history
image") and :mod:`egopose.features.motion_history`. Layer table: docs/models.md.

Design. The ``13 × T`` image is treated as a one-channel picture: two ``C`` stages (two 3×3
``B`` blocks each, stride 1), each followed by a 2×2 max pool with ``ceil_mode`` (13 × 30 →
7 × 15 → 4 × 8), so the odd last row — the height row — is pooled rather than dropped. The map is
flattened, not globally pooled: which row (rotation, translation or height component) and which
time offset a response comes from both matter, and a fully connected layer with ReLU gives the
``motion_feature_dim`` (512) motion feature.

NoHeight. The ``no_height`` variant multiplies the input by a fixed row mask that zeroes row
:data:`egopose.features.HEIGHT_ROW` *inside the network*, so the ablation holds whatever the data
pipeline feeds it (a dataset written with the height row, or one built with
``MotionHistoryConfig(include_height=False)``, whose row is already zero).
"""

from __future__ import annotations

import math

import torch
from jaxtyping import Float
from torch import Tensor, nn

from egopose.features.motion_history import HEIGHT_ROW
from egopose.models.blocks import check_shape, conv_stage
from egopose.models.config import ModelConfig

__all__ = ["MotionFeatureNet"]


class MotionFeatureNet(nn.Module):
    """``(B, mhi_rows, mhi_window)`` motion history windows → ``(B, motion_feature_dim)``.

    Args:
        cfg: the model config (``mhi_rows``, ``mhi_window``, ``motion_net_widths``,
            ``motion_feature_dim``, ``variant``).
    """

    row_mask: Float[Tensor, "r 1"]

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        c1, c2 = cfg.motion_net_widths
        self.conv = nn.Sequential(
            conv_stage(1, c1, stride=1),
            nn.MaxPool2d(kernel_size=2, stride=2, ceil_mode=True),
            conv_stage(c1, c2, stride=1),
            nn.MaxPool2d(kernel_size=2, stride=2, ceil_mode=True),
        )
        rows = math.ceil(math.ceil(cfg.motion_net_rows / 2) / 2)
        cols = math.ceil(math.ceil(cfg.mhi_window / 2) / 2)
        self.fc = nn.Sequential(
            nn.Flatten(), nn.Linear(c2 * rows * cols, cfg.motion_feature_dim), nn.ReLU()
        )
        row_mask = torch.ones(cfg.motion_net_rows, 1)
        if cfg.variant == "no_height":
            row_mask[HEIGHT_ROW] = 0.0
        self.register_buffer("row_mask", row_mask, persistent=False)

    def forward(self, mhi: Float[Tensor, "b r t"]) -> Float[Tensor, "b d"]:
        """Motion feature (after ReLU) of ``(B, motion_net_rows, mhi_window)`` windows (the
        paper's 13 rows, or 16 with the ``"window"`` attitude)."""
        rows = self.cfg.motion_net_rows
        check_shape(mhi, (None, rows, self.cfg.mhi_window), "MotionFeatureNet mhi")
        return self.fc(self.conv((mhi * self.row_mask)[:, None]))
