"""Readers for synthetic datasets written by ``egopose synth`` (format: docs/dataset.md).

Design. :class:`SyntheticDataset` opens one dataset folder, several shard folders, or one folder
holding the manifests of all shards of a SLURM array, and presents the frames of one split side
as a flat, indexable sequence of typed :class:`Sample` records. Nothing is unpickled:
``np.load(..., allow_pickle=False)`` only.

Speed. Sequence files are loaded whole per member (a compressed ``.npz`` inflates a member at a
time), kept in a small LRU cache of sequences, and sliced per frame, so reading frames in order
(:meth:`SyntheticDataset.frames`, or a sampler that groups indices by sequence) costs one inflate
per member and sequence. Only the members the requested ``fields`` need are inflated: the pose
arrays are always read; ``"mask"``, ``"labels"`` and ``"rgb"`` (JPEG decode) are opt-in.

Motion windows are cut at read time from the stored ``(N, 13)`` motion history columns with
:func:`egopose.features.mhi_windows` (causal, padded "standing still" before the first frame),
never across sequences.
"""

from __future__ import annotations

import bisect
import json
import os
import re
from collections import OrderedDict
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from egopose.features import mhi_windows
from egopose.synthesis import storage
from egopose.synthesis.sources import ids_of_sources
from egopose.synthesis.splits import SPLIT_METHODS, Split, make_split

__all__ = [
    "FIELDS",
    "SPLIT_SIDES",
    "DatasetError",
    "Sample",
    "SampleBatch",
    "SequenceArrays",
    "SyntheticDataset",
    "TorchFrames",
    "collate_samples",
    "dataset_statistics",
    "load_manifest",
]

FIELDS = ("mask", "labels", "rgb")
"""Optional per-pixel fields; the pose arrays are always read."""
SPLIT_SIDES = ("train", "test", "all")

_POSE_ARRAYS = (
    "frame_index",
    "keypoints_body_m",
    "keypoints_cam_m",
    "f_body",
    "u_body",
    "Ts_world_cam",
    "Ts_world_body",
    "cam_height_m",
    "g",
    "mhi",
    "uv",
    "in_fov",
    "visible",
    "hand_uv",
    "hand_in_fov",
    "hand_visible",
)
_SHARD_MANIFEST = re.compile(r"^manifest\.shard-(\d+)-of-(\d+)\.json$")


class DatasetError(ValueError):
    """A dataset folder that cannot be read (no manifest, missing shards, mixed configs)."""


@dataclass(frozen=True, eq=False)
class Sample:
    """One frame of a synthetic sequence (docs/dataset.md; geometry: docs/conventions.md).

    Attributes:
        sequence_id, subject, source: provenance.
        frame_index: frame number in the sequence; ``time_s = frame_index / fps``.
        time_s: the frame's time.
        keypoints_body_m: ``(17, 3)`` keypoints in the body-local frame.
        keypoints_cam_m: ``(17, 3)`` keypoints in the camera frame.
        f_body, u_body: ``(3,)`` the camera's forward and up axes in the body-local frame.
        T_world_cam, T_world_body: ``(4, 4)`` camera and body-local frame in the world.
        cam_height_m: camera height above the floor.
        g: camera height / standing camera height.
        uv: ``(17, 2)`` keypoint pixels; ``in_fov`` / ``visible`` ``(17,)`` bool.
        hand_uv: ``(2, 2)`` left/right hand centre pixels; ``hand_in_fov`` / ``hand_visible``.
        mask: ``(H, W)`` bool foreground, or ``None`` when not requested.
        labels: ``(H, W)`` uint8 part labels, or ``None``.
        rgb: ``(H, W, 3)`` uint8 composite, or ``None``.
        motion: ``(13, window)`` motion history window ending at this frame, or ``None``.
    """

    sequence_id: str
    subject: str
    source: str
    frame_index: int
    time_s: float
    keypoints_body_m: np.ndarray
    keypoints_cam_m: np.ndarray
    f_body: np.ndarray
    u_body: np.ndarray
    T_world_cam: np.ndarray
    T_world_body: np.ndarray
    cam_height_m: float
    g: float
    uv: np.ndarray
    in_fov: np.ndarray
    visible: np.ndarray
    hand_uv: np.ndarray
    hand_in_fov: np.ndarray
    hand_visible: np.ndarray
    mask: np.ndarray | None = None
    labels: np.ndarray | None = None
    rgb: np.ndarray | None = None
    motion: np.ndarray | None = None


class SequenceArrays:
    """The arrays of one sequence file, inflated lazily member by member."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._npz = np.load(self.path, allow_pickle=False)
        self.meta: dict[str, Any] = json.loads(self._npz["meta_json"].tobytes().decode("utf-8"))
        self.height, self.width = (int(v) for v in self.meta["image_size"])
        self._arrays: dict[str, np.ndarray] = {}

    @property
    def num_frames(self) -> int:
        return int(self.meta["num_frames"])

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self._arrays:
            if name not in storage.SEQUENCE_ARRAYS:
                raise KeyError(f"no array {name!r} in a sequence file")
            self._arrays[name] = self._npz[name]
        return self._arrays[name]

    def mask(self, frame: int | slice) -> np.ndarray:
        return storage.unpack_masks(self["mask_bits"][frame], self.height, self.width)

    def rgb(self, frame: int) -> np.ndarray:
        offsets = self["rgb_offsets"]
        return storage.decode_jpeg(self["rgb_jpeg"][offsets[frame] : offsets[frame + 1]])

    def close(self) -> None:
        self._npz.close()


def _manifests_in(root: Path) -> list[dict[str, Any]]:
    """``manifest.json`` if present, else every ``manifest.shard-I-of-N.json`` of ``root``."""
    full = root / "manifest.json"
    if full.is_file():
        return [storage.read_json(full)]
    found = [
        storage.read_json(p)
        for p in sorted(root.glob("manifest.shard-*-of-*.json"))
        if _SHARD_MANIFEST.match(p.name)
    ]
    if not found:
        raise DatasetError(f"{root}: no manifest.json or manifest.shard-I-of-N.json")
    return found


def _check_shards(loaded: list[tuple[Path, dict[str, Any]]], allow_partial: bool) -> None:
    """Every shard of a shard set (all roots together) must be there."""
    counts = {int(m.get("shard", {}).get("count", 1)) for _, m in loaded}
    if len(counts) > 1:
        raise DatasetError(f"manifests of several shard counts {sorted(counts)}")
    (count,) = counts
    have = {int(m.get("shard", {}).get("index", 0)) for _, m in loaded}
    missing = sorted(set(range(count)) - have)
    if missing and not allow_partial:
        raise DatasetError(
            f"shards {missing} of {count} have no manifest yet in "
            f"{', '.join(sorted({str(r) for r, _ in loaded}))} "
            "(finish them, or pass allow_partial=True)"
        )


def _merge_builds(builds: list[list[tuple[Path, dict[str, Any]]]]) -> dict[str, Any]:
    """The split and sources of several dataset builds read together (``--data A --data B``).

    Each build keeps its own sides; the builds must share the split method and seed and hold
    disjoint sequences (an extra-training-data build beside a benchmark pool).
    """
    (root0, m0) = builds[0][0]
    s0 = m0["split"]
    train: list[str] = []
    test: list[str] = []
    pinned: list[str] = []
    frames = {"train": 0, "test": 0}
    sources: list[str] = []
    owner: dict[str, Path] = {}
    for members in builds:
        root, m = members[0]
        split = m["split"]
        if (split.get("method"), split.get("seed")) != (s0.get("method"), s0.get("seed")):
            raise DatasetError(
                f"{root}: split {split.get('method')!r} seed {split.get('seed')} differs from "
                f"{s0.get('method')!r} seed {s0.get('seed')} of {root0}"
            )
        for sid in [*split["train"], *split["test"]]:
            if sid in owner:
                raise DatasetError(
                    f"{root}: sequence {sid!r} is also in {owner[sid]}, with another split "
                    "(read the shards of one build, or builds of disjoint sources)"
                )
            owner[sid] = root
        train += split["train"]
        test += split["test"]
        pinned += split.get("train_only", [])
        for side in frames:
            frames[side] += int(split.get("frames", {}).get(side, 0))
        sources += [src for src in m.get("sources", []) if src not in sources]
    split = {"method": s0["method"], "seed": s0["seed"], "train": train, "test": test,
             "frames": frames, **({"train_only": pinned} if pinned else {})}  # fmt: skip
    return {"split": split, "sources": sources}


def load_manifest(
    roots: str | os.PathLike[str] | Sequence[str | os.PathLike[str]], *, allow_partial: bool = False
) -> tuple[dict[str, Any], list[tuple[Path, dict[str, Any]]]]:
    """Merge the manifests of one or several dataset folders.

    Returns:
        The merged manifest (config, split, skipped, code of the first) and
        ``(root, record)`` for every sequence, in discovery order of the first manifest that
        lists it.

    Raises:
        DatasetError: no manifest, missing shards, different configs, or builds whose splits
            cannot be read together (another method or seed, a sequence in two builds).
    """
    root_list = [roots] if isinstance(roots, str | os.PathLike) else list(roots)
    if not root_list:
        raise DatasetError("no dataset folder given")
    loaded: list[tuple[Path, dict[str, Any]]] = []
    for r in root_list:
        root = Path(r)
        if not root.is_dir():
            raise DatasetError(f"{root}: not a folder")
        loaded += [(root, m) for m in _manifests_in(root)]
    first = loaded[0][1]
    for root, m in loaded[1:]:
        if m.get("config_hash") != first.get("config_hash"):
            raise DatasetError(f"{root}: built with a different config than {loaded[0][0]}")
    builds: dict[str, list[tuple[Path, dict[str, Any]]]] = {}
    for root, m in loaded:  # the shards of one build share its split
        builds.setdefault(json.dumps(m.get("split"), sort_keys=True), []).append((root, m))
    for members in builds.values():
        _check_shards(members, allow_partial)
    if len(builds) > 1:
        first = {**first, **_merge_builds([members for members in builds.values()])}
    records: dict[str, tuple[Path, dict[str, Any]]] = {}
    skipped: dict[str, dict[str, Any]] = {}
    for root, m in loaded:
        for rec in m["sequences"]:
            records.setdefault(rec["id"], (root, rec))
        for s in m.get("skipped", []):
            skipped.setdefault(s["id"], s)
    order = {sid: k for k, sid in enumerate([*first["split"]["train"], *first["split"]["test"]])}
    ordered = sorted(
        records.values(), key=lambda rr: (order.get(rr[1]["id"], len(order)), rr[1]["id"])
    )
    merged = {**first, "sequences": [rec for _, rec in ordered], "skipped": list(skipped.values())}
    merged["shards"] = [m.get("shard", {"index": 0, "count": 1}) for _, m in loaded]
    merged["totals"] = {
        "sequences": len(ordered),
        "frames": int(sum(rec["frames"] for _, rec in ordered)),
    }
    return merged, ordered


def _resplit(
    manifest: dict[str, Any],
    records: list[dict[str, Any]],
    method: str | None,
    train_only: Sequence[str],
) -> Split:
    """The stored split, or one remade with ``method`` and extra train-only sources."""
    stored = Split.from_dict(manifest["split"])
    if method is None and not train_only:
        return stored
    if method is not None and method not in SPLIT_METHODS:
        raise ValueError(f"split method {method!r}: want one of {', '.join(SPLIT_METHODS)}")
    try:
        pinned = set(stored.train_only) | set(
            ids_of_sources(list(train_only), manifest["sources"], records)
        )
        return make_split(
            method or stored.method,
            [rec["id"] for rec in records],
            subjects={rec["id"]: rec["subject"] for rec in records},
            frames={rec["id"]: int(rec["frames"]) for rec in records},
            groups={rec["id"]: rec.get("group") or rec["id"] for rec in records},
            seed=stored.seed,
            train_only=sorted(pinned),
        )
    except ValueError as exc:
        raise DatasetError(f"cannot remake the split: {exc}") from None


class SyntheticDataset:
    """The frames of one side of a synthetic dataset's split.

    Args:
        root: a dataset folder, or several (shard folders of one build).
        split: ``"train"``, ``"test"`` or ``"all"``.
        fields: optional per-pixel fields to read (:data:`FIELDS`); default all of them.
        window: when set, every sample carries its ``(13, window)`` motion history window.
        cache_sequences: sequences kept inflated (LRU).
        allow_partial: accept a shard set with missing shard manifests.
        split_method: remake the split at read time with this method (``"paper"`` or
            ``"by-subject"``, the dataset's seed, its train-only sequences kept on the train
            side; frames balanced on the rendered counts) instead of the stored one.
        train_only: source names (``bandai_namco_1``) to pin to the train side; remakes the split
            (with ``split_method``, else the stored method) over the other sources.
        sources: keep only the sequences of these sources (after the split is fixed: each keeps
            its side), e.g. ``["cmu_mocap"]`` to train on the CMU part of a mixed pool.

    Example:
        >>> ds = SyntheticDataset("data/synth", split="train", fields=("mask",), window=30)
        >>> s = ds[0]; s.keypoints_body_m.shape, s.mask.shape, s.motion.shape  # doctest: +SKIP
        ((17, 3), (256, 256), (13, 30))
    """

    def __init__(
        self,
        root: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
        split: str = "train",
        *,
        fields: Sequence[str] | None = None,
        window: int | None = None,
        cache_sequences: int = 4,
        allow_partial: bool = False,
        split_method: str | None = None,
        train_only: Sequence[str] | None = None,
        sources: Sequence[str] | None = None,
    ) -> None:
        if split not in SPLIT_SIDES:
            raise ValueError(f"split {split!r}: want one of {', '.join(SPLIT_SIDES)}")
        self.fields = tuple(FIELDS if fields is None else fields)
        bad = sorted(set(self.fields) - set(FIELDS))
        if bad:
            raise ValueError(f"unknown fields {bad}; optional fields are {', '.join(FIELDS)}")
        if window is not None and not (isinstance(window, int) and window >= 1):
            raise ValueError(f"window must be an int >= 1, got {window!r}")
        if cache_sequences < 1:
            raise ValueError(f"cache_sequences must be >= 1, got {cache_sequences}")
        self.roots = (
            [Path(root)] if isinstance(root, str | os.PathLike) else [Path(r) for r in root]
        )
        self.manifest, ordered = load_manifest(root, allow_partial=allow_partial)
        self.split = _resplit(
            self.manifest, [rec for _, rec in ordered], split_method, train_only or ()
        )
        if sources is not None:
            try:
                recs = [rec for _, rec in ordered]
                mine = set(ids_of_sources(list(sources), self.manifest["sources"], recs))
            except ValueError as exc:
                raise DatasetError(f"{self.roots[0]}: --sources: {exc}") from None
            ordered = [(r, rec) for r, rec in ordered if rec["id"] in mine]
        self.sources = None if sources is None else tuple(sources)
        side = set(self.split.train if split == "train" else ()) | set(
            self.split.test if split == "test" else ()
        )
        keep = [(r, rec) for r, rec in ordered if split == "all" or rec["id"] in side]
        self.side = split
        self.window = window
        self.records = [rec for _, rec in keep]
        self._paths = [r / rec["file"] for r, rec in keep]
        counts = [int(rec["frames"]) for rec in self.records]
        self._starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64).tolist()
        self.fps = float(self.manifest["config"]["fps"])
        self._cache_size = int(cache_sequences)
        self._cache: OrderedDict[int, SequenceArrays] = OrderedDict()
        self._windows: dict[int, np.ndarray] = {}

    # -- pickling for DataLoader workers: the cache stays behind.
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_cache"] = OrderedDict()
        state["_windows"] = {}
        return state

    def __len__(self) -> int:
        return self._starts[-1]

    @property
    def num_sequences(self) -> int:
        return len(self.records)

    @property
    def sequence_ids(self) -> list[str]:
        return [rec["id"] for rec in self.records]

    def locate(self, index: int) -> tuple[int, int]:
        """``(sequence number, frame)`` of flat frame ``index``."""
        n = len(self)
        if not -n <= index < n:
            raise IndexError(f"frame index {index} out of range for {n} frames")
        index %= n
        s = bisect.bisect_right(self._starts, index) - 1
        return s, index - self._starts[s]

    def sequence(self, s: int) -> SequenceArrays:
        """The arrays of sequence number ``s`` (cached)."""
        if s in self._cache:
            self._cache.move_to_end(s)
            return self._cache[s]
        seq = SequenceArrays(self._paths[s])
        if seq.meta.get("config_hash") != self.records[s]["config_hash"]:
            raise DatasetError(f"{self._paths[s]}: config hash differs from the manifest's record")
        self._cache[s] = seq
        while len(self._cache) > self._cache_size:
            evicted, old = self._cache.popitem(last=False)
            old.close()
            self._windows.pop(evicted, None)
        return seq

    def _motion(self, s: int, frame: int) -> np.ndarray | None:
        if self.window is None:
            return None
        if s not in self._windows:
            columns = self.sequence(s)["mhi"].T
            self._windows[s] = mhi_windows(columns.astype(np.float64), self.window).astype(
                np.float32
            )
        return self._windows[s][frame]

    def _sample(self, s: int, k: int, fields: Sequence[str]) -> Sample:
        seq = self.sequence(s)
        rec = self.records[s]
        frame_index = int(seq["frame_index"][k])
        return Sample(
            sequence_id=rec["id"],
            subject=rec["subject"],
            source=rec["source"],
            frame_index=frame_index,
            time_s=frame_index / self.fps,
            keypoints_body_m=seq["keypoints_body_m"][k],
            keypoints_cam_m=seq["keypoints_cam_m"][k],
            f_body=seq["f_body"][k],
            u_body=seq["u_body"][k],
            T_world_cam=seq["Ts_world_cam"][k],
            T_world_body=seq["Ts_world_body"][k],
            cam_height_m=float(seq["cam_height_m"][k]),
            g=float(seq["g"][k]),
            uv=seq["uv"][k],
            in_fov=seq["in_fov"][k],
            visible=seq["visible"][k],
            hand_uv=seq["hand_uv"][k],
            hand_in_fov=seq["hand_in_fov"][k],
            hand_visible=seq["hand_visible"][k],
            mask=seq.mask(k) if "mask" in fields else None,
            labels=seq["labels"][k] if "labels" in fields else None,
            rgb=seq.rgb(k) if "rgb" in fields else None,
            motion=self._motion(s, k),
        )

    def __getitem__(self, index: int) -> Sample:
        s, k = self.locate(int(index))
        return self._sample(s, k, self.fields)

    def frames(self, fields: Sequence[str] | None = None) -> Iterator[Sample]:
        """Every frame in storage order (sequence by sequence), reading only ``fields``."""
        use = self.fields if fields is None else tuple(fields)
        for s, rec in enumerate(self.records):
            for k in range(int(rec["frames"])):
                yield self._sample(s, k, use)

    def motion_windows(self, window: int) -> np.ndarray:
        """``(len(self), 13, window)`` float32 motion history windows of every frame, in order."""
        if not (isinstance(window, int) and window >= 1):
            raise ValueError(f"window must be an int >= 1, got {window!r}")
        if not self.records:
            return np.zeros((0, 13, window), np.float32)
        return np.concatenate(
            [
                mhi_windows(self.sequence(s)["mhi"].T.astype(np.float64), window).astype(np.float32)
                for s in range(len(self.records))
            ]
        )

    def array(self, name: str) -> np.ndarray:
        """One per-frame pose array (e.g. ``"keypoints_body_m"``, ``"g"``) over all frames."""
        if name not in _POSE_ARRAYS:
            raise KeyError(
                f"{name!r} is not a per-frame pose array; one of {', '.join(_POSE_ARRAYS)}"
            )
        if not self.records:
            return np.zeros((0,))
        return np.concatenate([self.sequence(s)[name] for s in range(len(self.records))])


@dataclass(frozen=True, eq=False)
class SampleBatch:
    """A batch of samples as torch tensors (images channels-first, as models take them).

    ``rgb`` is float32 ``(B, 3, H, W)`` in [0, 1]; ``mask`` bool ``(B, H, W)``; ``labels`` int64
    ``(B, H, W)``; ``motion`` ``(B, 13, window)``; the pose fields keep their per-sample shapes
    with a leading ``B``. Per-pixel fields not read are ``None``.
    """

    keypoints_body_m: Any
    f_body: Any
    u_body: Any
    g: Any
    T_world_cam: Any
    uv: Any
    visible: Any
    in_fov: Any
    hand_uv: Any
    hand_visible: Any
    mask: Any = None
    labels: Any = None
    rgb: Any = None
    motion: Any = None
    sequence_ids: tuple[str, ...] = ()
    frame_indices: tuple[int, ...] = ()


def collate_samples(samples: Sequence[Sample]) -> SampleBatch:
    """Stack :class:`Sample` records into a :class:`SampleBatch` (``collate_fn`` for DataLoader)."""
    import torch

    def stack(name: str, dtype: Any = None) -> Any:
        values = [getattr(s, name) for s in samples]
        if any(v is None for v in values):
            return None
        t = torch.from_numpy(np.stack([np.asarray(v) for v in values]))
        return t if dtype is None else t.to(dtype)

    rgb = stack("rgb")
    if rgb is not None:
        rgb = rgb.permute(0, 3, 1, 2).to(torch.float32).div_(255.0)
    return SampleBatch(
        keypoints_body_m=stack("keypoints_body_m"),
        f_body=stack("f_body"),
        u_body=stack("u_body"),
        g=torch.tensor([s.g for s in samples], dtype=torch.float32),
        T_world_cam=stack("T_world_cam"),
        uv=stack("uv"),
        visible=stack("visible"),
        in_fov=stack("in_fov"),
        hand_uv=stack("hand_uv"),
        hand_visible=stack("hand_visible"),
        mask=stack("mask"),
        labels=stack("labels", torch.int64),
        rgb=rgb,
        motion=stack("motion"),
        sequence_ids=tuple(s.sequence_id for s in samples),
        frame_indices=tuple(s.frame_index for s in samples),
    )


def _torch_dataset_base() -> type:
    import torch.utils.data

    return torch.utils.data.Dataset


class TorchFrames(_torch_dataset_base()):  # type: ignore[misc]
    """A ``torch.utils.data.Dataset`` over a :class:`SyntheticDataset`'s frames.

    Use with ``DataLoader(TorchFrames(ds), batch_size=..., collate_fn=collate_samples)``.
    Shuffling thrashes the sequence cache; ``sequence_batches`` gives index batches that stay
    within few sequences.
    """

    def __init__(self, dataset: SyntheticDataset) -> None:
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, index: int) -> Sample:
        return self.dataset[index]

    def sequence_batches(
        self, batch_size: int, seed: int, *, sequences_per_block: int = 4
    ) -> list[list[int]]:
        """Shuffled index batches: sequences are shuffled and taken ``sequences_per_block`` at a
        time; frames are shuffled within each block, so a batch touches at most a block's
        sequences (cached) and the whole epoch is covered once."""
        rng = np.random.default_rng(seed)
        starts = self.dataset._starts
        order = rng.permutation(self.dataset.num_sequences)
        batches: list[list[int]] = []
        for b in range(0, len(order), sequences_per_block):
            idx = np.concatenate(
                [np.arange(starts[s], starts[s + 1]) for s in order[b : b + sequences_per_block]]
            )
            idx = rng.permutation(idx)
            batches += [idx[i : i + batch_size].tolist() for i in range(0, len(idx), batch_size)]
        return batches


def dataset_statistics(
    dataset: SyntheticDataset,
    *,
    g_bins: int = 40,
    g_standing_min: float = 0.9,
    g_lowered_max: float = 0.75,
) -> dict[str, Any]:
    """Visibility and posture statistics of a dataset side (``egopose show stats``).

    Returns a JSON-ready dict: ``frames``, ``sequences``, ``any_part_visible`` (fraction of frames
    whose mask is not empty), ``any_keypoint_visible``, ``keypoint_visible`` /
    ``keypoint_in_fov`` (per keypoint name), ``hand_visible`` (left, right), ``part_visible``
    (fraction of frames showing each part label), the ``g`` histogram over ``[0, 1.2]`` and the
    fractions of frames with ``g >= g_standing_min`` (standing) and ``g < g_lowered_max``
    (sitting, squatting, kneeling).
    """
    from egopose.skeleton.keypoints import KEYPOINTS

    part_names: list[str] = []
    n_frames = 0
    any_part = 0
    kp_vis = np.zeros(len(KEYPOINTS))
    kp_fov = np.zeros(len(KEYPOINTS))
    any_kp = 0
    hands = np.zeros(2)
    part_counts: np.ndarray | None = None
    gs: list[np.ndarray] = []
    for s in range(dataset.num_sequences):
        seq = dataset.sequence(s)
        if not part_names:
            part_names = list(seq.meta["part_names"])
            part_counts = np.zeros(len(part_names))
        assert part_counts is not None
        N = seq.num_frames
        n_frames += N
        vis = seq["visible"]
        kp_vis += vis.sum(0)
        kp_fov += seq["in_fov"].sum(0)
        any_kp += int(vis.any(1).sum())
        hands += seq["hand_visible"].sum(0)
        any_part += int(seq["mask_bits"].any(1).sum())
        labels = seq["labels"].reshape(N, -1).astype(np.int64)
        L = len(part_names)
        counts = np.bincount((labels + L * np.arange(N)[:, None]).ravel(), minlength=N * L)
        part_counts += (counts.reshape(N, L) > 0).sum(0)
        gs.append(seq["g"].astype(np.float64))
    g = np.concatenate(gs) if gs else np.zeros(0)
    hist, edges = np.histogram(np.clip(g, 0.0, 1.2), bins=g_bins, range=(0.0, 1.2))
    denom = max(n_frames, 1)
    return {
        "dataset": ", ".join(str(r) for r in dataset.roots),
        "split": dataset.side,
        "frames": n_frames,
        "sequences": dataset.num_sequences,
        "subjects": len({rec["subject"] for rec in dataset.records}),
        "any_part_visible": any_part / denom,
        "any_keypoint_visible": any_kp / denom,
        "keypoint_visible": {k: float(v / denom) for k, v in zip(KEYPOINTS, kp_vis, strict=True)},
        "keypoint_in_fov": {k: float(v / denom) for k, v in zip(KEYPOINTS, kp_fov, strict=True)},
        "hand_visible": {"left": float(hands[0] / denom), "right": float(hands[1] / denom)},
        "part_visible": {
            p: float(c / denom)
            for p, c in zip(part_names, part_counts if part_counts is not None else [], strict=True)
        },
        "g_mean": float(g.mean()) if g.size else float("nan"),
        "g_standing_fraction": float((g >= g_standing_min).mean()) if g.size else 0.0,
        "g_lowered_fraction": float((g < g_lowered_max).mean()) if g.size else 0.0,
        "g_histogram": {"edges": edges.tolist(), "counts": hist.tolist()},
    }
