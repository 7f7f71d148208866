"""Every method of the benchmark behind one interface: :class:`Predictor`.

Frames: predictions are body-local keypoints (metres) and head vectors ``f``/``u`` in the same
frame, for the frames of a :class:`~egopose.data.SyntheticDataset` (docs/conventions.md).

The interface. A predictor has a ``name`` (the column of the table) and
``predict(dataset, indices) -> Prediction`` for flat frame ``indices`` of the dataset's side, in
any order; it batches internally and reads from the dataset only what it needs. Trainable
baselines (``egopose.baselines``) implement the same protocol; the evaluation never looks past it.

Implemented here:

* :class:`RunPredictor`: the paper's methods from ``egopose train`` run folders. A ``stage2`` run
  is the full model (stage 1 and the shape net come from the run's recorded upstream runs); a
  ``stage1`` run is Stage1 / Stage1RNN / ShapeOnly / MotionOnly / NoHeight / HandMap by its
  variant (:func:`method_name`). Inputs are built exactly as in training, by the training code
  (:mod:`egopose.training.stages`): the motion history windows of the dataset; the mask from the
  run's shape net on the RGB composite (or the rendered mask for a ``--gt-mask`` run); the hand
  heat maps from the dataset's ``hand_uv``/``hand_visible``. ``stage1_rnn`` runs over each
  sequence from its first frame, in order, carrying the GRU state (causal, like streaming).
  Fields read: ``rgb`` (shape-net runs), ``mask`` (gt-mask runs), the ``mhi`` columns, hand
  pixels.
* :class:`ConstantPredictor` with :func:`all_stand` and :func:`all_sit`: one fixed pose for every
  frame, made from the **train** side of the dataset (never the frames being scored). Reads
  nothing per frame.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch

from egopose.data import SyntheticDataset
from egopose.skeleton.keypoints import NUM_KEYPOINTS

__all__ = [
    "ConstantPredictor",
    "GroundTruth",
    "Prediction",
    "Predictor",
    "RunPredictor",
    "all_sit",
    "all_stand",
    "evenly_spaced",
    "ground_truth",
    "head_pose",
    "method_name",
    "procedural_sit_pose",
]

_VARIANT_NAMES = {
    "full": "Stage1",
    "stage1_rnn": "Stage1RNN",
    "shape_only": "ShapeOnly",
    "motion_only": "MotionOnly",
    "no_height": "NoHeight",
    "hand_map": "HandMap",
}


@dataclass(frozen=True)
class Prediction:
    """One method's estimates for ``N`` frames (body-local frame, docs/conventions.md).

    Attributes:
        keypoints: ``(N, 17, 3)`` metres, ``KEYPOINTS`` order.
        f: ``(N, 3)`` facing direction (need not be unit length).
        u: ``(N, 3)`` head up direction (need not be unit length).
    """

    keypoints: np.ndarray
    f: np.ndarray
    u: np.ndarray

    def __post_init__(self) -> None:
        n = np.shape(self.keypoints)[0] if np.ndim(self.keypoints) == 3 else -1
        if np.shape(self.keypoints) != (n, NUM_KEYPOINTS, 3):
            raise ValueError(
                f"Prediction.keypoints: want (N, 17, 3), got {np.shape(self.keypoints)}"
            )
        for name in ("f", "u"):
            if np.shape(getattr(self, name)) != (n, 3):
                raise ValueError(
                    f"Prediction.{name}: want ({n}, 3), got {np.shape(getattr(self, name))}"
                )

    def __len__(self) -> int:
        return int(np.shape(self.keypoints)[0])


@runtime_checkable
class Predictor(Protocol):
    """A method of the benchmark table.

    Attributes:
        name: the method's column name (the paper's, e.g. ``"FullModel"``).
    """

    name: str

    def predict(self, dataset: SyntheticDataset, indices: np.ndarray) -> Prediction:
        """Estimates for the flat frame ``indices`` of ``dataset`` (in the order given)."""
        ...


def evenly_spaced(n: int, max_frames: int | None) -> np.ndarray:
    """All of ``range(n)``, or ``max_frames`` evenly spaced indices of it (first and last kept)."""
    if max_frames is None or n <= max_frames:
        return np.arange(n)
    if max_frames < 1:
        raise ValueError(f"max_frames must be >= 1, got {max_frames}")
    return np.unique(np.linspace(0, n - 1, max_frames).round().astype(np.int64))


def _by_sequence(dataset: SyntheticDataset, indices: np.ndarray) -> dict[int, np.ndarray]:
    """``{sequence number: positions in indices}``, sequences in dataset order."""
    starts = np.asarray(dataset._starts)
    seq = np.searchsorted(starts, indices, side="right") - 1
    return {int(s): np.flatnonzero(seq == s) for s in np.unique(seq)}


def _check_indices(dataset: SyntheticDataset, indices: Any) -> np.ndarray:
    idx = np.asarray(indices, dtype=np.int64).reshape(-1)
    if idx.size and (idx.min() < 0 or idx.max() >= len(dataset)):
        raise IndexError(f"frame indices outside [0, {len(dataset)}) of the {dataset.side} side")
    return idx


# ------------------------------------------------------------------------------------------
# ground truth and visibility
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GroundTruth:
    """The true pose and visibility class of ``N`` frames.

    Attributes:
        keypoints: ``(N, 17, 3)``; ``f``, ``u``: ``(N, 3)`` (body-local frame).
        part_visible: ``(N, P)`` whether each part label shows in the frame.
        part_names: the ``P`` label names (``"background"`` first).
        visibility: ``(N,)`` class index (:func:`egopose.evaluation.metrics.visibility_classes`).
        subjects: ``(N,)`` the subject of each frame's sequence (``"cmu:01"``); empty strings
            when not given.
    """

    keypoints: np.ndarray
    f: np.ndarray
    u: np.ndarray
    part_visible: np.ndarray
    part_names: tuple[str, ...]
    visibility: np.ndarray
    subjects: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=str))


def ground_truth(dataset: SyntheticDataset, indices: Any) -> GroundTruth:
    """Read the poses and label images of ``indices`` and classify their visibility."""
    from egopose.evaluation.metrics import visibility_classes

    idx = _check_indices(dataset, indices)
    n = len(idx)
    kp = np.zeros((n, NUM_KEYPOINTS, 3))
    f, u = np.zeros((n, 3)), np.zeros((n, 3))
    names: tuple[str, ...] = ()
    part_visible: np.ndarray | None = None
    subjects = np.full(n, "", dtype=object)
    starts = np.asarray(dataset._starts)
    for s, pos in _by_sequence(dataset, idx).items():
        seq = dataset.sequence(s)
        subjects[pos] = str(dataset.records[s].get("subject", ""))
        local = idx[pos] - starts[s]
        kp[pos] = seq["keypoints_body_m"][local]
        f[pos] = seq["f_body"][local]
        u[pos] = seq["u_body"][local]
        seq_names = tuple(seq.meta["part_names"])
        if part_visible is None:
            names = seq_names
            part_visible = np.zeros((n, len(names)), bool)
        elif seq_names != names:
            raise ValueError(f"sequence {dataset.records[s]['id']}: part names {seq_names} differ")
        labels = np.asarray(seq["labels"][local]).reshape(len(local), -1).astype(np.int64)
        L = len(names)
        counts = np.bincount(
            (labels + L * np.arange(len(local))[:, None]).ravel(), minlength=len(local) * L
        )
        part_visible[pos] = counts.reshape(len(local), L) > 0
    if part_visible is None:
        part_visible = np.zeros((0, 0), bool)
        vis = np.zeros(0, np.int64)
    else:
        vis = visibility_classes(part_visible, names)
    return GroundTruth(kp, f, u, part_visible, names, vis, subjects.astype(str))


# ------------------------------------------------------------------------------------------
# the paper's methods from run folders
# ------------------------------------------------------------------------------------------


def method_name(run_config: dict[str, Any]) -> str:
    """The paper's name of the method a run config describes.

    ``stage2`` on a ``full`` stage 1 is ``FullModel``; a ``stage1`` run is named by its variant
    (``Stage1``, ``Stage1RNN``, ``ShapeOnly``, ``MotionOnly``, ``NoHeight``, ``HandMap``); stage 2
    on another variant is ``<variant name>+Stage2``. A run trained on the rendered masks
    (``--gt-mask``) gets ``-gtmask`` appended.
    """
    stage = run_config.get("stage")
    variant = run_config.get("model", {}).get("variant")
    if stage not in ("stage1", "stage2") or variant not in _VARIANT_NAMES:
        raise ValueError(
            f"run config: stage {stage!r}, variant {variant!r}; want a stage1 or stage2 run of "
            f"a variant in {', '.join(_VARIANT_NAMES)}"
        )
    if stage == "stage2":
        name = "FullModel" if variant == "full" else f"{_VARIANT_NAMES[variant]}+Stage2"
    else:
        name = _VARIANT_NAMES[variant]
    return name + ("-gtmask" if run_config.get("mask_source") == "gt" else "")


class RunPredictor:
    """A trained ``stage1`` or ``stage2`` run folder as a :class:`Predictor` (module docstring).

    Args:
        run_dir: the run folder (``config.json`` + ``model.safetensors``).
        name: the column name; default :func:`method_name` of the run config.
        batch_size: frames per forward pass (``stage1_rnn``: frames per GRU chunk).
        progress: show a progress bar over the batches.
        mask_cache: a dict shared by the predictors of one evaluation: runs on the same shape
            run then compute each frame's predicted mask once (keyed by the shape weights).

    Raises:
        CheckpointError: the folder is not a run, its upstream runs are missing, or their
            weights are not the ones the run was trained on.
        ValueError: a run of another stage (a shape run alone is no method).
    """

    def __init__(
        self,
        run_dir: Path,
        *,
        name: str | None = None,
        batch_size: int = 64,
        progress: bool = False,
        mask_cache: dict[str, Any] | None = None,
    ) -> None:
        from egopose.models import ModelConfig
        from egopose.training.checkpoint import CheckpointError, load_run, read_run_config

        self.run_dir = Path(run_dir)
        self.config = read_run_config(self.run_dir)
        self.name = name or method_name(self.config)
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        self.batch_size = batch_size
        self.progress = progress
        self.stage = self.config["stage"]
        upstream = self.config.get("upstream") or {}
        if self.stage == "stage2":
            ref = upstream.get("stage1_run")
            if ref is None:
                raise CheckpointError(f"{self.run_dir / 'config.json'}: no upstream stage1_run")
            self.stage1_dir = Path(ref["path"])
            s1_config = read_run_config(self.stage1_dir, stage="stage1")
            if s1_config.get("weights_sha256") != ref.get("weights_sha256"):
                raise CheckpointError(
                    f"{self.stage1_dir}: its weights are not the ones {self.run_dir} was "
                    "trained on (sha256 differs); retrain stage 2"
                )
            self.stage1_config = s1_config
            config, self._weights = load_run(self.run_dir, stage="stage2")
            self._task: Any = None
        else:
            self.stage1_dir = self.run_dir
            self.stage1_config = self.config
            self._weights = None
            self._task = None
        self.cfg1 = ModelConfig.from_dict(self.stage1_config["model"])
        shape_ref = (self.stage1_config.get("upstream") or {}).get("shape_run")
        self.shape_dir = Path(shape_ref["path"]) if shape_ref else None
        if shape_ref is not None:
            s_config = read_run_config(self.shape_dir, stage="shape")
            if s_config.get("weights_sha256") != shape_ref.get("weights_sha256"):
                raise CheckpointError(
                    f"{self.shape_dir}: its weights are not the ones {self.stage1_dir} was "
                    "trained on (sha256 differs)"
                )
        self.mask_source = self.config.get("mask_source")
        self.shape_sha256 = shape_ref.get("weights_sha256") if shape_ref else None
        self.mask_cache = mask_cache
        self._stage1: Any = None
        self._inputs: Any = None

    # -- what the run reads ------------------------------------------------------------
    @property
    def fields(self) -> tuple[str, ...]:
        """The per-pixel dataset fields the run's inputs need."""
        if self.stage == "stage2" or (self.cfg1.uses_shape and self.cfg1.variant != "hand_map"):
            return {"gt": ("mask",), "shape_net": ("rgb",)}.get(self.mask_source or "", ())
        return ()

    def source(self) -> dict[str, Any]:
        """Provenance recorded with the results: the run folders and their weights."""
        out: dict[str, Any] = {
            "kind": "run",
            "run": str(self.run_dir.resolve()),
            "stage": self.stage,
            "variant": self.cfg1.variant,
            "mask_source": self.mask_source,
            "weights_sha256": self.config.get("weights_sha256"),
        }
        if self.stage == "stage2":
            out["stage1_run"] = str(self.stage1_dir.resolve())
        if self.shape_dir is not None:
            out["shape_run"] = str(self.shape_dir.resolve())
        return out

    def _check_camera(self, dataset: SyntheticDataset) -> None:
        want = self.config["dataset"]["camera"]
        have = dataset.manifest["camera"]
        if want != have:
            raise ValueError(
                f"{self.run_dir}: trained for camera {want}, the dataset's is {have}; the "
                "shape net and the pose volume only hold for the camera they were trained on"
            )

    def _pool(self, dataset: SyntheticDataset, seqs: Sequence[int]) -> Any:
        from egopose.training.data import FramePool

        ids = [dataset.records[s]["id"] for s in seqs]
        key = hashlib.sha1(
            "|".join([*map(str, dataset.roots), dataset.side, *ids]).encode()
        ).hexdigest()[:16]
        window = self.cfg1.mhi_window if self.cfg1.uses_motion else None
        return FramePool(dataset, ids, fields=self.fields, window=window, name=f"eval:{key}")

    def _stage1_inputs(self, camera: Any) -> Any:
        from egopose.training.stages import _Stage1Inputs, load_shape_net, load_stage1

        if self._inputs is None:
            self._stage1 = load_stage1(self.stage1_dir)[0]
            needs_mask = self.cfg1.uses_shape and self.cfg1.variant != "hand_map"
            source = self.mask_source if needs_mask else None
            shape_net = (
                load_shape_net(self.shape_dir)[0]
                if source == "shape_net" and self.shape_dir is not None
                else None
            )
            if source == "shape_net" and shape_net is None:
                raise ValueError(f"{self.stage1_dir}: mask source 'shape_net' but no shape run")
            self._inputs = _Stage1Inputs(
                self.cfg1,
                camera,
                tuple(self.stage1_config["dataset"]["head_to_camera_m"]),
                mask_source=source,
                shape_net=shape_net,
            )
            self._share_masks(self._inputs)
        return self._inputs

    def _share_masks(self, inputs: Any) -> None:
        """Use the evaluation's shared memo of shape-net masks (a pure function of the frame and
        the shape weights) in ``inputs``, a training ``_Stage1Inputs``."""
        if self.mask_cache is None or inputs.mask_source != "shape_net" or not self.shape_sha256:
            return
        inputs._masks = self.mask_cache.setdefault(self.shape_sha256, inputs._masks)

    def _stage2_task(self, pool: Any) -> Any:
        from egopose.training.checkpoint import load_state_dict_into
        from egopose.training.stages import Stage2Task, TrainingData

        if self._task is None:
            data = TrainingData(train=pool, val=pool, info=self.config["dataset"])
            task = Stage2Task(
                data,
                stage1_run=self.stage1_dir,
                gt_mask=self.mask_source == "gt",
                val_max_frames=1,
                model_overrides=self.config["model"],
            )
            load_state_dict_into(task.model, self._weights, source=self.run_dir)
            task.model.eval().requires_grad_(False)
            self._share_masks(task.inputs)
            self._task = task
        return self._task

    # -- prediction ----------------------------------------------------------------------
    def predict(self, dataset: SyntheticDataset, indices: np.ndarray) -> Prediction:
        """Estimates for the flat frame ``indices`` of ``dataset`` (module docstring)."""
        from tqdm.auto import tqdm

        self._check_camera(dataset)
        idx = _check_indices(dataset, indices)
        n = len(idx)
        kp, f, u = np.zeros((n, NUM_KEYPOINTS, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        if n == 0:
            return Prediction(kp, f, u)
        groups = _by_sequence(dataset, idx)
        seqs = list(groups)
        pool = self._pool(dataset, seqs)
        starts = np.asarray(dataset._starts)
        counts = [int(dataset.records[s]["frames"]) for s in seqs]
        pool_start = dict(zip(seqs, np.concatenate([[0], np.cumsum(counts)])[:-1], strict=True))
        rnn = self.stage == "stage1" and self.cfg1.variant == "stage1_rnn"
        if rnn:
            total = sum(int((idx[p] - starts[s]).max()) + 1 for s, p in groups.items())
        else:
            total = n
        bar = tqdm(total=total, desc=self.name, unit="frame", disable=not self.progress)
        with torch.no_grad(), bar:
            if rnn:
                for s, pos in groups.items():
                    local = idx[pos] - starts[s]
                    out = self._rnn_sequence(pool, int(pool_start[s]), int(local.max()) + 1, bar)
                    kp[pos], f[pos], u[pos] = (o[local] for o in out)
            else:
                pool_idx = np.concatenate(
                    [idx[p] - starts[s] + pool_start[s] for s, p in groups.items()]
                )
                order = np.concatenate(list(groups.values()))
                for a in range(0, n, self.batch_size):
                    rows = pool_idx[a : a + self.batch_size]
                    out = self._batch(pool, rows)
                    pos = order[a : a + self.batch_size]
                    kp[pos], f[pos], u[pos] = out
                    bar.update(len(rows))
        return Prediction(kp, f, u)

    def _batch(self, pool: Any, rows: np.ndarray) -> tuple[np.ndarray, ...]:
        zeros = np.zeros(len(rows), bool)
        if self.stage == "stage2":
            task = self._stage2_task(pool)
            b = task._batch(pool, rows, zeros)
            kp2 = task.model(b.volume, b.motion_feature, b.kp1)
            return kp2.double().numpy(), b.f1.double().numpy(), b.u1.double().numpy()
        inputs = self._stage1_inputs(pool.camera)
        pb = inputs.build(pool.batch(rows, zeros), 1, pool.width)
        out = self._stage1(pb.mhi, pb.shape_input)
        return out.keypoints.double().numpy(), out.f.double().numpy(), out.u.double().numpy()

    def _rnn_sequence(self, pool: Any, first: int, length: int, bar: Any) -> list[np.ndarray]:
        """Stage1RNN over pool frames ``first … first + length - 1`` in order, carrying the
        GRU state across chunks of ``batch_size`` frames."""
        inputs = self._stage1_inputs(pool.camera)
        hidden = None
        parts: list[tuple[np.ndarray, ...]] = []
        for a in range(0, length, self.batch_size):
            rows = np.arange(first + a, first + min(a + self.batch_size, length))
            pb = inputs.build(pool.batch(rows), 1, pool.width)
            out, hidden = self._stage1.forward_with_state(
                pb.mhi[None], pb.shape_input[None], hidden
            )
            parts.append(tuple(t[0].double().numpy() for t in (out.keypoints, out.f, out.u)))
            bar.update(len(rows))
        return [np.concatenate([p[k] for p in parts]) for k in range(3)]


# ------------------------------------------------------------------------------------------
# constant baselines
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ConstantPredictor:
    """The same pose for every frame (AllStand, AllSit).

    Attributes:
        name: the column name.
        keypoints: ``(17, 3)`` body-local keypoints, metres.
        f, u: ``(3,)`` head vectors, body-local frame.
        info: how the pose was made (recorded with the results).
    """

    name: str
    keypoints: np.ndarray
    f: np.ndarray
    u: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)

    def predict(self, dataset: SyntheticDataset, indices: np.ndarray) -> Prediction:
        n = len(_check_indices(dataset, indices))
        return Prediction(
            np.broadcast_to(self.keypoints, (n, NUM_KEYPOINTS, 3)).astype(np.float64),
            np.broadcast_to(self.f, (n, 3)).astype(np.float64),
            np.broadcast_to(self.u, (n, 3)).astype(np.float64),
        )

    def source(self) -> dict[str, Any]:
        return {"kind": "constant", **self.info}


def head_pose(f: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The mean head pose of some frames: the mean ``f`` normalised, and the mean ``u`` made
    orthogonal to it (Gram–Schmidt) and normalised. With no frames: ``f = +z``, ``u = +y``."""
    f = np.asarray(f, np.float64).reshape(-1, 3)
    u = np.asarray(u, np.float64).reshape(-1, 3)
    if len(f) == 0:
        return np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])
    fm = f.mean(0)
    fm /= np.linalg.norm(fm)
    um = u.mean(0)
    um = um - (um @ fm) * fm
    return fm, um / np.linalg.norm(um)


def all_stand(train: SyntheticDataset, *, g_min: float = 0.95) -> ConstantPredictor:
    """AllStand: the mean body-local keypoints of the train frames with ``g >= g_min``
    (standing: the camera at least ``g_min`` of its standing height), with their mean head pose
    (:func:`head_pose`).

    Raises:
        ValueError: the dataset side is not ``train`` or has no standing frame.
    """
    if train.side != "train":
        raise ValueError(f"AllStand is made from the train side, got side {train.side!r}")
    g = train.array("g")
    keep = g >= g_min
    if not keep.any():
        raise ValueError(f"no train frame has g >= {g_min} (standing); cannot make AllStand")
    kp = train.array("keypoints_body_m")[keep].astype(np.float64).mean(0)
    f, u = head_pose(train.array("f_body")[keep], train.array("u_body")[keep])
    info = {"from": "train split", "rule": f"g >= {g_min}", "frames": int(keep.sum())}
    return ConstantPredictor("AllStand", kp, f, u, info)


def procedural_sit_pose(
    *, seed: int = 0, g_max: float = 0.75
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """A sitting pose from the procedural generator's ``sit`` action.

    The action sits down onto a chair, stays seated and stands up; the frames whose head is below
    ``g_max`` of its highest (standing) height are averaged. Returns ``(keypoints (17, 3), f, u,
    frames used)`` in the body-local frame of the 1.70 m body.
    """
    from egopose.motion import ActionSpec, generate_script
    from egopose.skeleton.body import body_poses

    motion = generate_script([ActionSpec("sit", duration_s=8.0)], seed=seed)
    poses = body_poses(motion)
    head_y = poses.p_world_head_m[:, 1]
    keep = head_y < g_max * head_y.max()
    if not keep.any():
        raise ValueError(f"the procedural sit action never lowers the head below {g_max}")
    R_world_body = poses.Ts_world_body[keep, :3, :3]
    f = np.einsum("nji,nj->ni", R_world_body, poses.f_world[keep])
    u = np.einsum("nji,nj->ni", R_world_body, poses.u_world[keep])
    fm, um = head_pose(f, u)
    return poses.keypoints_body_m[keep].mean(0), fm, um, int(keep.sum())


def all_sit(
    train: SyntheticDataset, *, g_max: float = 0.75, min_frames: int = 100, seed: int = 0
) -> ConstantPredictor:
    """AllSit: the mean body-local keypoints of the train frames with ``g < g_max`` (lowered:
    sitting, squatting, kneeling) and their mean head pose; when the train side has fewer than
    ``min_frames`` such frames, the seated frames of the procedural ``sit`` action
    (:func:`procedural_sit_pose`)."""
    if train.side != "train":
        raise ValueError(f"AllSit is made from the train side, got side {train.side!r}")
    g = train.array("g")
    keep = g < g_max
    if int(keep.sum()) >= min_frames:
        kp = train.array("keypoints_body_m")[keep].astype(np.float64).mean(0)
        f, u = head_pose(train.array("f_body")[keep], train.array("u_body")[keep])
        info = {"from": "train split", "rule": f"g < {g_max}", "frames": int(keep.sum())}
    else:
        kp, f, u, n = procedural_sit_pose(seed=seed, g_max=g_max)
        info = {
            "from": "procedural sit action",
            "rule": f"head below {g_max} of its standing height",
            "frames": n,
            "train_frames_below": int(keep.sum()),
        }
    return ConstantPredictor("AllSit", kp, f, u, info)
