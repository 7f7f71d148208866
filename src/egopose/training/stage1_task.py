"""Stage 1's training task (paper 3.4): any variant, with the paper's loss.

Inputs: the motion history windows and the shape input, i.e. the mask the trained shape net
predicts (``--shape-run``, the paper's order) or the rendered mask (``--gt-mask``), or the hand
heat maps of the ``hand_map`` variant (:class:`~egopose.training.frame_inputs.PoseInputs`). Loss:
:func:`egopose.losses.total_loss` (stage 1), ``L_c`` against the same mask. ``stage1_rnn`` trains
on clips of ``clip_frames`` consecutive frames (one clip per batch element; a sequence shorter than
a clip gives one clip padded with its first frame, :meth:`FramePool.clips`). The shape run is
recorded with its weights' sha256 (:func:`egopose.runs.folder.upstream_ref`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from egopose.losses import total_loss
from egopose.models import ModelConfig, build_stage1
from egopose.runs.config import MaskSource, RunConfig
from egopose.runs.folder import upstream_ref
from egopose.runs.networks import load_shape_net
from egopose.training.data import FramePool, TrainingData
from egopose.training.frame_inputs import (
    PoseBatch,
    PoseInputs,
    flat_clips,
    pose_batch_to,
    precompute_shape_masks,
)
from egopose.training.metrics import (
    MetricSums,
    evenly,
    pose_metrics,
    validate_pools,
    validation_chunks,
)

__all__ = ["Stage1Task"]


def _mask_source(cfg: ModelConfig, gt_mask: bool, shape_run: Path | None) -> MaskSource | None:
    if gt_mask and shape_run is not None:
        raise ValueError("give either --gt-mask or --shape-run, not both")
    if gt_mask:
        return "gt"
    if shape_run is not None:
        return "shape_net"
    if cfg.variant in ("full", "shape_only", "no_height", "stage1_rnn"):
        raise ValueError(
            f"variant {cfg.variant!r} needs a mask: --shape-run RUN (a trained shape net, the "
            "paper's order) or --gt-mask"
        )
    return None  # motion_only / hand_map without a mask: no L_c


class Stage1Task:
    """Stage 1 (any variant) with the paper's loss."""

    def __init__(
        self,
        model_cfg: ModelConfig,
        data: TrainingData,
        *,
        gt_mask: bool,
        shape_run: Path | None,
        val_max_frames: int,
        clip_frames: int = 16,
        precompute_masks: bool = True,
        progress: bool = False,
    ) -> None:
        self.cfg = model_cfg
        self.data = data
        source = _mask_source(model_cfg, gt_mask, shape_run)
        shape_ref = None if shape_run is None else upstream_ref(shape_run, "shape")
        shape_net = None if shape_ref is None else load_shape_net(shape_ref.path)[0]
        self.inputs = PoseInputs(
            model_cfg,
            data.train.camera,
            data.info.head_to_camera_m,
            mask_source=source,
            shape_net=shape_net,
        )
        if precompute_masks and shape_ref is not None:
            precompute_shape_masks(self.inputs, data, shape_ref, progress)
        self.model = build_stage1(model_cfg)
        self.clip = clip_frames if model_cfg.variant == "stage1_rnn" else 1
        self.train_clips = data.train.clips(self.clip)
        self.num_train = len(self.train_clips)
        if self.num_train == 0:
            raise ValueError("the training pool has no frames")
        self.val_max_frames = val_max_frames
        self.run_config = RunConfig(
            stage="stage1",
            model=model_cfg,
            dataset=data.info,
            mask_source=source,
            clip_frames=self.clip,
            loss_weights=self.inputs.weights,
            upstream=() if shape_ref is None else (shape_ref,),
        )

    def _batch(self, pool: FramePool, clips: np.ndarray, mirror: np.ndarray) -> PoseBatch:
        frames = pool.batch(
            clips.reshape(-1), np.repeat(mirror, self.clip), rgb=self.inputs.needs_rgb
        )
        return self.inputs.build(frames, self.clip, pool.width)

    def train_batch(self, indices: np.ndarray, mirror: np.ndarray, device: torch.device) -> Any:
        return pose_batch_to(
            self._batch(self.data.train, self.train_clips[indices], mirror), device
        )

    def loss(self, model: torch.nn.Module, batch: Any) -> tuple[torch.Tensor, dict[str, float]]:
        out = flat_clips(model(batch.mhi, batch.shape_input), batch.clip)
        return total_loss(out, batch.target, self.inputs.weights, stage=1)

    def _score(self, model: torch.nn.Module, pool: FramePool, device: torch.device) -> dict:
        clips_all = pool.clips(self.clip)
        clips = clips_all[evenly(len(clips_all), max(1, self.val_max_frames // self.clip))]
        sums = MetricSums()
        for chunk in validation_chunks(clips):
            batch = pose_batch_to(self._batch(pool, chunk, np.zeros(len(chunk), bool)), device)
            out = flat_clips(model(batch.mhi, batch.shape_input), batch.clip)
            loss, _ = total_loss(out, batch.target, self.inputs.weights, stage=1)
            t = batch.target
            m = pose_metrics(out.keypoints, t.keypoints_body_m, out.f, out.u, t.f_body, t.u_body)
            sums.add(float(loss), m)
        return sums.means()

    def validate(self, model: torch.nn.Module, device: torch.device) -> dict[str, float]:
        return validate_pools(lambda pool: self._score(model, pool, device), self.data, "mpjpe_cm")
