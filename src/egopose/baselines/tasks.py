"""The three baselines as :class:`~egopose.training.loop.TrainTask`\\ s of the training framework.

Design. One :class:`BaselineSpec` per baseline says what it is: its run-folder stage name
(``xr_egopose``, ``pd_egopose``, ``head_only``), its column name in the paper's table, its config
and network classes, the per-frame arrays it reads from a sequence (:func:`sequence_arrays`) and
how those become the network's input for some frames (``inputs`` of an :class:`InputFrames`,
mirrored where flagged). The
same two functions build the inputs in training, in validation and in the predictor
(:mod:`egopose.baselines.predictor`), so a baseline is scored exactly as it is trained.

:class:`BaselineTask` trains any of them the way :class:`~egopose.training.stage1_task.Stage1Task`
trains stage 1: the train side's subjects split again by whole subjects
(:func:`~egopose.training.data.open_training_data`), a :class:`~egopose.training.FramePool` for
the (mirrored) targets, the paper's stage-1 loss :func:`egopose.losses.total_loss` (no ``L_c``:
none of the baselines sees a mask) plus, for xr-egopose, the heat-map reconstruction term;
validation logs ``loss``, ``mpjpe_cm``, ``f_deg``, ``u_deg`` on held-out subjects next to
``train_mpjpe_cm``. The schedule is the ``stage1`` preset of :class:`TrainConfig`
(:func:`baseline_train_config`): every baseline is a per-frame pose regressor like stage 1.

Mirroring (docs/training.md, "Augmentation") applies to the inputs as to the targets: keypoint
pixels ``u' = 2 c_x − u`` with left/right swapped (xr-egopose), the motion history rows' signs
(pd-egopose), and the trajectory ``T' = M_w T S`` (HeadOnly; its conditioning is yaw- and
translation-invariant, so mirroring in the world plane ``x = 0`` equals mirroring in the body's
sagittal plane). Geometry: docs/conventions.md.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np
import torch

from egopose.baselines.common import BaselineConfig, BaselineOutput, window_frame_indices
from egopose.baselines.head_only import HeadOnly, HeadOnlyConfig, head_trajectory_features
from egopose.baselines.pd_egopose import PDEgoPose, PDEgoPoseConfig
from egopose.baselines.xr_egopose import (
    XREgoPose,
    XREgoPoseConfig,
    heatmap_reconstruction_loss,
    keypoint_heatmaps,
)
from egopose.camera import FisheyeCamera
from egopose.data import SyntheticDataset
from egopose.data.sequence_arrays import SequenceArrays
from egopose.losses import LossWeights, PoseTarget, total_loss
from egopose.runs.config import BASELINE_STAGES, BaselineStage, RunConfig
from egopose.runs.train_config import TrainConfig
from egopose.training import augment
from egopose.training.data import FramePool, TrainingData
from egopose.training.metrics import (
    MetricSums,
    evenly,
    pose_metrics,
    validate_pools,
    validation_chunks,
)

__all__ = [
    "BASELINE_STAGES",
    "SPECS",
    "BaselineSpec",
    "BaselineTask",
    "InputFrames",
    "baseline_train_config",
    "sequence_arrays",
]

C = TypeVar("C", bound=BaselineConfig)


@dataclass(frozen=True, eq=False)
class InputFrames:
    """The frames a baseline input is built for, and what it is built from.

    Attributes:
        arrays: per-frame arrays (:func:`sequence_arrays`: one sequence's, or a pool's end to end).
        frames: ``(N,)`` indices into ``arrays``.
        first: ``(N,)`` the index of each frame's sequence start in ``arrays``.
        mirror: ``(N,)`` mirror flags.
        camera: the camera of the frames.
    """

    arrays: dict[str, np.ndarray]
    frames: np.ndarray
    first: np.ndarray
    mirror: np.ndarray
    camera: FisheyeCamera

    def windows(self, name: str, length: int) -> np.ndarray:
        """``(N, length, ...)``: ``arrays[name]`` over the ``length`` frames ending at each frame
        (:func:`~egopose.baselines.common.window_frame_indices`; a fresh array)."""
        return self.arrays[name][window_frame_indices(self.frames, self.first, length)]


@dataclass(frozen=True)
class BaselineSpec(Generic[C]):
    """What one baseline is (see the module docstring).

    Attributes:
        stage: the run folder's ``stage`` and the ``egopose train`` STAGE.
        name: the method's column name in the paper's table.
        config: the network's frozen config class (``to_dict`` / ``from_dict``).
        network: the ``nn.Module`` class, built from a config.
        arrays: the per-frame sequence arrays it reads (``mhi_windows``: the motion history
            windows of ``config.window`` columns).
        inputs: ``(cfg, frames) -> Tensor``, the network input of :class:`InputFrames`.
        clip: frames per estimate the network runs over (``(B, L, ...)`` in, outputs ``(B, L)``;
            the estimate is the last), or 1 for a per-frame network.
        full_rate: its input spans several consecutive frames (a clip, a window of poses), so
            it trains on unstrided sequences only (``open_training_data(full_rate_only=True)``,
            :mod:`egopose.synthesis.strides`).
    """

    stage: BaselineStage
    name: str
    config: type[C]
    network: Callable[[C], torch.nn.Module]
    arrays: tuple[str, ...]
    inputs: Callable[[C, InputFrames], torch.Tensor]
    clip: Callable[[C], int]
    full_rate: bool = False


def _xr_inputs(cfg: XREgoPoseConfig, x: InputFrames) -> torch.Tensor:
    uv, visible = x.arrays["uv"][x.frames].copy(), x.arrays["visible"][x.frames].copy()
    if x.mirror.any():
        uv[x.mirror] = augment.mirror_uv(uv[x.mirror], x.camera.cx)
        visible[x.mirror] = augment.mirror_flags(visible[x.mirror])
    return keypoint_heatmaps(
        torch.from_numpy(uv),
        torch.from_numpy(visible),
        image_size=x.camera.width,
        size=cfg.heatmap_size,
        sigma_px=cfg.sigma_px,
    )


def _pd_inputs(cfg: PDEgoPoseConfig, x: InputFrames) -> torch.Tensor:
    windows = x.windows("mhi_windows", cfg.clip_frames)
    if x.mirror.any():
        windows[x.mirror] = augment.mirror_mhi(windows[x.mirror])
    return torch.from_numpy(np.ascontiguousarray(windows, dtype=np.float32))


def _head_inputs(cfg: HeadOnlyConfig, x: InputFrames) -> torch.Tensor:
    Ts = x.windows("Ts_world_cam", cfg.window).astype(np.float64)
    if x.mirror.any():
        Ts[x.mirror] = augment.mirror_trajectory(Ts[x.mirror])
    return torch.from_numpy(head_trajectory_features(Ts).astype(np.float32))


SPECS: dict[str, BaselineSpec[Any]] = {
    s.stage: s
    for s in (
        BaselineSpec("xr_egopose", "xr-egopose", XREgoPoseConfig, XREgoPose,
                     ("uv", "visible"), _xr_inputs, lambda cfg: 1),
        BaselineSpec("pd_egopose", "pd-egopose", PDEgoPoseConfig, PDEgoPose,
                     ("mhi_windows",), _pd_inputs, lambda cfg: cfg.clip_frames, full_rate=True),
        BaselineSpec("head_only", "HeadOnly", HeadOnlyConfig, HeadOnly,
                     ("Ts_world_cam",), _head_inputs, lambda cfg: 1, full_rate=True),
    )
}  # fmt: skip
assert tuple(SPECS) == BASELINE_STAGES, "one spec per baseline stage of egopose.runs"


def sequence_arrays(
    seq: SequenceArrays, spec: BaselineSpec[Any], cfg: Any
) -> dict[str, np.ndarray]:
    """The per-frame arrays ``spec`` reads from one sequence file."""
    out = {}
    for name in spec.arrays:
        if name == "mhi_windows":
            out[name] = seq.motion_windows(cfg.window)
        else:
            out[name] = np.asarray(seq[name])
    return out


def baseline_train_config(
    stage: str, preset: str = "cpu", *, device: str = "cpu", **overrides: Any
) -> TrainConfig:
    """The schedule of a baseline: :meth:`TrainConfig.preset` of ``stage1`` (a per-frame pose
    regressor, like every baseline), with overrides; the run config's ``stage`` names the
    baseline."""
    if stage not in SPECS:
        raise ValueError(f"baseline {stage!r}: want one of {', '.join(BASELINE_STAGES)}")
    return TrainConfig.preset("stage1", preset, device=device, **overrides)


@dataclass(frozen=True, eq=False)
class _Batch:
    inputs: torch.Tensor
    target: PoseTarget  # (B·L) frames, clip-major
    clip: int


class _PoolArrays:
    """A pool's input arrays, in the pool's frame order, and each frame's sequence start."""

    def __init__(
        self, dataset: SyntheticDataset, pool: FramePool, spec: BaselineSpec[Any], cfg: Any
    ) -> None:
        position = {sid: s for s, sid in enumerate(dataset.sequence_ids)}
        parts: dict[str, list[np.ndarray]] = {name: [] for name in spec.arrays}
        firsts, base = [], 0
        for sid in pool.sequence_ids:
            arrays = sequence_arrays(dataset.sequence(position[sid]), spec, cfg)
            n = len(next(iter(arrays.values())))
            for name, a in arrays.items():
                parts[name].append(a)
            firsts.append(np.full(n, base, np.int64))
            base += n
        if base != len(pool):
            raise ValueError(f"pool {pool.name!r}: {base} frames of inputs for {len(pool)} targets")
        self.arrays = {name: np.concatenate(p) for name, p in parts.items()}
        self.first = np.concatenate(firsts) if firsts else np.zeros(0, np.int64)


class BaselineTask:
    """Any baseline of :data:`SPECS` as a training task (see the module docstring).

    Args:
        stage: one of :data:`BASELINE_STAGES`.
        model_cfg: the network's config (an instance of ``SPECS[stage].config``).
        data: the training and validation pools (:func:`~egopose.training.data.open_training_data`
            with ``fields=()``, ``window=None``: the inputs are read here).
        val_max_frames: validate on at most this many evenly spaced frames per pool.
    """

    def __init__(
        self, stage: str, model_cfg: Any, data: TrainingData, *, val_max_frames: int
    ) -> None:
        if stage not in SPECS:
            raise ValueError(f"baseline {stage!r}: want one of {', '.join(BASELINE_STAGES)}")
        self.spec = spec = SPECS[stage]
        if not isinstance(model_cfg, spec.config):
            raise ValueError(f"{stage}: model_cfg is a {type(model_cfg).__name__}, want "
                             f"{spec.config.__name__}")  # fmt: skip
        self.cfg = model_cfg
        self.data = data
        self.camera = data.train.camera
        # the view the pools were read from: another split method puts other sequences there
        self.pool_arrays = {
            pool.name: _PoolArrays(data.dataset, pool, spec, model_cfg)
            for pool in (data.train, data.val)
        }
        self.model = spec.network(model_cfg)
        self.clip = spec.clip(model_cfg)
        self.num_train = len(data.train)
        self.val_max_frames = val_max_frames
        self.weights = LossWeights()
        self.run_config = RunConfig(
            stage=spec.stage,
            method=spec.name,
            model=model_cfg.to_dict(),
            dataset=data.info,
            loss_weights=self.weights,
        )

    def _batch(
        self, pool: FramePool, frames: np.ndarray, mirror: np.ndarray, device: torch.device
    ) -> _Batch:
        pa = self.pool_arrays[pool.name]
        frames = np.asarray(frames, np.int64)
        mirror = np.asarray(mirror, bool)
        inputs = self.spec.inputs(
            self.cfg, InputFrames(pa.arrays, frames, pa.first[frames], mirror, self.camera)
        )
        if self.clip > 1:
            target_frames = window_frame_indices(frames, pa.first[frames], self.clip).reshape(-1)
            target_mirror = np.repeat(mirror, self.clip)
        else:
            target_frames, target_mirror = frames, mirror
        fb = pool.batch(target_frames, target_mirror)
        target = PoseTarget(
            keypoints_body_m=fb.keypoints_body_m.to(device),
            f_body=fb.f_body.to(device),
            u_body=fb.u_body.to(device),
        )
        return _Batch(inputs.to(device), target, self.clip)

    def train_batch(self, indices: np.ndarray, mirror: np.ndarray, device: torch.device) -> Any:
        return self._batch(self.data.train, indices, mirror, device)

    def _forward(self, model: torch.nn.Module, batch: _Batch) -> BaselineOutput:
        out = model(batch.inputs)
        if batch.clip > 1:
            out = BaselineOutput(*(t.flatten(0, 1) for t in out[:3]))
        return out

    def loss(self, model: torch.nn.Module, batch: Any) -> tuple[torch.Tensor, dict[str, float]]:
        out = self._forward(model, batch)
        loss, terms = total_loss(out, batch.target, self.weights, stage=1)
        if out.heatmaps is not None:
            assert isinstance(self.cfg, XREgoPoseConfig)
            recon = heatmap_reconstruction_loss(out.heatmaps, batch.inputs).mean()
            loss = loss + self.cfg.heatmap_weight * recon
            terms = {**terms, "heatmap": float(recon.detach()), "total": float(loss.detach())}
        return loss, terms

    def _score(self, model: torch.nn.Module, pool: FramePool, device: torch.device) -> dict:
        sums = MetricSums()
        for chunk in validation_chunks(evenly(len(pool), self.val_max_frames)):
            batch = self._batch(pool, chunk, np.zeros(len(chunk), bool), device)
            loss, _ = self.loss(model, batch)
            out = self._forward(model, batch)
            t = batch.target
            last = slice(self.clip - 1, None, self.clip)  # the estimated frame of each clip
            m = pose_metrics(out.keypoints[last], t.keypoints_body_m[last], out.f[last],
                             out.u[last], t.f_body[last], t.u_body[last])  # fmt: skip
            sums.add(float(loss), m)
        return sums.means()

    def validate(self, model: torch.nn.Module, device: torch.device) -> dict[str, float]:
        return validate_pools(lambda pool: self._score(model, pool, device), self.data, "mpjpe_cm")
