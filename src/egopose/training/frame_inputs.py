"""Stage-1 inputs and pose targets of training frame batches.

Design. :class:`PoseInputs` turns a :class:`~egopose.training.data.FrameBatch` into what stage 1
takes (motion windows, the shape input) and what its loss compares with (the pose, the mask's
distance transform for ``L_c``), through the pure functions of :mod:`egopose.runs.inputs`. The
mask is the rendered one (``--gt-mask``) or the frozen shape net's; the shape net's masks are
pure functions of ``(pool, frame, mirrored)``, memoised (:class:`FrameMemo`) or predicted once per
pool before training (:meth:`PoseInputs.precompute`), kept as packed bits.

Resolutions: masks live at the shape net's ``image_size`` (the camera's size for rendered masks);
``L_c`` uses the camera scaled to it, and ``L_c``'s truncation ``q = 20 px`` is stated for a
256-pixel image and scaled with the resolution.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from egopose.camera import FisheyeCamera
from egopose.losses import LossWeights, PoseTarget, distance_transform
from egopose.models import ModelConfig, ShapeNet
from egopose.runs.config import UpstreamRun
from egopose.runs.inputs import mask_camera, resize_rgb, rgb_to_tensor, shape_input
from egopose.training.data import FrameBatch, FramePool, TrainingData

__all__ = [
    "REFERENCE_IMAGE_PX",
    "FrameMemo",
    "PoseBatch",
    "PoseInputs",
    "flat_clips",
    "pose_batch_to",
    "precompute_shape_masks",
]

REFERENCE_IMAGE_PX = 256
"""Image side the paper's ``q = 20 px`` truncation refers to."""


class FrameMemo:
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


@dataclass(frozen=True, eq=False)
class PoseBatch:
    """Stage-1 inputs and the ``L_c``/pose targets of a batch of frames (or clips)."""

    mhi: torch.Tensor | None
    shape_input: torch.Tensor | None
    mask: torch.Tensor | None  # at the mask resolution, for L_c and the pose volume
    target: PoseTarget
    clip: int  # frames per clip (1: per-frame)


class PoseInputs:
    """Builds stage-1 inputs and ``L_c`` targets from frame batches (stage 1, stage 2, and the
    evaluation of their runs), with :mod:`egopose.runs.inputs`; masks of a shape net are
    memoised per frame or precomputed per pool."""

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
        self._masks = FrameMemo()
        self._pool_masks: dict[str, np.ndarray] = {}
        res = (
            shape_net.cfg.image_size
            if mask_source == "shape_net" and shape_net is not None
            else camera.width
        )
        self.mask_px = res
        self.mask_camera = mask_camera(camera, res)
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
        not once per draw. With ``cache_dir`` the packed masks are kept there one file per
        sequence, ``<sequence id>-<key>.npy`` (key: ``cache_key``, the net's input size, the
        sequence's id and frame count), written atomically, and reused by later runs on the same
        shape run and data: the ablation variants, and pools that share sequences (the same
        dataset read through other ``--sources`` views; benchmarks/pool_ablation.py). A no-op
        without a shape net.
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
            bits = np.empty((len(pool), nbytes), np.uint8)
            bounds = np.searchsorted(pool.sequence_of_frame, np.arange(len(pool.sequence_ids) + 1))
            todo: list[tuple[int, int, Path | None]] = []  # (first frame, end, cache file)
            for k, sid in enumerate(pool.sequence_ids):
                a, b = int(bounds[k]), int(bounds[k + 1])
                ident = json.dumps([cache_key, n, sid, b - a])
                digest = hashlib.sha256(ident.encode()).hexdigest()[:20]
                path = None if cache_dir is None else Path(cache_dir) / f"{sid}-{digest}.npy"
                if path is not None and path.is_file():
                    cached = np.load(path, allow_pickle=False)
                    if cached.shape == (b - a, nbytes) and cached.dtype == np.uint8:
                        bits[a:b] = cached
                        continue
                todo.append((a, b, path))
            frames = np.concatenate([np.arange(a, b) for a, b, _ in todo] or [np.zeros(0, int)])
            chunk = 128
            with (
                torch.no_grad(),
                tqdm(
                    total=len(frames),
                    unit="frame",
                    desc=f"masks ({pool.name})",
                    disable=not progress or not len(frames),
                    dynamic_ncols=True,
                ) as bar,
            ):
                for c in range(0, len(frames), chunk):
                    idx = frames[c : c + chunk]
                    rgb = resize_rgb(rgb_to_tensor(pool.rgb_frames(idx)), n)
                    pred = self.shape_net.predict_mask(rgb).numpy()
                    bits[idx] = np.packbits(pred.reshape(len(idx), -1), axis=1)
                    bar.update(len(idx))
            for a, b, path in todo:
                if path is not None:
                    with atomic_open(path, "wb") as fh:
                        np.save(fh, bits[a:b], allow_pickle=False)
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
        shape_net = self.shape_net
        assert shape_net is not None and batch.rgb is not None
        rgb = resize_rgb(batch.rgb, shape_net.cfg.image_size)

        def compute(rows: np.ndarray) -> list[np.ndarray]:
            with torch.no_grad():
                pred = shape_net.predict_mask(rgb[torch.from_numpy(rows)]).numpy()
            return list(np.packbits(pred.reshape(len(rows), -1), axis=1))

        bits = np.stack(self._masks.get(batch, compute))
        n = self.mask_px
        flat = np.unpackbits(bits, axis=1, count=n * n).reshape(-1, n, n).astype(bool)
        return torch.from_numpy(flat)

    def build(self, batch: FrameBatch, clip: int, image_px: int) -> PoseBatch:
        cfg = self.cfg
        mask = self.masks(batch)
        shape = shape_input(
            cfg, mask, hand_uv=batch.hand_uv, hand_visible=batch.hand_visible, image_px=image_px
        )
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
            if shape is not None:
                shape = shape.reshape(b, clip, *shape.shape[1:])
        return PoseBatch(mhi=mhi, shape_input=shape, mask=mask, target=target, clip=clip)


def flat_clips(out: Any, clip: int) -> Any:
    """Merge the clip axis of a Stage1RNN output into the batch axis."""
    if clip == 1:
        return out
    return type(out)(*(None if t is None else t.flatten(0, 1) for t in out))


def pose_batch_to(batch: PoseBatch, device: torch.device) -> PoseBatch:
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
    return PoseBatch(mv(batch.mhi), mv(batch.shape_input), mv(batch.mask), target, batch.clip)


def precompute_shape_masks(
    inputs: PoseInputs, data: TrainingData, shape: UpstreamRun, progress: bool
) -> None:
    """Shape-net masks of the train and validation pools, cached in ``<shape run>/mask_cache``
    (keyed by the shape weights' sha256 and the dataset's manifest hash)."""
    key = f"{shape.sha256}:{data.info.manifest_hash}"
    inputs.precompute(
        [data.train, data.val],
        cache_dir=Path(shape.path) / "mask_cache",
        cache_key=key,
        progress=progress,
    )
