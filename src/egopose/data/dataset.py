"""The reader of synthetic datasets written by ``egopose synth`` (format: docs/dataset.md).

Design. :class:`SyntheticDataset` opens one dataset folder, several shard folders, or one folder
holding the manifests of all shards of a SLURM array (:func:`~egopose.data.manifest.load_manifest`),
and presents the frames of one split side (:mod:`egopose.data.split_views`) as a flat,
indexable sequence of typed :class:`~egopose.data.samples.Sample` records. Nothing is
unpickled: ``np.load(..., allow_pickle=False)`` only. :class:`TorchFrames` is the same frames
as a ``torch.utils.data.Dataset``.

Speed. Sequence files are loaded whole per member (a compressed ``.npz`` inflates a member at a
time), kept in a small LRU cache of sequences, and sliced per frame, so reading frames in order
(:meth:`SyntheticDataset.frames`, or a sampler that groups indices by sequence) costs one inflate
per member and sequence. Only the members the requested ``fields`` need are inflated: the pose
arrays are always read; ``"mask"``, ``"labels"`` and ``"rgb"`` (JPEG decode) are opt-in.

Damage. A sequence file is checked against its manifest record when it is first opened (its
size and sha256, where recorded: one read of the file per process, ~400 MB/s), and a file
that is missing, empty, truncated, altered or fails a CRC-32 check is refused, not skipped:
reading it raises :class:`~egopose.data.manifest.DamagedSequenceError` naming the
file (a skipped sequence would silently change the training set and the test scores);
``egopose check`` lists every damaged sequence at once, ``egopose synth`` rebuilds them.

Motion windows are cut at read time from the stored motion history columns with
:func:`egopose.features.mhi_windows` (causal, padded "standing still" before the first frame),
never across sequences (:meth:`~egopose.data.sequence_arrays.SequenceArrays.motion_windows`: a
strided sequence's windows are the full-rate ones ending at each stored frame's
``frame_index``, :mod:`egopose.synthesis.strides`).
"""

from __future__ import annotations

import bisect
import os
from collections import OrderedDict
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from egopose.data.manifest import DamagedSequenceError, DatasetError, load_manifest
from egopose.data.samples import Sample
from egopose.data.sequence_arrays import SequenceArrays
from egopose.data.split_views import resplit
from egopose.synthesis.integrity import file_digest
from egopose.synthesis.sources import ids_of_sources

__all__ = ["FIELDS", "SPLIT_SIDES", "SyntheticDataset", "TorchFrames"]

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
        self.split = resplit(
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
        self._verified: set[int] = set()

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
        rec = self.records[s]
        if s not in self._verified:
            self._verify_bytes(s)
        seq = SequenceArrays(self._paths[s])
        if seq.meta.get("config_hash") != rec["config_hash"]:
            seq.close()
            raise DamagedSequenceError(
                f"{self._paths[s]}: config hash differs from the manifest's record "
                "(a file of another build; 'egopose synth' again rebuilds it)"
            )
        if seq.num_frames != int(rec["frames"]):
            seq.close()
            raise DamagedSequenceError(
                f"{self._paths[s]}: holds {seq.num_frames} frames, the manifest says "
                f"{rec['frames']} (run 'egopose check --data DATASET')"
            )
        self._cache[s] = seq
        while len(self._cache) > self._cache_size:
            evicted, old = self._cache.popitem(last=False)
            old.close()
            self._windows.pop(evicted, None)
        return seq

    def _verify_bytes(self, s: int) -> None:
        """The file's size and sha256 against its record, once per sequence and process."""
        path, rec = self._paths[s], self.records[s]
        if "file_sha256" in rec and path.is_file():
            digest, nbytes = file_digest(path)
            if digest != rec["file_sha256"]:
                if nbytes == 0:
                    what = "empty file (0 bytes)"
                elif rec.get("file_bytes", nbytes) != nbytes:
                    what = f"{nbytes} bytes, the manifest says {rec['file_bytes']} (truncated?)"
                else:
                    what = "its sha256 differs from the manifest's (a changed byte)"
                raise DamagedSequenceError(
                    f"{path}: damaged sequence file: {what} (run 'egopose check --data "
                    "DATASET'; 'egopose synth' again rebuilds it)"
                )
        self._verified.add(s)

    def _motion(self, s: int, frame: int) -> np.ndarray | None:
        if self.window is None:
            return None
        if s not in self._windows:
            self._windows[s] = self.sequence(s).motion_windows(self.window)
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
            [self.sequence(s).motion_windows(window) for s in range(len(self.records))]
        )

    def array(self, name: str) -> np.ndarray:
        """One per-frame pose array (e.g. ``"keypoints_body_m"``, ``"g"``) over all frames."""
        if name not in _POSE_ARRAYS:
            raise KeyError(
                f"{name!r} is not a per-frame pose array; one of {', '.join(_POSE_ARRAYS)}"
            )
        if not self.records:
            return np.zeros((0,))
        if name == "mhi":  # a strided sequence's mhi holds the full-rate columns
            return np.concatenate([self.sequence(s).frame_mhi() for s in range(len(self.records))])
        return np.concatenate([self.sequence(s)[name] for s in range(len(self.records))])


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
