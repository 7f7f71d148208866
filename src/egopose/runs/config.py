"""The run config: what a trained run folder is, as one frozen, typed value.

Design. ``RUN/config.json`` is the JSON form of :class:`RunConfig` and the only description of a
run; it is read and written here and nowhere else (:mod:`egopose.runs.folder`), so every consumer
gets typed fields, not a raw dict. The on-disk schema is the one training has always written
(``format_version`` 1, keys in this order)::

    format, format_version, stage,
    method                      # baselines: the paper's column name
    model, dataset,
    mask_source                 # stage1, stage2: "shape_net", "gt" or null
    clip_frames                 # stage1
    loss_weights                # stage1, stage2, baselines
    upstream                    # stage1: {shape_run}; stage2: {stage1_run, shape_run}
    kp1_noise_m                 # stage2
    fold_runs                   # stage2 on out-of-fold stage-1 outputs: [{path, sha256}, ...]
    train, code, result, step, weights_sha256

An upstream run is recorded by its resolved path and the sha256 of the weights the run was trained
on (:class:`UpstreamRun`); :func:`egopose.runs.folder.verify_upstream` is the one check of it.
``model`` is a :class:`~egopose.models.ModelConfig` for the paper's stages; a baseline's network
config belongs to :mod:`egopose.baselines` (above this package), so a baseline run keeps it as the
mapping its config class reads. Fields missing from folders written by older code take defaults,
so those folders still load.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal, get_args

from egopose.camera import FisheyeCamera
from egopose.losses import LossWeights
from egopose.models import ModelConfig, Variant
from egopose.runs.tensors import FORMAT, CheckpointError
from egopose.runs.train_config import STAGES, TrainConfig

__all__ = [
    "BASELINE_STAGES",
    "CONFIG_NAME",
    "FORMAT_VERSION",
    "MASK_SOURCES",
    "MODEL_NAME",
    "RUN_STAGES",
    "BaselineStage",
    "DatasetIdentity",
    "MaskSource",
    "RunConfig",
    "RunStage",
    "SplitIdentity",
    "TrainOutcome",
    "UpstreamRun",
]

FORMAT_VERSION = 1
CONFIG_NAME = "config.json"
MODEL_NAME = "model.safetensors"

BaselineStage = Literal["xr_egopose", "pd_egopose", "head_only"]
BASELINE_STAGES: tuple[str, ...] = get_args(BaselineStage)
RunStage = Literal["shape", "stage1", "stage2", "xr_egopose", "pd_egopose", "head_only"]
RUN_STAGES: tuple[str, ...] = get_args(RunStage)
MaskSource = Literal["shape_net", "gt"]
MASK_SOURCES: tuple[str, ...] = get_args(MaskSource)
UpstreamStage = Literal["shape", "stage1"]
_UPSTREAM_KEY = {"shape": "shape_run", "stage1": "stage1_run"}


@dataclass(frozen=True)
class UpstreamRun:
    """A run this one was trained on: its stage, folder and the sha256 of its weights then."""

    stage: UpstreamStage
    path: Path
    sha256: str

    def __post_init__(self) -> None:
        if self.stage not in _UPSTREAM_KEY:
            raise ValueError(f"UpstreamRun.stage={self.stage!r}: want 'shape' or 'stage1'")
        object.__setattr__(self, "path", Path(self.path))

    def to_dict(self) -> dict[str, str]:
        return {"path": str(self.path), "weights_sha256": self.sha256}


def _upstream(stage: str, ref: Mapping[str, Any], here: Path) -> UpstreamRun:
    """An upstream run as recorded (a relative path is relative to the recording config)."""
    return UpstreamRun(stage, here / ref["path"], str(ref["weights_sha256"]))  # type: ignore[arg-type]


@dataclass(frozen=True)
class SplitIdentity:
    """The dataset view a run was trained on (``egopose train --split-method ...``)."""

    method: str
    seed: int
    train_only_sequences: int
    sources: tuple[str, ...] | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "method": self.method,
            "seed": self.seed,
            "train_only_sequences": self.train_only_sequences,
            "sources": None if self.sources is None else list(self.sources),
        }


def _fold(value: Any) -> tuple[int, int]:
    """A recorded fold ``[k, n]`` (``1 <= k <= n``, ``n >= 2``) as a tuple; else ValueError."""
    fold = tuple(value) if isinstance(value, list | tuple) else ()
    if not (
        len(fold) == 2
        and all(isinstance(v, int) and not isinstance(v, bool) for v in fold)
        and 1 <= fold[0] <= fold[1]
        and fold[1] >= 2
    ):
        raise ValueError(f"DatasetIdentity.fold: want [k, n], 1 <= k <= n, n >= 2; got {value!r}")
    return fold


@dataclass(frozen=True)
class DatasetIdentity:
    """Which data a run was trained on.

    Attributes:
        roots: the dataset folders (resolved).
        manifest_hash: :func:`egopose.training.data.manifest_hash` of the dataset.
        camera: the dataset camera as recorded (``FisheyeCamera.to_dict``); :attr:`fisheye` is
            the camera model.
        train_subjects, val_subjects: the subjects trained on and held out for validation.
        train_frames, val_frames: frames of each.
        head_to_camera_m: the head-to-camera offset of the training bodies.
        split: the dataset view (``None`` in folders older than the record).
        train_sequences: ids of every sequence of the train side (evaluation warns when it
            scores one of them).
        fold: ``(k, n)`` when the run left fold ``k`` of ``n`` out of its training pool
            (:mod:`egopose.training.folds`); ``fold_sequences`` are the sequences it left out.
    """

    roots: tuple[str, ...]
    manifest_hash: str
    camera: Mapping[str, Any]
    train_subjects: tuple[str, ...]
    val_subjects: tuple[str, ...]
    train_frames: int
    val_frames: int
    head_to_camera_m: tuple[float, float, float]
    split: SplitIdentity | None = None
    train_sequences: tuple[str, ...] = ()
    fold: tuple[int, int] | None = None
    fold_sequences: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if len(self.head_to_camera_m) != 3:
            raise ValueError(f"DatasetIdentity.head_to_camera_m: want 3 values, got "
                             f"{self.head_to_camera_m!r}")  # fmt: skip
        object.__setattr__(self, "camera", MappingProxyType(dict(self.camera)))
        if self.fold is not None:
            object.__setattr__(self, "fold", _fold(self.fold))
        for name in (
            "roots",
            "train_subjects",
            "val_subjects",
            "train_sequences",
            "fold_sequences",
        ):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        object.__setattr__(self, "head_to_camera_m", tuple(float(v) for v in self.head_to_camera_m))

    @property
    def fisheye(self) -> FisheyeCamera:
        """The training camera."""
        return FisheyeCamera.from_dict(self.camera)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "roots": list(self.roots),
            "manifest_hash": self.manifest_hash,
            "camera": dict(self.camera),
            "train_subjects": list(self.train_subjects),
            "val_subjects": list(self.val_subjects),
            "train_frames": self.train_frames,
            "val_frames": self.val_frames,
            "head_to_camera_m": list(self.head_to_camera_m),
        }
        if self.split is not None:
            out["split"] = self.split.to_dict()
        out["train_sequences"] = list(self.train_sequences)
        if self.fold is not None:
            out["fold"] = list(self.fold)
            out["fold_sequences"] = list(self.fold_sequences)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DatasetIdentity:
        split = data.get("split")
        return cls(
            roots=tuple(data["roots"]),
            manifest_hash=str(data["manifest_hash"]),
            camera=data["camera"],
            train_subjects=tuple(data.get("train_subjects", ())),
            val_subjects=tuple(data.get("val_subjects", ())),
            train_frames=int(data.get("train_frames", 0)),
            val_frames=int(data.get("val_frames", 0)),
            head_to_camera_m=tuple(data["head_to_camera_m"]),
            split=None
            if split is None
            else SplitIdentity(
                method=split["method"],
                seed=int(split["seed"]),
                train_only_sequences=int(split["train_only_sequences"]),
                sources=None if split.get("sources") is None else tuple(split["sources"]),
            ),
            train_sequences=tuple(data.get("train_sequences", ())),
            fold=None if data.get("fold") is None else _fold(data["fold"]),
            fold_sequences=tuple(data.get("fold_sequences", ())),
        )


@dataclass(frozen=True)
class TrainOutcome:
    """The last training loss and validation metrics, recorded with each checkpoint."""

    train_loss: float = math.nan
    val: Mapping[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"train_loss": self.train_loss, "val": dict(self.val)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainOutcome:
        loss = data.get("train_loss")
        val = {k: (math.nan if v is None else float(v)) for k, v in data.get("val", {}).items()}
        return cls(math.nan if loss is None else float(loss), val)


@dataclass(frozen=True)
class RunConfig:
    """A run folder's ``config.json`` (module docstring for the schema).

    Attributes:
        stage: what the run trained (:data:`RUN_STAGES`).
        model: the network config (:class:`ModelConfig` for the paper's stages; a mapping for
            a baseline, read by its config class).
        dataset: the data it was trained on (``None`` only for runs of no dataset, e.g. tests).
        mask_source: stage 1 and 2: where the mask came from (``None``: no mask).
        clip_frames: stage 1: frames per training clip (1 unless ``stage1_rnn``).
        loss_weights: the loss weights used.
        upstream: the runs this one was trained on (stage 1: the shape run, if any; stage 2:
            the stage-1 run and its shape run).
        kp1_noise_m: stage 2: the stage-1 keypoint jitter in training.
        fold_runs: stage 2: the stage-1 runs of the folds whose outputs it was trained on
            (``egopose train stage2 --fold-run``; empty: the stage-1 run's own outputs).
        method: baselines: the paper's column name.
        train: the training config (set by the loop).
        code: ``egopose`` version and git commit of the code that trained it.
        result: the last training loss and validation metrics.
        step: optimiser steps of the weights beside it.
        weights_sha256: sha256 of ``model.safetensors`` beside it.
    """

    stage: RunStage
    model: ModelConfig | Mapping[str, Any]
    dataset: DatasetIdentity | None = None
    mask_source: MaskSource | None = None
    clip_frames: int | None = None
    loss_weights: LossWeights | None = None
    upstream: tuple[UpstreamRun, ...] = ()
    kp1_noise_m: float | None = None
    fold_runs: tuple[UpstreamRun, ...] = ()
    method: str | None = None
    train: TrainConfig | None = None
    code: Mapping[str, Any] | None = None
    result: TrainOutcome | None = None
    step: int | None = None
    weights_sha256: str | None = None

    def __post_init__(self) -> None:
        if self.stage not in RUN_STAGES:
            raise ValueError(f"RunConfig.stage={self.stage!r}: want one of {', '.join(RUN_STAGES)}")
        if self.stage in STAGES:
            if not isinstance(self.model, ModelConfig):
                raise ValueError(f"RunConfig.model of a {self.stage} run must be a ModelConfig")
        elif isinstance(self.model, ModelConfig):
            raise ValueError(
                f"RunConfig.model of a {self.stage} run must be a mapping (the baseline's config)"
            )
        else:
            object.__setattr__(self, "model", MappingProxyType(dict(self.model)))
        if self.mask_source is not None and self.mask_source not in MASK_SOURCES:
            raise ValueError(f"RunConfig.mask_source={self.mask_source!r}: want one of "
                             f"{', '.join(MASK_SOURCES)} or None")  # fmt: skip
        object.__setattr__(self, "upstream", tuple(self.upstream))
        object.__setattr__(self, "fold_runs", tuple(self.fold_runs))
        if self.fold_runs and self.stage != "stage2":
            raise ValueError(
                f"RunConfig.fold_runs: only a stage-2 run has them, not a {self.stage}"
            )
        if any(u.stage != "stage1" for u in self.fold_runs):
            raise ValueError("RunConfig.fold_runs: stage-1 runs only")
        stages = [u.stage for u in self.upstream]
        if len(set(stages)) != len(stages):
            raise ValueError(f"RunConfig.upstream: one run per stage, got {stages}")

    # -- typed views -------------------------------------------------------------------------
    @property
    def model_config(self) -> ModelConfig:
        """The :class:`ModelConfig` of a paper-stage run.

        Raises:
            CheckpointError: a baseline run (its config belongs to its baseline).
        """
        if not isinstance(self.model, ModelConfig):
            raise CheckpointError(f"a {self.stage!r} run has no ModelConfig")
        return self.model

    @property
    def baseline_model(self) -> Mapping[str, Any]:
        """The network config of a baseline run, as the mapping its config class reads.

        Raises:
            CheckpointError: a paper-stage run (its config is :attr:`model_config`).
        """
        if isinstance(self.model, ModelConfig):
            raise CheckpointError(f"a {self.stage!r} run has a ModelConfig, not a baseline's")
        return self.model

    @property
    def variant(self) -> Variant | None:
        """The model variant of a paper-stage run (``None`` for baselines)."""
        return self.model.variant if isinstance(self.model, ModelConfig) else None

    @property
    def finished(self) -> bool:
        """Whether the run trained all its steps (``step == train.max_steps``): a training that
        was interrupted leaves a config of its last checkpoint, with a smaller ``step``; one that
        records no schedule (older or hand-made folders) counts as finished."""
        if self.train is None or self.step is None:
            return True
        return self.step >= self.train.max_steps

    def upstream_run(self, stage: UpstreamStage) -> UpstreamRun | None:
        """The recorded upstream run of ``stage``, or ``None``."""
        return next((u for u in self.upstream if u.stage == stage), None)

    def require_dataset(self) -> DatasetIdentity:
        """:attr:`dataset`, or a :class:`CheckpointError` for a run that records none."""
        if self.dataset is None:
            raise CheckpointError(f"a {self.stage!r} run config without a dataset record")
        return self.dataset

    # -- JSON --------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The ``config.json`` content (module docstring's key order)."""
        s = self.stage
        out: dict[str, Any] = {"format": FORMAT, "format_version": FORMAT_VERSION, "stage": s}
        if self.method is not None:
            out["method"] = self.method
        out["model"] = (
            self.model.to_dict() if isinstance(self.model, ModelConfig) else dict(self.model)
        )
        out["dataset"] = None if self.dataset is None else self.dataset.to_dict()
        if s in ("stage1", "stage2"):
            out["mask_source"] = self.mask_source
        if s == "stage1":
            out["clip_frames"] = self.clip_frames
        if self.loss_weights is not None:
            out["loss_weights"] = self.loss_weights.to_dict()
        if s in ("stage1", "stage2"):
            keys = ("stage1_run", "shape_run") if s == "stage2" else ("shape_run",)
            refs = {_UPSTREAM_KEY[u.stage]: u.to_dict() for u in self.upstream}
            out["upstream"] = {k: refs.get(k) for k in keys}
        if s == "stage2":
            out["kp1_noise_m"] = self.kp1_noise_m
        if self.fold_runs:
            out["fold_runs"] = [u.to_dict() for u in self.fold_runs]
        for name in ("train", "code", "result"):
            value = getattr(self, name)
            if value is not None:
                out[name] = dict(value) if name == "code" else value.to_dict()
        if self.step is not None:
            out["step"] = self.step
        if self.weights_sha256 is not None:
            out["weights_sha256"] = self.weights_sha256
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: Path | str = CONFIG_NAME) -> RunConfig:
        """Parse a ``config.json`` (older folders' missing fields take defaults).

        Raises:
            CheckpointError: another format, or a field that does not parse (named with
                ``source``).
        """
        if data.get("format") != FORMAT:
            raise CheckpointError(f"{source}: format {data.get('format')!r}, want {FORMAT!r}")
        stage = data.get("stage")
        if not isinstance(data.get("model"), Mapping):
            raise CheckpointError(
                f"{source}: no 'model' (the network config the weights were trained with); "
                "the run config is damaged"
            )
        try:
            if stage in STAGES:
                model: Any = ModelConfig.from_dict(dict(data["model"]))
            else:
                model = dict(data["model"])
            # A relative upstream path is relative to the folder of the config that records it
            # (the shipped models, egopose.runs.pretrained, refer to each other that way).
            here = Path(source).parent
            upstream = [
                _upstream(stage, ref, here)
                for stage, key in _UPSTREAM_KEY.items()
                if (ref := (data.get("upstream") or {}).get(key)) is not None
            ]
            weights = data.get("loss_weights")
            if data.get("code") is not None and not isinstance(data["code"], Mapping):
                raise TypeError(f"'code' is {data['code']!r:.40}, want an object")
            if data.get("step") is not None and not int(data["step"]) >= 0:
                raise ValueError(f"'step' is {data['step']!r}, want a count >= 0")
            return cls(
                stage=stage,  # type: ignore[arg-type]
                model=model,
                dataset=None if data.get("dataset") is None
                else DatasetIdentity.from_dict(data["dataset"]),
                mask_source=data.get("mask_source"),
                clip_frames=None if data.get("clip_frames") is None else int(data["clip_frames"]),
                loss_weights=None if weights is None else LossWeights.from_dict(weights),
                upstream=tuple(upstream),
                kp1_noise_m=None if data.get("kp1_noise_m") is None
                else float(data["kp1_noise_m"]),
                fold_runs=tuple(_upstream("stage1", r, here) for r in data.get("fold_runs") or ()),
                method=data.get("method"),
                train=None if data.get("train") is None else TrainConfig.from_dict(data["train"]),
                code=data.get("code"),
                result=None if data.get("result") is None
                else TrainOutcome.from_dict(data["result"]),
                step=None if data.get("step") is None else int(data["step"]),
                weights_sha256=data.get("weights_sha256"),
            )  # fmt: skip
        except (AttributeError, KeyError, OverflowError, TypeError, ValueError) as exc:
            raise CheckpointError(f"{source}: not a valid run config ({exc})") from None
