"""Stage 2's training task (paper 3.4): refinement on the outputs of a frozen stage-1 run.

Inputs (:mod:`egopose.runs.inputs`): the pose volume of the mask placed by stage 1's head pose,
stage 1's motion feature and keypoints; loss :func:`egopose.losses.total_loss` (stage 2). The
frozen stage 1 is deterministic (eval mode), so its outputs are pure functions of
``(pool, frame, mirrored)`` and are memoised per frame, the pose volume as packed bits. The stage-1
run and its shape run are loaded by :func:`egopose.runs.networks.load_networks`, which verifies the
shape run's weights against the sha256 stage 1 recorded. Stage 2 is not defined on a
``stage1_rnn`` run (the paper ablates it at stage 1).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from egopose.losses import PosePrediction, PoseTarget, total_loss
from egopose.models import Stage2
from egopose.models.config import Stage2Design
from egopose.runs.config import CONFIG_NAME, MaskSource, RunConfig
from egopose.runs.folder import upstream_ref
from egopose.runs.inputs import stage1_camera, volume_input
from egopose.runs.networks import load_networks
from egopose.runs.tensors import CheckpointError
from egopose.training.data import FramePool, TrainingData
from egopose.training.fold_runs import load_fold_runs
from egopose.training.frame_inputs import (
    FrameMemo,
    PoseBatch,
    PoseInputs,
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

__all__ = ["Stage2Task"]


@dataclass(frozen=True, eq=False)
class _Stage2Batch:
    """Stage 2's inputs (CPU or device) and the pose target of a batch of frames."""

    volume: torch.Tensor
    motion_feature: torch.Tensor | None
    kp1: torch.Tensor
    f1: torch.Tensor
    u1: torch.Tensor
    target: PoseTarget


class Stage2Task:
    """Stage 2 on a frozen stage-1 run: pose volume + motion feature + stage-1 keypoints."""

    def __init__(
        self,
        data: TrainingData,
        *,
        stage1_run: Path,
        gt_mask: bool,
        val_max_frames: int,
        precompute_masks: bool = True,
        progress: bool = False,
        kp1_noise_m: float = 0.0,
        fold_runs: Sequence[Path] = (),
        design: Stage2Design = "paper",
    ) -> None:
        if not (math.isfinite(kp1_noise_m) and kp1_noise_m >= 0):
            raise ValueError(f"kp1_noise_m must be >= 0, got {kp1_noise_m}")
        self.data = data
        self.kp1_noise_m = float(kp1_noise_m)
        stage1_ref = upstream_ref(stage1_run, "stage1")
        # the stage-1 run's own shape run is verified by its weights' sha256 here, at training
        # time, as evaluation and streaming verify it later
        nets = load_networks(stage1_ref.path, shape_net=not gt_mask)
        s1_config = nets.config
        assert s1_config is not None
        cfg1 = nets.cfg1
        if cfg1.variant == "stage1_rnn":
            raise ValueError(
                f"{stage1_run}: stage 2 is not defined on a stage1_rnn run (the paper ablates "
                "the recurrent stage 1 without refinement)"
            )
        s1_data = s1_config.require_dataset()
        if s1_data.manifest_hash != data.info.manifest_hash:
            raise CheckpointError(
                f"{Path(stage1_run) / CONFIG_NAME}: stage 1 was trained on another dataset "
                f"(manifest hash {s1_data.manifest_hash[:12]}…)"
            )
        self.cfg = cfg1
        self.stage1 = nets.stage1
        shape_ref = s1_config.upstream_run("shape")
        source: MaskSource
        if gt_mask:
            source = "gt"
        elif shape_ref is not None:
            source = "shape_net"
        else:
            raise ValueError(
                f"{stage1_run} was trained without a shape net; pass --gt-mask for stage 2's "
                "pose volume"
            )
        self.inputs = PoseInputs(
            cfg1,
            data.train.camera,
            data.info.head_to_camera_m,
            mask_source=source,
            shape_net=nets.shape_net if source == "shape_net" else None,
        )
        if precompute_masks and source == "shape_net":
            assert shape_ref is not None
            precompute_shape_masks(self.inputs, data, shape_ref, progress)
        self._stage1_out = FrameMemo()
        # Out of fold (egopose.training.fold_runs): each training frame's stage-1 outputs come
        # from the fold run that left it out; their motion features are not stage 1's, so this
        # stage 2 goes without one.
        self.folds = load_fold_runs(fold_runs, s1_config, data) if fold_runs else None
        cfg2 = dataclasses.replace(
            cfg1, stage2_motion_feature=self.folds is None, stage2_design=design
        )
        self.model = Stage2(cfg2)
        self.num_train = len(data.train)
        self.val_max_frames = val_max_frames
        self.run_config = RunConfig(
            stage="stage2",
            model=cfg2,
            dataset=data.info,
            mask_source=source,
            loss_weights=self.inputs.weights,
            upstream=(stage1_ref,) if shape_ref is None else (stage1_ref, shape_ref),
            kp1_noise_m=self.kp1_noise_m,
            fold_runs=() if self.folds is None else self.folds.refs,
        )

    def _batch(self, pool: FramePool, indices: np.ndarray, mirror: np.ndarray) -> _Stage2Batch:
        frames = pool.batch(indices, mirror, rgb=self.inputs.needs_rgb)
        pb = self.inputs.build(frames, 1, pool.width)

        mask = pb.mask
        assert mask is not None
        n = self.cfg.volume_size

        def run(net: torch.nn.Module, rows: np.ndarray) -> list[tuple[Any, ...]]:
            r = torch.from_numpy(rows)
            with torch.no_grad():
                out = net(
                    None if pb.mhi is None else pb.mhi[r],
                    None if pb.shape_input is None else pb.shape_input[r],
                )
            R, p = stage1_camera(out.keypoints, out.f, out.u, self.inputs.head_to_camera_m)
            volume = volume_input(mask[r], R, p, self.inputs.mask_camera, self.cfg)
            bits = np.packbits(volume.numpy().reshape(len(rows), -1) > 0.5, axis=1)
            mf = out.motion_feature if self.model.uses_motion else None
            return [
                (
                    out.keypoints[k].numpy(),
                    out.f[k].numpy(),
                    out.u[k].numpy(),
                    None if mf is None else mf[k].numpy(),
                    bits[k],
                )
                for k in range(len(rows))
            ]

        def compute(rows: np.ndarray) -> list[tuple[Any, ...]]:
            if self.folds is None or pool is not self.data.train:
                return run(self.stage1, rows)
            outs: list[Any] = [None] * len(rows)
            for net, at in self.folds.groups(frames.indices[rows]):
                for k, value in zip(at, run(net, rows[at]), strict=True):
                    outs[k] = value
            return outs

        outs = self._stage1_out.get(frames, compute)
        kp1 = torch.from_numpy(np.stack([o[0] for o in outs]))
        f1 = torch.from_numpy(np.stack([o[1] for o in outs]))
        u1 = torch.from_numpy(np.stack([o[2] for o in outs]))
        mf = None if outs[0][3] is None else torch.from_numpy(np.stack([o[3] for o in outs]))
        bits = np.stack([o[4] for o in outs])
        volume = torch.from_numpy(
            np.unpackbits(bits, axis=1, count=n**3).reshape(-1, 1, n, n, n).astype(np.float32)
        )
        return _Stage2Batch(volume, mf, kp1, f1, u1, pb.target)

    def _device_batch(
        self, pool: FramePool, indices: np.ndarray, mirror: np.ndarray, device: torch.device
    ) -> _Stage2Batch:
        b = self._batch(pool, indices, mirror)
        t = pose_batch_to(PoseBatch(None, None, None, b.target, 1), device).target

        def mv(x: torch.Tensor | None) -> torch.Tensor | None:
            return None if x is None else x.to(device)

        return _Stage2Batch(b.volume.to(device), mv(b.motion_feature), b.kp1.to(device),
                            b.f1.to(device), b.u1.to(device), t)  # fmt: skip

    def train_batch(self, indices: np.ndarray, mirror: np.ndarray, device: torch.device) -> Any:
        b = self._device_batch(self.data.train, indices, mirror, device)
        if self.kp1_noise_m > 0:
            # Stage 1 is more wrong on unseen wearers than on its own training frames; jittering
            # its keypoints (a pure function of the batch's frames) trains the correction on
            # errors of that size (docs/training.md, "Stage 2 and held-out error").
            rng = np.random.default_rng([int(i) for i in np.asarray(indices).reshape(-1)[:8]])
            noise = rng.normal(0.0, self.kp1_noise_m, size=tuple(b.kp1.shape))
            b = dataclasses.replace(b, kp1=b.kp1 + torch.from_numpy(noise).to(b.kp1))
        return b

    def loss(self, model: torch.nn.Module, batch: Any) -> tuple[torch.Tensor, dict[str, float]]:
        kp2 = model(batch.volume, batch.motion_feature, batch.kp1)
        pred = PosePrediction(keypoints=kp2, f=batch.f1, u=batch.u1)
        return total_loss(pred, batch.target, self.inputs.weights, stage=2)

    def _score(self, model: torch.nn.Module, pool: FramePool, device: torch.device) -> dict:
        sums = MetricSums()
        for chunk in validation_chunks(evenly(len(pool), self.val_max_frames)):
            b = self._device_batch(pool, chunk, np.zeros(len(chunk), bool), device)
            loss, _ = self.loss(model, b)
            kp2 = model(b.volume, b.motion_feature, b.kp1)
            gt = b.target.keypoints_body_m
            errors = {
                "mpjpe_cm": pose_metrics(kp2, gt)["mpjpe_cm"],
                "stage1_mpjpe_cm": pose_metrics(b.kp1, gt)["mpjpe_cm"],
            }
            sums.add(float(loss), errors)
        return sums.means()

    def validate(self, model: torch.nn.Module, device: torch.device) -> dict[str, float]:
        return validate_pools(lambda pool: self._score(model, pool, device), self.data, "mpjpe_cm")
