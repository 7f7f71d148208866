"""The shape net's training task (paper 3.4): the RGB composites against the rendered masks.

Loss: per-pixel binary cross-entropy, at the net's ``image_size`` (composites area-resized, masks
by area fraction, :mod:`egopose.runs.inputs`); validation: loss and IoU on held-out subjects next
to the training pool's IoU.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from egopose.models import ModelConfig, ShapeNet
from egopose.runs.config import RunConfig
from egopose.runs.inputs import resize_mask, resize_rgb
from egopose.training.data import FrameBatch, FramePool, TrainingData
from egopose.training.metrics import VAL_BATCH, evenly, validate_pools

__all__ = ["ShapeTask"]


class ShapeTask:
    """The shape net on composites against rendered masks (binary cross-entropy)."""

    def __init__(self, model_cfg: ModelConfig, data: TrainingData, *, val_max_frames: int) -> None:
        self.cfg = model_cfg
        self.data = data
        self.model = ShapeNet(model_cfg)
        self.num_train = len(data.train)
        self.val_max_frames = val_max_frames
        self.run_config = RunConfig(stage="shape", model=model_cfg, dataset=data.info)

    def _inputs(self, batch: FrameBatch) -> tuple[torch.Tensor, torch.Tensor]:
        assert batch.rgb is not None and batch.mask is not None
        n = self.cfg.image_size
        return resize_rgb(batch.rgb, n), resize_mask(batch.mask, n)

    def train_batch(self, indices: np.ndarray, mirror: np.ndarray, device: torch.device) -> Any:
        rgb, mask = self._inputs(self.data.train.batch(indices, mirror))
        return rgb.to(device), mask.to(device)

    def loss(self, model: torch.nn.Module, batch: Any) -> tuple[torch.Tensor, dict[str, float]]:
        rgb, mask = batch
        logits = model(rgb)[:, 0]
        bce = F.binary_cross_entropy_with_logits(logits, mask.float())
        return bce, {"bce": float(bce.detach())}

    def _score(self, model: torch.nn.Module, pool: FramePool, device: torch.device) -> dict:
        inter = union = 0.0
        losses = []
        for chunk in np.array_split(
            evenly(len(pool), self.val_max_frames), max(1, math.ceil(len(pool) / VAL_BATCH))
        ):
            if not len(chunk):
                continue
            rgb, mask = self._inputs(pool.batch(chunk))
            logits = model(rgb.to(device))[:, 0]
            mask = mask.to(device)
            losses.append(
                float(F.binary_cross_entropy_with_logits(logits, mask.float())) * len(chunk)
            )
            pred = logits > 0
            inter += float((pred & mask).sum())
            union += float((pred | mask).sum())
        n = min(len(pool), self.val_max_frames)
        return {"loss": sum(losses) / max(n, 1), "iou": inter / union if union else 1.0}

    def validate(self, model: torch.nn.Module, device: torch.device) -> dict[str, float]:
        return validate_pools(lambda pool: self._score(model, pool, device), self.data, "iou")
