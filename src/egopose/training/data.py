"""Training data: whole-subject validation hold-out, an in-memory frame pool, mirrored batches.

Design. Training reads the **train** side of a synthetic dataset's split only (the test side is
for the final evaluation and is never touched here). :func:`holdout_subjects` splits that side
again by whole subjects (the same frame-balanced subject split as the dataset's ``by-subject``
split, 1/4 of the frames, or the subjects the user names), because the pool has few subjects and a
network that has seen a subject's motion says little about unseen wearers.

:class:`FramePool` loads the chosen sequences once into flat arrays: pose arrays as float32,
motion history windows ``(N, 13, T)`` (16 rows with the attitude) cut per sequence (never across
sequences; a window that starts before its sequence is padded by the one rule of
:mod:`egopose.features.motion_history`,
standing still at the first frame, so every frame of a short clip is a sample), masks as packed
bits, RGB composites as their JPEG bytes (decoded per batch). Random access is then a numpy
gather, so the data order can be a pure function of ``(seed, step)`` without thrashing a sequence
cache. :meth:`FramePool.batch` builds a :class:`FrameBatch` of torch tensors and applies the
left/right mirror (:mod:`egopose.training.augment`) to the frames flagged for it, consistently to
every field. Geometry conventions: docs/conventions.md.

Clips. The ``stage1_rnn`` variant trains on clips of consecutive frames (:meth:`FramePool.clips`):
every clip that fits in its sequence (:meth:`FramePool.clip_starts`), and for a sequence shorter
than a clip one clip whose first frame repeats before it (the same standing-still rule), so no
sequence is left out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from egopose.camera import FisheyeCamera
from egopose.data import SyntheticDataset
from egopose.features import window_frame_indices, with_attitude
from egopose.runs.config import DatasetIdentity, SplitIdentity
from egopose.runs.inputs import rgb_to_tensor
from egopose.synthesis import storage
from egopose.synthesis.splits import make_split
from egopose.training import augment
from egopose.training.folds import Fold, deal_folds

__all__ = [
    "FrameBatch",
    "FramePool",
    "TrainingData",
    "holdout_subjects",
    "manifest_hash",
    "open_training_data",
]


def manifest_hash(dataset: SyntheticDataset) -> str:
    """A hash of what the training data is: the dataset's content hash and every sequence's id,
    config hash and frame count, over all sides of the split (sha256 hex)."""
    import hashlib
    import json

    rows = sorted(
        (r["id"], r["config_hash"], int(r["frames"])) for r in dataset.manifest["sequences"]
    )
    text = json.dumps({"config_hash": dataset.manifest.get("config_hash"), "sequences": rows})
    return hashlib.sha256(text.encode()).hexdigest()


def holdout_subjects(
    dataset: SyntheticDataset, val_subjects: Sequence[str] | None, seed: int
) -> tuple[list[str], list[str], list[str]]:
    """Split the train side of ``dataset`` into training and validation sequences by subject.

    Args:
        dataset: a :class:`SyntheticDataset` opened on the ``"train"`` side.
        val_subjects: subjects to hold out; ``None`` picks whole subjects holding about 1/4 of the
            frames (:func:`egopose.synthesis.splits.make_split`, ``by-subject``).
        seed: seeds the automatic choice.

    Returns:
        ``(train_ids, val_ids, val_subjects)``.

    Raises:
        ValueError: the dataset is not the train side, a named subject is unknown, or no subject
            would be left for training.
    """
    if dataset.side != "train":
        raise ValueError(f"validation is held out of the train side, got side {dataset.side!r}")
    # Train-only sequences (extra data from another source) are never validated on: the
    # held-out subjects come from the sources the test side is made of.
    pinned = set(dataset.split.train_only)
    subjects = {r["id"]: r["subject"] for r in dataset.records}
    frames = {r["id"]: int(r["frames"]) for r in dataset.records}
    candidates = {i: s for i, s in subjects.items() if i not in pinned}
    known = sorted(set(candidates.values()))
    if val_subjects:
        unknown = sorted(set(val_subjects) - set(known))
        if unknown:
            raise ValueError(
                f"validation subjects {unknown} are not in the train split (train-only sources "
                f"excluded); its subjects are {', '.join(known)}"
            )
        chosen = sorted(set(val_subjects))
    else:
        if len(known) < 2:
            raise ValueError(
                f"the train split has {len(known)} subject(s) ({', '.join(known)}) outside "
                "train-only sources; holding out a validation subject needs at least two"
            )
        split = make_split(
            "by-subject", list(candidates), subjects=candidates, frames=frames, seed=seed
        )
        chosen = sorted({candidates[i] for i in split.test})
    if set(chosen) >= set(known):
        raise ValueError(f"holding out {chosen} leaves no training subject")
    train_ids = [i for i in subjects if i in pinned or subjects[i] not in chosen]
    val_ids = [i for i in candidates if candidates[i] in chosen]
    return train_ids, val_ids, chosen


@dataclass(frozen=True, eq=False)
class FrameBatch:
    """A batch of frames as torch tensors (CPU), already mirrored where flagged.

    Attributes:
        keypoints_body_m: ``(B, 17, 3)``; ``f_body``, ``u_body``: ``(B, 3)``.
        motion: ``(B, 13, T)`` motion history windows, or ``None``.
        mask: ``(B, H, W)`` bool ground-truth foreground, or ``None``.
        rgb: ``(B, 3, H, W)`` float32 in [0, 1], or ``None``.
        labels: ``(B, h, w)`` uint8 part labels at the pool's ``labels_size``, or ``None``.
        hand_uv: ``(B, 2, 2)`` left/right hand pixels; ``hand_visible``: ``(B, 2)`` bool.
        indices: ``(B,)`` pool indices; ``mirrored``: ``(B,)`` bool.
        pool: the name of the pool the frames come from (keys memoised per-frame outputs).
    """

    keypoints_body_m: torch.Tensor
    f_body: torch.Tensor
    u_body: torch.Tensor
    hand_uv: torch.Tensor
    hand_visible: torch.Tensor
    indices: np.ndarray
    mirrored: np.ndarray
    pool: str = ""
    motion: torch.Tensor | None = None
    mask: torch.Tensor | None = None
    rgb: torch.Tensor | None = None
    labels: torch.Tensor | None = None

    def to(self, device: torch.device) -> FrameBatch:
        def move(t: Any) -> Any:
            return t.to(device, non_blocking=True) if isinstance(t, torch.Tensor) else t

        return FrameBatch(**{k: move(getattr(self, k)) for k in self.__dataclass_fields__})


class FramePool:
    """Frames of some sequences of a dataset, held in memory (see the module docstring).

    Args:
        dataset: the opened dataset (any side).
        sequence_ids: the sequences to load (``None``: all of the dataset's side).
        fields: per-pixel fields to keep: ``"mask"``, ``"rgb"``, ``"labels"``.
        window: motion history columns per window (``None``: no motion).
        name: what the pool is (``"train"``, ``"val"``); batches carry it.
        labels_size: side the part labels are kept at (nearest: every ``H/labels_size``-th
            pixel, from the cell's centre; ``None``: full size). Labels take a byte per pixel,
            so a pool keeps them small.
        attitude: the motion windows carry the three attitude rows (``(N, 16, T)``, from each
            stored frame's camera pose: :func:`egopose.features.with_attitude`).
    """

    def __init__(
        self,
        dataset: SyntheticDataset,
        sequence_ids: Sequence[str] | None = None,
        *,
        fields: Sequence[str] = (),
        window: int | None = None,
        name: str = "",
        labels_size: int | None = None,
        attitude: bool = False,
    ) -> None:
        self.name = name
        bad = sorted(set(fields) - {"mask", "rgb", "labels"})
        if bad:
            raise ValueError(f"FramePool fields {bad}: want 'mask', 'rgb' and/or 'labels'")
        wanted = list(dataset.sequence_ids) if sequence_ids is None else list(sequence_ids)
        position = {sid: s for s, sid in enumerate(dataset.sequence_ids)}
        missing = [sid for sid in wanted if sid not in position]
        if missing:
            raise ValueError(f"sequences {missing[:3]} are not in the {dataset.side} side")
        self.camera = FisheyeCamera.from_dict(dataset.manifest["camera"])
        self.fields = tuple(fields)
        self.window = window
        self.sequence_ids = wanted
        self.subjects = sorted({dataset.records[position[sid]]["subject"] for sid in wanted})
        self.part_names: list[str] = []
        cols: dict[str, list[np.ndarray]] = {
            k: []
            for k in (
                "keypoints_body_m",
                "keypoints_cam_m",
                "f_body",
                "u_body",
                "hand_uv",
                "hand_visible",
            )
        }
        motion: list[np.ndarray] = []
        masks: list[np.ndarray] = []
        labels: list[np.ndarray] = []
        jpegs: list[np.ndarray] = []
        offsets: list[np.ndarray] = []
        seq_of_frame: list[np.ndarray] = []
        byte_base = 0
        side = self.camera.height
        self.labels_size = side if labels_size is None else int(labels_size)
        if "labels" in self.fields and (
            self.camera.width != side or self.labels_size < 1 or side % self.labels_size
        ):
            raise ValueError(
                f"labels_size {self.labels_size} must divide the square {side}-px frames"
            )
        step = side // self.labels_size
        for k, sid in enumerate(wanted):
            seq = dataset.sequence(position[sid])
            n = seq.num_frames
            self.part_names = list(seq.meta.get("part_names", self.part_names))
            for name in cols:
                cols[name].append(np.asarray(seq[name]))
            if window is not None:
                windows = seq.motion_windows(window)
                if attitude:
                    windows = with_attitude(windows, np.asarray(seq["Ts_world_cam"]))
                motion.append(windows)
            if "mask" in self.fields:
                masks.append(np.asarray(seq["mask_bits"]))
            if "labels" in self.fields:
                labels.append(np.asarray(seq["labels"])[:, step // 2 :: step, step // 2 :: step])
            if "rgb" in self.fields:
                jpegs.append(np.asarray(seq["rgb_jpeg"]))
                offsets.append(np.asarray(seq["rgb_offsets"][:-1]) + byte_base)
                byte_base += int(seq["rgb_offsets"][-1])
            seq_of_frame.append(np.full(n, k, dtype=np.int32))
        self.height, self.width = self.camera.height, self.camera.width

        def cat(parts: list[np.ndarray], dtype: Any) -> np.ndarray:
            return np.concatenate(parts).astype(dtype) if parts else np.zeros((0,), dtype)

        self.keypoints_body_m = cat(cols["keypoints_body_m"], np.float32)
        self.keypoints_cam_m = cat(cols["keypoints_cam_m"], np.float32)
        self.f_body = cat(cols["f_body"], np.float32)
        self.u_body = cat(cols["u_body"], np.float32)
        self.hand_uv = cat(cols["hand_uv"], np.float32)
        self.hand_visible = cat(cols["hand_visible"], bool)
        self.motion = cat(motion, np.float32) if window is not None else None
        self.mask_bits = cat(masks, np.uint8) if "mask" in self.fields else None
        self.rgb_jpeg = cat(jpegs, np.uint8) if "rgb" in self.fields else None
        self.labels = cat(labels, np.uint8) if "labels" in self.fields else None
        if "rgb" in self.fields:
            self.rgb_offsets = np.concatenate([*offsets, [byte_base]]).astype(np.int64)
        self.sequence_of_frame = cat(seq_of_frame, np.int32)

    def __len__(self) -> int:
        return int(self.keypoints_body_m.shape[0])

    def clip_starts(self, length: int) -> np.ndarray:
        """Pool indices of the first frames of all ``length``-frame clips inside one sequence."""
        if length < 1:
            raise ValueError(f"clip length must be >= 1, got {length}")
        n = len(self)
        starts = np.arange(max(n - length + 1, 0))
        same = self.sequence_of_frame[starts] == self.sequence_of_frame[starts + length - 1]
        return starts[same]

    def clips(self, length: int) -> np.ndarray:
        """``(K, length)`` pool indices of the training clips: ``start .. start + length - 1`` for
        every start of :meth:`clip_starts`, and for each sequence shorter than ``length`` one clip
        of all its frames after its first frame repeated (the standing-still rule,
        :func:`egopose.features.window_frame_indices`); ordered by last frame."""
        starts = self.clip_starts(length)
        full = starts[:, None] + np.arange(length)[None, :]
        first = np.flatnonzero(np.diff(self.sequence_of_frame, prepend=-1))
        sizes = np.diff(np.append(first, len(self)))
        short = sizes < length
        if not short.any():
            return full
        last = first[short] + sizes[short] - 1
        padded = window_frame_indices(last, first[short], length)
        both = np.concatenate([full, padded])
        return both[np.argsort(both[:, -1], kind="stable")]

    def head_to_camera_m(self) -> tuple[float, float, float]:
        """The mean ``(lateral, up, forward)`` camera offset from the head keypoint over the pool
        (:func:`egopose.features.pose_volume.head_to_camera_offsets_m`)."""
        from egopose.features.pose_volume import head_to_camera_offsets_m

        offsets = head_to_camera_offsets_m(
            torch.from_numpy(self.keypoints_body_m).double(),
            torch.from_numpy(self.keypoints_cam_m).double(),
            torch.from_numpy(self.f_body).double(),
            torch.from_numpy(self.u_body).double(),
        )
        return tuple(round(float(v), 6) for v in offsets.mean(0))  # type: ignore[return-value]

    def _masks(self, idx: np.ndarray) -> np.ndarray:
        assert self.mask_bits is not None
        return storage.unpack_masks(self.mask_bits[idx], self.height, self.width)

    def _rgb(self, idx: np.ndarray) -> np.ndarray:
        assert self.rgb_jpeg is not None
        out = np.empty((len(idx), self.height, self.width, 3), np.uint8)
        for k, i in enumerate(idx):
            a, b = self.rgb_offsets[i], self.rgb_offsets[i + 1]
            out[k] = storage.decode_jpeg(self.rgb_jpeg[a:b])
        return out

    def rgb_frames(self, indices: np.ndarray) -> np.ndarray:
        """``(N, H, W, 3)`` uint8 composites of pool frames ``indices`` (never mirrored)."""
        return self._rgb(np.asarray(indices, dtype=np.int64).reshape(-1))

    def batch(
        self, indices: np.ndarray, mirror: np.ndarray | None = None, *, rgb: bool = True
    ) -> FrameBatch:
        """Frames ``indices`` (any shape; flattened), mirrored where ``mirror`` is True.

        ``rgb=False`` leaves the composites out (``FrameBatch.rgb`` is ``None``), for tasks whose
        image inputs were computed from them beforehand.
        """
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        flip = np.zeros(len(idx), bool) if mirror is None else np.asarray(mirror, bool).reshape(-1)
        if flip.shape != idx.shape:
            raise ValueError(f"mirror has {flip.size} flags for {idx.size} frames")
        cx = self.camera.cx
        kp = self.keypoints_body_m[idx]
        f, u = self.f_body[idx], self.u_body[idx]
        hand_uv, hand_vis = self.hand_uv[idx], self.hand_visible[idx]
        motion = None if self.motion is None else self.motion[idx]
        mask = None if self.mask_bits is None else self._masks(idx)
        rgb_u8 = None if self.rgb_jpeg is None or not rgb else self._rgb(idx)
        labels = None if self.labels is None else self.labels[idx]
        if flip.any():
            kp, f, u = kp.copy(), f.copy(), u.copy()
            kp[flip] = augment.mirror_keypoints(kp[flip])
            f[flip] = augment.mirror_vectors(f[flip])
            u[flip] = augment.mirror_vectors(u[flip])
            hand_uv, hand_vis = hand_uv.copy(), hand_vis.copy()
            hand_uv[flip] = augment.mirror_uv(hand_uv[flip], cx)
            hand_vis[flip] = augment.mirror_flags(hand_vis[flip])
            if motion is not None:
                motion = motion.copy()
                motion[flip] = augment.mirror_mhi(motion[flip])
            if mask is not None:
                mask[flip] = augment.mirror_image(mask[flip], cx, channels_last=False)
            if rgb_u8 is not None:
                rgb_u8[flip] = augment.mirror_image(rgb_u8[flip], cx, channels_last=True)
            if labels is not None:
                scale = self.labels_size / self.width
                labels[flip] = augment.mirror_labels(
                    labels[flip], self.part_names, (cx + 0.5) * scale - 0.5
                )
        return FrameBatch(
            keypoints_body_m=torch.from_numpy(np.ascontiguousarray(kp)),
            f_body=torch.from_numpy(np.ascontiguousarray(f)),
            u_body=torch.from_numpy(np.ascontiguousarray(u)),
            hand_uv=torch.from_numpy(np.ascontiguousarray(hand_uv)),
            hand_visible=torch.from_numpy(np.ascontiguousarray(hand_vis)),
            indices=idx,
            mirrored=flip,
            pool=self.name,
            motion=None if motion is None else torch.from_numpy(np.ascontiguousarray(motion)),
            mask=None if mask is None else torch.from_numpy(mask),
            rgb=None if rgb_u8 is None else rgb_to_tensor(rgb_u8),
            labels=None if labels is None else torch.from_numpy(labels),
        )


@dataclass(frozen=True, eq=False)
class TrainingData:
    """The training and validation pools of a dataset's train side, and their description;
    ``dataset`` is the view (split method, train-only and source choices) both were read from."""

    train: FramePool
    val: FramePool
    info: DatasetIdentity
    dataset: SyntheticDataset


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
    full_rate_only: bool = False,
    labels_size: int | None = None,
    attitude: bool = False,
    fold: Fold | None = None,
) -> TrainingData:
    """Open the train side of ``roots``, hold out validation subjects, load both pools.

    ``split_method``, ``train_only`` and ``sources`` choose the dataset view
    (:class:`~egopose.data.SyntheticDataset`); the run records them and the ids of the train side,
    so evaluation can check that it never scores a sequence the run was trained on.
    ``full_rate_only`` leaves strided sequences (``--source-stride``,
    :mod:`egopose.synthesis.strides`) out of the training pool: for tasks whose input spans
    several consecutive frames (``stage1_rnn`` clips, pd-egopose, HeadOnly), which a strided
    sequence does not have at the dataset's fps. (Validation never holds strided sequences: only
    train-only sources may be strided.) ``attitude``: the motion windows carry the attitude rows
    (``ModelConfig.attitude``). ``fold``: leave that fold's sequences out of the training pool
    (:mod:`egopose.training.folds`; recorded in the identity, with the sequences left out).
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
    left_out: list[str] = []
    if fold is not None:
        frames = {r["id"]: int(r["frames"]) for r in dataset.records}
        dealt = deal_folds(frames, train_ids, fold.n)
        left_out = sorted(i for i in train_ids if dealt[i] == fold.k)
        train_ids = [i for i in train_ids if dealt[i] != fold.k]
    if full_rate_only:
        strided = {r["id"] for r in dataset.records if int(r.get("stride", 1)) != 1}
        train_ids = [i for i in train_ids if i not in strided]
    train = FramePool(
        dataset,
        train_ids,
        fields=fields,
        window=window,
        name="train",
        labels_size=labels_size,
        attitude=attitude,
    )
    val_fields = tuple(f for f in fields if f != "labels")  # validation never recomposes
    val = FramePool(
        dataset, val_ids, fields=val_fields, window=window, name="val", attitude=attitude
    )
    info = DatasetIdentity(
        roots=tuple(str(Path(r).resolve()) for r in roots),
        manifest_hash=manifest_hash(dataset),
        camera=train.camera.to_dict(),
        train_subjects=tuple(train.subjects),
        val_subjects=tuple(held_out),
        train_frames=len(train),
        val_frames=len(val),
        head_to_camera_m=tuple(train.head_to_camera_m()),  # type: ignore[arg-type]
        split=SplitIdentity(
            method=dataset.split.method,
            seed=dataset.split.seed,
            train_only_sequences=len(dataset.split.train_only),
            sources=None if sources is None else tuple(sources),
        ),
        train_sequences=tuple(sorted(r["id"] for r in dataset.records)),
        fold=None if fold is None else (fold.k, fold.n),
        fold_sequences=tuple(left_out),
    )
    return TrainingData(train=train, val=val, info=info, dataset=dataset)
