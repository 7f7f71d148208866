"""The shape net's training task (paper 3.4): composites against the rendered masks.

Inputs: the stored composite and mask of each frame at the net's ``image_size`` (composites
area-resized, masks by area fraction, :mod:`egopose.runs.inputs`), rebuilt at every step into a
fresh composite by :func:`egopose.training.shape_augment.recompose` when the run's
``shape_augment`` steps are on (new background, re-dressed body, empty views, another sensor; the
part labels it needs are kept in the pool at half the net's size and enlarged by repetition).
The draws of a step are a function of the run's seed and the step's frames, so a resumed run
builds the same batches.

Loss: per-pixel binary cross-entropy plus ``dice_weight`` × the soft Dice loss over the batch
(``1 − 2ΣPM / (ΣP + ΣM)``), which weighs a small foreground as much as a large one as the IoU
does. Validation: loss and IoU on held-out subjects (stored composites, never augmented) next to
the training pool's IoU.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from egopose.models import ModelConfig, ShapeNet
from egopose.runs.config import RunConfig
from egopose.runs.inputs import mask_camera, resize_mask, resize_rgb
from egopose.runs.train_config import Precision
from egopose.training.data import FrameBatch, FramePool, TrainingData
from egopose.training.metrics import VAL_BATCH, evenly, validate_pools
from egopose.training.shape_augment import BackgroundBank, ShapeAugment, recompose

__all__ = ["BACKGROUND_BANK_SIZE", "ShapeTask", "labels_size_for", "soft_dice_loss"]

BACKGROUND_BANK_SIZE = 384
"""Procedural backgrounds drawn per run (each seen at any rotation, mirrored or not)."""


def labels_size_for(model_cfg: ModelConfig) -> int:
    """The side the pool keeps part labels at for this net: half its input."""
    return model_cfg.image_size // 2


def soft_dice_loss(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``1 − (2 Σ p·m + 1) / (Σ p + Σ m + 1)`` over the whole batch (``p = σ(logits)``)."""
    p = torch.sigmoid(logits)
    m = mask.to(p.dtype)
    return 1.0 - (2.0 * (p * m).sum() + 1.0) / (p.sum() + m.sum() + 1.0)


class ShapeTask:
    """The shape net on fresh composites against rendered masks (module docstring)."""

    def __init__(
        self,
        model_cfg: ModelConfig,
        data: TrainingData,
        *,
        val_max_frames: int,
        augment: ShapeAugment | None = None,
        seed: int = 0,
        dice_weight: float = 0.5,
        precision: Precision = "fp32",
    ) -> None:
        self.cfg = model_cfg
        self.data = data
        self.model = ShapeNet(model_cfg)
        self.channels_last = precision == "bf16"
        if self.channels_last:
            # oneDNN's bf16 convolutions are fastest on NHWC tensors (the fresh composites are
            # built so); the checkpoints are written contiguous either way.
            self.model.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        self.num_train = len(data.train)
        self.val_max_frames = val_max_frames
        self.run_config = RunConfig(stage="shape", model=model_cfg, dataset=data.info)
        self.augment = augment if augment is not None and augment.enabled else None
        self.seed = seed
        self.dice_weight = dice_weight
        n = model_cfg.image_size
        camera = mask_camera(data.train.camera, n)
        self.circle = np.asarray(camera.valid_mask(), bool)
        self.bank = None
        if self.augment is not None:
            if (self.augment.on("recolour") or self.augment.on("prints")) and (
                data.train.labels is None or data.train.labels_size * 2 != n
            ):
                raise ValueError(
                    f"the recolour and prints steps need the pool's part labels at {n // 2} px"
                )
            if self.augment.on("background") or self.augment.on("negatives"):
                self.bank = BackgroundBank(camera, BACKGROUND_BANK_SIZE, seed)

    def _inputs(self, batch: FrameBatch) -> tuple[torch.Tensor, torch.Tensor]:
        assert batch.rgb is not None and batch.mask is not None
        n = self.cfg.image_size
        return resize_rgb(batch.rgb, n), resize_mask(batch.mask, n)

    def _recompose(
        self, batch: FrameBatch, rgb: torch.Tensor, mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        assert self.augment is not None
        n = self.cfg.image_size
        if batch.labels is not None:
            labels = np.repeat(np.repeat(batch.labels.numpy(), 2, axis=1), 2, axis=2)
        else:
            labels = np.zeros((len(batch.indices), n, n), np.uint8)
        draws = [self.seed, 0x5A9, *batch.indices.tolist(), *batch.mirrored.astype(int).tolist()]
        rng = np.random.default_rng(draws)
        images, masks = recompose(
            rgb.permute(0, 2, 3, 1).numpy(),
            mask.numpy(),
            labels,
            part_names=self.data.train.part_names,
            circle=self.circle,
            bank=self.bank,
            rng=rng,
            config=self.augment,
        )
        rgb = torch.from_numpy(images).permute(0, 3, 1, 2)  # channels-last memory
        return rgb if self.channels_last else rgb.contiguous(), torch.from_numpy(masks)

    def train_batch(self, indices: np.ndarray, mirror: np.ndarray, device: torch.device) -> Any:
        batch = self.data.train.batch(indices, mirror)
        rgb, mask = self._inputs(batch)
        if self.augment is not None:
            rgb, mask = self._recompose(batch, rgb, mask)
        return rgb.to(device), mask.to(device)

    def loss(self, model: torch.nn.Module, batch: Any) -> tuple[torch.Tensor, dict[str, float]]:
        rgb, mask = batch
        logits = model(rgb)[:, 0].float()  # a bf16 step's logits: the losses in fp32
        bce = F.binary_cross_entropy_with_logits(logits, mask.float())
        if not self.dice_weight:
            return bce, {"bce": float(bce.detach())}
        dice = soft_dice_loss(logits, mask)
        terms = {"bce": float(bce.detach()), "dice": float(dice.detach())}
        return bce + self.dice_weight * dice, terms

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
