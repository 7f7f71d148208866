"""The three training stages of the paper (3.4) as :class:`~egopose.training.loop.TrainTask`\\ s.

* :class:`ShapeTask`: the shape net on the RGB composites, per-pixel binary cross-entropy
  against the rendered mask; validation IoU.
* :class:`Stage1Task`: stage 1 on the motion history windows and the shape input, i.e. the mask
  the trained shape net predicts (``--shape-run``, the paper's order) or the ground-truth mask
  (``--gt-mask``), or the hand heat maps of the ``hand_map`` variant; loss
  :func:`egopose.losses.total_loss` (stage 1), ``L_c`` against the same mask.
* :class:`Stage2Task`: stage 2 on the outputs of a frozen stage-1 run: the pose volume
  (:func:`egopose.features.pose_volume.pose_volume`) of the mask, placed by stage 1's head
  pose, the motion feature and the stage-1 keypoints; loss ``total_loss`` (stage 2).

Frozen upstream networks are deterministic (eval mode), so their outputs are pure functions of
``(pool, frame, mirrored)`` and are memoised per frame: the shape net runs once per frame and
mirror, and stage 2 pays for stage 1 and the pose volume (kept as packed bits) once.

Resolutions: the shape net works at its ``image_size`` (composites are area-resized); masks
enter the shape feature net at ``mask_size``; ``L_c`` and the pose volume use the camera scaled
to the mask's resolution, and ``L_c``'s truncation ``q = 20 px`` is stated for a 256-pixel image
and scaled with the resolution.

``stage1_rnn`` trains on clips of ``clip_frames`` consecutive frames (one clip per batch
element); stage 2 is not defined on top of it (the paper ablates it at stage 1).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from egopose.camera import FisheyeCamera
from egopose.data import SyntheticDataset
from egopose.features.pose_volume import camera_pose_from_head, pose_volume
from egopose.losses import LossWeights, PosePrediction, PoseTarget, distance_transform, total_loss
from egopose.models import (
    ModelConfig,
    ShapeNet,
    Stage2,
    build_stage1,
    hand_heatmaps,
    mask_to_shape_input,
)
from egopose.skeleton.keypoints import keypoint_index
from egopose.training.checkpoint import CheckpointError, load_run, load_state_dict_into
from egopose.training.data import FrameBatch, FramePool, holdout_subjects, manifest_hash

__all__ = [
    "REFERENCE_IMAGE_PX",
    "ShapeTask",
    "Stage1Task",
    "Stage2Task",
    "TrainingData",
    "load_shape_net",
    "load_stage1",
    "open_training_data",
    "pose_metrics",
    "resize_mask",
    "resize_rgb",
]

REFERENCE_IMAGE_PX = 256
"""Image side the paper's ``q = 20 px`` truncation refers to."""
_HEAD = keypoint_index("head")
VAL_BATCH = 64


# ------------------------------------------------------------------------------------------
# data
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class TrainingData:
    """The training and validation pools of a dataset's train side, and their description."""

    train: FramePool
    val: FramePool
    info: dict[str, Any]


def open_training_data(
    roots: list[Path],
    *,
    fields: tuple[str, ...],
    window: int | None,
    val_subjects: list[str] | None,
    seed: int,
    split_method: str | None = None,
    train_only: list[str] | None = None,
    sources: list[str] | None = None,
) -> TrainingData:
    """Open the train side of ``roots``, hold out validation subjects, load both pools.

    ``split_method``, ``train_only`` and ``sources`` choose the dataset view
    (:class:`~egopose.data.SyntheticDataset`); the run records them and the ids of the train side,
    so evaluation can check that it never scores a sequence the run was trained on.
    """
    dataset = SyntheticDataset(
        [str(r) for r in roots],
        "train",
        fields=(),
        split_method=split_method,
        train_only=train_only,
        sources=sources,
    )
    train_ids, val_ids, held_out = holdout_subjects(dataset, val_subjects, seed)
    train = FramePool(dataset, train_ids, fields=fields, window=window, name="train")
    val = FramePool(dataset, val_ids, fields=fields, window=window, name="val")
    info = {
        "roots": [str(Path(r).resolve()) for r in roots],
        "manifest_hash": manifest_hash(dataset),
        "camera": train.camera.to_dict(),
        "train_subjects": train.subjects,
        "val_subjects": held_out,
        "train_frames": len(train),
        "val_frames": len(val),
        "head_to_camera_m": list(train.head_to_camera_m()),
        "split": {
            "method": dataset.split.method,
            "seed": dataset.split.seed,
            "train_only_sequences": len(dataset.split.train_only),
            "sources": None if sources is None else list(sources),
        },
        "train_sequences": sorted(r["id"] for r in dataset.records),
    }
    return TrainingData(train=train, val=val, info=info)


def resize_rgb(rgb: torch.Tensor, size: int) -> torch.Tensor:
    """``(B, 3, H, W)`` → ``(B, 3, size, size)`` (area averaging when shrinking)."""
    if rgb.shape[-1] == size and rgb.shape[-2] == size:
        return rgb
    mode = "area" if rgb.shape[-1] > size else "bilinear"
    return F.interpolate(rgb, size=(size, size), mode=mode)


def resize_mask(mask: torch.Tensor, size: int) -> torch.Tensor:
    """``(B, H, W)`` bool → ``(B, size, size)`` bool: foreground where the area fraction > 1/2
    (nearest when enlarging)."""
    if mask.shape[-1] == size and mask.shape[-2] == size:
        return mask
    x = mask[:, None].float()
    if mask.shape[-1] > size:
        return F.interpolate(x, size=(size, size), mode="area")[:, 0] > 0.5
    return F.interpolate(x, size=(size, size), mode="nearest")[:, 0] > 0.5


def _evenly(n: int, k: int) -> np.ndarray:
    """``min(n, k)`` evenly spaced indices of ``range(n)``."""
    if n <= k:
        return np.arange(n)
    return np.linspace(0, n - 1, k).round().astype(np.int64)


def pose_metrics(
    kp: torch.Tensor, kp_gt: torch.Tensor, f=None, u=None, f_gt=None, u_gt=None
) -> dict[str, torch.Tensor]:
    """Per-frame errors: ``mpjpe_cm`` (mean keypoint distance) and, with head vectors, the
    angles ``f_deg``/``u_deg`` between predicted and true ``f``/``u``."""
    out = {"mpjpe_cm": 100.0 * (kp - kp_gt).norm(dim=-1).mean(-1)}
    for name, a, b in (("f_deg", f, f_gt), ("u_deg", u, u_gt)):
        if a is not None and b is not None:
            cos = F.cosine_similarity(a, b.to(a), dim=-1).clamp(-1.0, 1.0)
            out[name] = torch.rad2deg(torch.acos(cos))
    return out


class _Memo:
    """Memoised per-frame outputs of a frozen network, keyed by ``(pool, index, mirrored)``."""

    def __init__(self) -> None:
        self._store: dict[tuple[str, int, bool], Any] = {}

    def get(self, batch: FrameBatch, compute: Callable[[np.ndarray], list[Any]]) -> list[Any]:
        keys = [
            (batch.pool, int(i), bool(m))
            for i, m in zip(batch.indices, batch.mirrored, strict=True)
        ]
        todo = [k for k, key in enumerate(keys) if key not in self._store]
        if todo:
            for k, value in zip(todo, compute(np.array(todo)), strict=True):
                self._store[keys[k]] = value
        return [self._store[key] for key in keys]


def load_shape_net(run_dir: Path) -> tuple[ShapeNet, dict[str, Any]]:
    """The trained shape net of a ``shape`` run (eval mode, frozen) and its run config."""
    config, weights = load_run(run_dir, stage="shape")
    net = ShapeNet(ModelConfig.from_dict(config["model"]))
    load_state_dict_into(net, weights, source=Path(run_dir) / "model.safetensors")
    net.eval().requires_grad_(False)
    return net, config


def load_stage1(run_dir: Path) -> tuple[torch.nn.Module, dict[str, Any]]:
    """The trained stage-1 network of a ``stage1`` run (eval mode, frozen) and its config."""
    config, weights = load_run(run_dir, stage="stage1")
    net = build_stage1(ModelConfig.from_dict(config["model"]))
    load_state_dict_into(net, weights, source=Path(run_dir) / "model.safetensors")
    net.eval().requires_grad_(False)
    return net, config


def _run_ref(run_dir: Path | None) -> dict[str, Any] | None:
    if run_dir is None:
        return None
    cfg = load_run(run_dir)[0]
    return {"path": str(Path(run_dir).resolve()), "weights_sha256": cfg["weights_sha256"]}


# ------------------------------------------------------------------------------------------
# shape net
# ------------------------------------------------------------------------------------------


class ShapeTask:
    """The shape net on composites against rendered masks (binary cross-entropy)."""

    def __init__(self, model_cfg: ModelConfig, data: TrainingData, *, val_max_frames: int) -> None:
        self.cfg = model_cfg
        self.data = data
        self.model = ShapeNet(model_cfg)
        self.num_train = len(data.train)
        self.val_max_frames = val_max_frames
        self.run_config = {"stage": "shape", "model": model_cfg.to_dict(), "dataset": data.info}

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
            _evenly(len(pool), self.val_max_frames), max(1, math.ceil(len(pool) / VAL_BATCH))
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
        val = self._score(model, self.data.val, device)
        train = self._score(model, self.data.train, device)
        return {**val, "train_iou": train["iou"]}


# ------------------------------------------------------------------------------------------
# stage 1
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _PoseBatch:
    mhi: torch.Tensor | None
    shape_input: torch.Tensor | None
    mask: torch.Tensor | None  # at the mask resolution, for L_c and the pose volume
    target: PoseTarget
    clip: int  # frames per clip (1: per-frame)


class _Stage1Inputs:
    """Builds stage-1 inputs and ``L_c`` targets from frame batches (shared with stage 2)."""

    def __init__(
        self,
        cfg: ModelConfig,
        camera: FisheyeCamera,
        head_to_camera_m: tuple[float, float, float],
        *,
        mask_source: str | None,
        shape_net: ShapeNet | None,
    ) -> None:
        self.cfg = cfg
        self.camera = camera
        self.head_to_camera_m = head_to_camera_m
        self.mask_source = mask_source
        self.shape_net = shape_net
        self._masks = _Memo()
        self._pool_masks: dict[str, np.ndarray] = {}
        res = (
            shape_net.cfg.image_size
            if mask_source == "shape_net" and shape_net is not None
            else camera.width
        )
        self.mask_px = res
        self.mask_camera = camera.scaled(res, res) if res != camera.width else camera
        self.weights = LossWeights(truncation_px=20.0 * res / REFERENCE_IMAGE_PX)

    def precompute(
        self,
        pools: Sequence[FramePool],
        *,
        cache_dir: Path | None = None,
        cache_key: str = "",
        progress: bool = False,
    ) -> None:
        """Predict the shape net's mask of every frame of ``pools`` once, before training.

        The mask of a mirrored training frame is then the mirrored mask of the frame (an exact
        pixel flip about the centred principal point), so the frozen net runs once per frame,
        not once per draw. With ``cache_dir`` the packed masks are kept there as
        ``<pool>-<key>.npy`` (key: ``cache_key``, the net's input size and the pool's sequences
        and frame count), written atomically, and reused by later runs on the same shape run
        and data (the ablation variants). A no-op without a shape net.
        """
        import hashlib
        import json

        from tqdm import tqdm

        from egopose.atomic import atomic_open

        if self.mask_source != "shape_net" or self.shape_net is None:
            return
        n = self.mask_px
        nbytes = (n * n + 7) // 8
        for pool in pools:
            if pool.name in self._pool_masks or len(pool) == 0 or "rgb" not in pool.fields:
                continue
            ident = json.dumps([cache_key, n, pool.sequence_ids, len(pool)])
            digest = hashlib.sha256(ident.encode()).hexdigest()[:20]
            path = None if cache_dir is None else Path(cache_dir) / f"{pool.name}-{digest}.npy"
            if path is not None and path.is_file():
                bits = np.load(path, allow_pickle=False)
                if bits.shape == (len(pool), nbytes) and bits.dtype == np.uint8:
                    self._pool_masks[pool.name] = bits
                    continue
            bits = np.empty((len(pool), nbytes), np.uint8)
            chunk = 128
            with (
                torch.no_grad(),
                tqdm(
                    total=len(pool),
                    unit="frame",
                    desc=f"masks ({pool.name})",
                    disable=not progress,
                    dynamic_ncols=True,
                ) as bar,
            ):
                for a in range(0, len(pool), chunk):
                    idx = np.arange(a, min(a + chunk, len(pool)))
                    rgb = torch.from_numpy(pool.rgb_frames(idx)).permute(0, 3, 1, 2)
                    rgb = resize_rgb(rgb.to(torch.float32).div_(255.0), n)
                    pred = self.shape_net.predict_mask(rgb).numpy()
                    bits[idx] = np.packbits(pred.reshape(len(idx), -1), axis=1)
                    bar.update(len(idx))
            if path is not None:
                with atomic_open(path, "wb") as fh:
                    np.save(fh, bits, allow_pickle=False)
            self._pool_masks[pool.name] = bits

    @property
    def needs_rgb(self) -> bool:
        """Whether batches must carry the composites (masks not all precomputed)."""
        return self.mask_source == "shape_net" and not self._pool_masks

    def masks(self, batch: FrameBatch) -> torch.Tensor | None:
        if self.mask_source is None:
            return None
        if self.mask_source == "gt":
            assert batch.mask is not None
            return batch.mask
        if batch.pool in self._pool_masks:
            n = self.mask_px
            bits = self._pool_masks[batch.pool][batch.indices]
            flat = np.unpackbits(bits, axis=1, count=n * n).reshape(-1, n, n).astype(bool)
            if batch.mirrored.any():
                flat[batch.mirrored] = flat[batch.mirrored][..., ::-1]
            return torch.from_numpy(np.ascontiguousarray(flat))
        assert self.shape_net is not None and batch.rgb is not None
        rgb = resize_rgb(batch.rgb, self.shape_net.cfg.image_size)

        def compute(rows: np.ndarray) -> list[np.ndarray]:
            with torch.no_grad():
                pred = self.shape_net.predict_mask(rgb[torch.from_numpy(rows)]).numpy()
            return list(np.packbits(pred.reshape(len(rows), -1), axis=1))

        bits = np.stack(self._masks.get(batch, compute))
        n = self.mask_px
        flat = np.unpackbits(bits, axis=1, count=n * n).reshape(-1, n, n).astype(bool)
        return torch.from_numpy(flat)

    def build(self, batch: FrameBatch, clip: int, image_px: int) -> _PoseBatch:
        cfg = self.cfg
        mask = self.masks(batch)
        if cfg.variant == "hand_map":
            shape_input = hand_heatmaps(
                batch.hand_uv,
                batch.hand_visible,
                image_size=image_px,
                size=cfg.mask_size,
                sigma_px=cfg.hand_map_sigma_px,
            )
        elif cfg.uses_shape:
            assert mask is not None
            shape_input = mask_to_shape_input(mask, cfg.mask_size)
        else:
            shape_input = None
        dist = distance_transform(mask) if mask is not None else None
        target = PoseTarget(
            keypoints_body_m=batch.keypoints_body_m,
            f_body=batch.f_body,
            u_body=batch.u_body,
            dist_px=dist,
            camera=self.mask_camera if dist is not None else None,
            head_to_camera_m=self.head_to_camera_m,
        )
        mhi = batch.motion
        if clip > 1:
            b = len(batch.indices) // clip
            mhi = None if mhi is None else mhi.reshape(b, clip, *mhi.shape[1:])
            if shape_input is not None:
                shape_input = shape_input.reshape(b, clip, *shape_input.shape[1:])
        return _PoseBatch(mhi=mhi, shape_input=shape_input, mask=mask, target=target, clip=clip)


def _flat(out: Any, clip: int) -> Any:
    """Merge the clip axis of a Stage1RNN output into the batch axis."""
    if clip == 1:
        return out
    return type(out)(*(None if t is None else t.flatten(0, 1) for t in out))


def _to(batch: _PoseBatch, device: torch.device) -> _PoseBatch:
    t = batch.target

    def mv(x: Any) -> Any:
        return None if x is None else x.to(device)

    target = PoseTarget(
        keypoints_body_m=t.keypoints_body_m.to(device),
        f_body=t.f_body.to(device),
        u_body=t.u_body.to(device),
        dist_px=mv(t.dist_px),
        camera=t.camera,
        head_to_camera_m=t.head_to_camera_m,
    )
    return _PoseBatch(mv(batch.mhi), mv(batch.shape_input), mv(batch.mask), target, batch.clip)


def _precompute(inputs: _Stage1Inputs, data: TrainingData, shape_run: Path, progress: bool) -> None:
    """Shape-net masks of the train and validation pools, cached in ``shape_run/mask_cache``."""
    key = f"{load_run(shape_run)[0]['weights_sha256']}:{data.info['manifest_hash']}"
    inputs.precompute(
        [data.train, data.val], cache_dir=shape_run / "mask_cache", cache_key=key, progress=progress
    )


def _mask_source(cfg: ModelConfig, gt_mask: bool, shape_run: Path | None) -> str | None:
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
        shape_net = load_shape_net(shape_run)[0] if shape_run is not None else None
        self.inputs = _Stage1Inputs(
            model_cfg,
            data.train.camera,
            tuple(data.info["head_to_camera_m"]),  # type: ignore[arg-type]
            mask_source=source,
            shape_net=shape_net,
        )
        if precompute_masks and shape_run is not None:
            _precompute(self.inputs, data, Path(shape_run), progress)
        self.model = build_stage1(model_cfg)
        self.clip = clip_frames if model_cfg.variant == "stage1_rnn" else 1
        self.train_starts = data.train.clip_starts(self.clip)
        self.num_train = len(self.train_starts)
        if self.num_train == 0:
            raise ValueError(f"no {self.clip}-frame clip fits in the training sequences")
        self.val_max_frames = val_max_frames
        self.run_config = {
            "stage": "stage1",
            "model": model_cfg.to_dict(),
            "dataset": data.info,
            "mask_source": source,
            "clip_frames": self.clip,
            "loss_weights": self.inputs.weights.to_dict(),
            "upstream": {"shape_run": _run_ref(shape_run)},
        }

    def _frames(self, starts: np.ndarray) -> np.ndarray:
        return (starts[:, None] + np.arange(self.clip)[None, :]).reshape(-1)

    def _batch(self, pool: FramePool, starts: np.ndarray, mirror: np.ndarray) -> _PoseBatch:
        frames = pool.batch(
            self._frames(starts), np.repeat(mirror, self.clip), rgb=self.inputs.needs_rgb
        )
        return self.inputs.build(frames, self.clip, pool.width)

    def train_batch(self, indices: np.ndarray, mirror: np.ndarray, device: torch.device) -> Any:
        return _to(self._batch(self.data.train, self.train_starts[indices], mirror), device)

    def loss(self, model: torch.nn.Module, batch: Any) -> tuple[torch.Tensor, dict[str, float]]:
        out = _flat(model(batch.mhi, batch.shape_input), batch.clip)
        return total_loss(out, batch.target, self.inputs.weights, stage=1)

    def _score(self, model: torch.nn.Module, pool: FramePool, device: torch.device) -> dict:
        starts_all = pool.clip_starts(self.clip)
        starts = starts_all[_evenly(len(starts_all), max(1, self.val_max_frames // self.clip))]
        sums: dict[str, float] = {}
        n = 0
        for chunk in np.array_split(starts, max(1, math.ceil(len(starts) / VAL_BATCH))):
            if not len(chunk):
                continue
            batch = _to(self._batch(pool, chunk, np.zeros(len(chunk), bool)), device)
            out = _flat(model(batch.mhi, batch.shape_input), batch.clip)
            loss, _ = total_loss(out, batch.target, self.inputs.weights, stage=1)
            t = batch.target
            m = pose_metrics(out.keypoints, t.keypoints_body_m, out.f, out.u, t.f_body, t.u_body)
            k = len(t.keypoints_body_m)
            sums["loss"] = sums.get("loss", 0.0) + float(loss) * k
            for name, v in m.items():
                sums[name] = sums.get(name, 0.0) + float(v.sum())
            n += k
        return {k: v / max(n, 1) for k, v in sums.items()}

    def validate(self, model: torch.nn.Module, device: torch.device) -> dict[str, float]:
        val = self._score(model, self.data.val, device)
        train = self._score(model, self.data.train, device)
        return {**val, "train_mpjpe_cm": train["mpjpe_cm"]}


# ------------------------------------------------------------------------------------------
# stage 2
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Stage2Batch:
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
        model_overrides: dict[str, Any] | None = None,
        precompute_masks: bool = True,
        progress: bool = False,
        kp1_noise_m: float = 0.0,
    ) -> None:
        if not (math.isfinite(kp1_noise_m) and kp1_noise_m >= 0):
            raise ValueError(f"kp1_noise_m must be >= 0, got {kp1_noise_m}")
        self.data = data
        self.kp1_noise_m = float(kp1_noise_m)
        stage1, s1_config = load_stage1(stage1_run)
        cfg1 = ModelConfig.from_dict(s1_config["model"])
        if cfg1.variant == "stage1_rnn":
            raise ValueError(
                f"{stage1_run}: stage 2 is not defined on a stage1_rnn run (the paper ablates "
                "the recurrent stage 1 without refinement)"
            )
        if s1_config["dataset"]["manifest_hash"] != data.info["manifest_hash"]:
            raise CheckpointError(
                f"{Path(stage1_run) / 'config.json'}: stage 1 was trained on another dataset "
                f"(manifest hash {s1_config['dataset']['manifest_hash'][:12]}…)"
            )
        self.cfg = ModelConfig.from_dict({**s1_config["model"], **(model_overrides or {})})
        self.stage1 = stage1
        shape_ref = (s1_config.get("upstream") or {}).get("shape_run")
        if gt_mask:
            source, shape_net = "gt", None
        elif shape_ref is not None:
            source, shape_net = "shape_net", load_shape_net(Path(shape_ref["path"]))[0]
        else:
            raise ValueError(
                f"{stage1_run} was trained without a shape net; pass --gt-mask for stage 2's "
                "pose volume"
            )
        self.inputs = _Stage1Inputs(
            cfg1,
            data.train.camera,
            tuple(data.info["head_to_camera_m"]),  # type: ignore[arg-type]
            mask_source=source,
            shape_net=shape_net,
        )
        if precompute_masks and shape_net is not None:
            _precompute(self.inputs, data, Path(shape_ref["path"]), progress)
        self._stage1_out = _Memo()
        self.model = Stage2(self.cfg)
        self.num_train = len(data.train)
        self.val_max_frames = val_max_frames
        self.run_config = {
            "stage": "stage2",
            "model": self.cfg.to_dict(),
            "dataset": data.info,
            "mask_source": source,
            "loss_weights": self.inputs.weights.to_dict(),
            "upstream": {"stage1_run": _run_ref(stage1_run), "shape_run": shape_ref},
            "kp1_noise_m": self.kp1_noise_m,
        }

    def _batch(self, pool: FramePool, indices: np.ndarray, mirror: np.ndarray) -> _Stage2Batch:
        frames = pool.batch(indices, mirror, rgb=self.inputs.needs_rgb)
        pb = self.inputs.build(frames, 1, pool.width)

        assert pb.mask is not None
        n = self.cfg.volume_size

        def compute(rows: np.ndarray) -> list[tuple[Any, ...]]:
            r = torch.from_numpy(rows)
            with torch.no_grad():
                out = self.stage1(
                    None if pb.mhi is None else pb.mhi[r],
                    None if pb.shape_input is None else pb.shape_input[r],
                )
            R, p = camera_pose_from_head(
                out.keypoints[:, _HEAD], out.f, out.u, self.inputs.head_to_camera_m
            )
            volume = pose_volume(
                pb.mask[r],
                R,
                p,
                self.inputs.mask_camera,
                size=n,
                extent_m=self.cfg.volume_extent_m,
            )
            bits = np.packbits(volume.numpy().reshape(len(rows), -1) > 0.5, axis=1)
            mf = out.motion_feature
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
        t = _to(_PoseBatch(None, None, None, b.target, 1), device).target

        def mv(x: torch.Tensor | None) -> torch.Tensor | None:
            return None if x is None else x.to(device)

        return _Stage2Batch(mv(b.volume), mv(b.motion_feature), b.kp1.to(device),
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
        idx = _evenly(len(pool), self.val_max_frames)
        sums: dict[str, float] = {}
        for chunk in np.array_split(idx, max(1, math.ceil(len(idx) / VAL_BATCH))):
            if not len(chunk):
                continue
            b = self._device_batch(pool, chunk, np.zeros(len(chunk), bool), device)
            loss, _ = self.loss(model, b)
            kp2 = model(b.volume, b.motion_feature, b.kp1)
            gt = b.target.keypoints_body_m
            sums["loss"] = sums.get("loss", 0.0) + float(loss) * len(chunk)
            sums["mpjpe_cm"] = sums.get("mpjpe_cm", 0.0) + float(
                pose_metrics(kp2, gt)["mpjpe_cm"].sum()
            )
            sums["stage1_mpjpe_cm"] = sums.get("stage1_mpjpe_cm", 0.0) + float(
                pose_metrics(b.kp1, gt)["mpjpe_cm"].sum()
            )
        return {k: v / max(len(idx), 1) for k, v in sums.items()}

    def validate(self, model: torch.nn.Module, device: torch.device) -> dict[str, float]:
        val = self._score(model, self.data.val, device)
        train = self._score(model, self.data.train, device)
        return {**val, "train_mpjpe_cm": train["mpjpe_cm"]}
