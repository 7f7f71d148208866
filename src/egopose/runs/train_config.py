"""How one stage is trained: one frozen, validated config per run, and its presets.

Design. :class:`TrainConfig` holds everything the optimisation depends on (steps, batch, AdamW
settings, schedule, validation cadence, seed, augmentation switches). It is part of the run's
:class:`~egopose.runs.config.RunConfig` (``config.json``'s ``train``) and compared field by field
when a run is resumed, so a resumed run cannot silently change its schedule.
:meth:`TrainConfig.preset` gives the per-stage defaults of the ``cpu`` and ``paper`` presets
(docs/training.md states the numbers and why). The schedule itself is
:func:`egopose.training.schedule.learning_rate`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, get_args

__all__ = [
    "PRECISIONS",
    "PRESETS",
    "SHAPE_AUGMENTS",
    "STAGES",
    "Precision",
    "Stage",
    "TrainConfig",
    "native_bf16",
]

Stage = Literal["shape", "stage1", "stage2"]
"""The paper's three training stages (a run folder's ``stage``; baselines add theirs)."""
STAGES: tuple[str, ...] = get_args(Stage)
PRESETS = ("cpu", "paper")
SHAPE_AUGMENTS: tuple[str, ...] = ("background", "negatives", "recolour", "prints", "sensor")
"""The shape net's fresh-composite steps, in run order (:mod:`egopose.training.shape_augment`)."""
Precision = Literal["fp32", "bf16"]
"""The number format of a training step's passes (``TrainConfig.precision``)."""
PRECISIONS: tuple[str, ...] = get_args(Precision)


@functools.lru_cache(maxsize=1)
def native_bf16(cpuinfo: Path = Path("/proc/cpuinfo")) -> bool:
    """Whether this CPU computes in bfloat16 natively (the ``avx512_bf16`` or ``amx_bf16``
    flag of ``cpuinfo``; ``False`` where the file is absent, as off Linux). Elsewhere oneDNN
    emulates bf16 and it is slower than fp32, so the ``cpu`` preset's bf16 applies only here."""
    try:
        text = cpuinfo.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return False
    for line in text.splitlines():
        if line.startswith("flags"):
            flags = set(line.partition(":")[2].split())
            return bool(flags & {"avx512_bf16", "amx_bf16"})
    return False


@dataclass(frozen=True)
class TrainConfig:
    """How one stage is trained.

    Attributes:
        stage: ``"shape"``, ``"stage1"`` or ``"stage2"``.
        max_steps: optimiser steps (the loop is bounded by this, not by epochs).
        batch_size: global batch (summed over DDP processes; must divide by the world size).
        lr: peak learning rate of AdamW.
        weight_decay: AdamW decoupled weight decay.
        warmup_steps: linear warmup steps from 0 to ``lr``.
        min_lr_ratio: the cosine decays to ``min_lr_ratio * lr`` at ``max_steps``.
        grad_clip: clip the global gradient norm to this (0 disables).
        val_every: validate (and checkpoint) every this many steps, and at the end.
        val_max_frames: validate on at most this many held-out frames (evenly spaced).
        checkpoint_every: checkpoint every this many steps (0: only with validation / at the end).
        log_every: write a training line to ``metrics.jsonl`` every this many steps.
        seed: seeds the initialisation, the data order and the augmentation.
        mirror: left/right mirror each training frame with probability 1/2
            (:mod:`egopose.training.augment`).
        shape_augment: the shape net's fresh-composite steps that run (names of
            :data:`SHAPE_AUGMENTS`, stored in that order; empty: the stored composites as they
            are, which is also what a run written before the field existed did).
        shape_negative_prob: the probability that a shape-net training image is an empty view
            (a bank background with no body, an empty mask: the ``negatives`` step,
            :attr:`egopose.training.shape_augment.ShapeAugment.negative_prob`); 0.08 in runs
            written before the field existed.
        precision: ``"fp32"``, or ``"bf16"`` (the shape net only): its forward pass runs
            under ``torch.autocast`` with bfloat16 (convolutions in bfloat16, and so their
            gradients; the weights, optimiser and losses in fp32), the net in channels-last
            memory; 1.25× the steps per second on the idle 2-core machine, whose CPU has
            AVX-512 BF16 (docs/training.md, "bf16"). A run written before the field existed
            was fp32.
    """

    stage: Stage = "stage1"
    max_steps: int = 2000
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 100
    min_lr_ratio: float = 0.05
    grad_clip: float = 5.0
    val_every: int = 250
    val_max_frames: int = 2048
    checkpoint_every: int = 0
    log_every: int = 10
    seed: int = 0
    mirror: bool = True
    shape_augment: tuple[str, ...] = ()
    shape_negative_prob: float = 0.08
    precision: Precision = "fp32"

    def __post_init__(self) -> None:
        if self.precision not in PRECISIONS:
            raise ValueError(
                f"TrainConfig.precision={self.precision!r}: want one of {', '.join(PRECISIONS)}"
            )
        unknown = sorted(set(self.shape_augment) - set(SHAPE_AUGMENTS))
        if unknown:
            raise ValueError(
                f"TrainConfig.shape_augment {unknown}: want names of {', '.join(SHAPE_AUGMENTS)}"
            )
        object.__setattr__(
            self, "shape_augment", tuple(n for n in SHAPE_AUGMENTS if n in set(self.shape_augment))
        )
        if self.stage not in STAGES:
            raise ValueError(f"TrainConfig.stage={self.stage!r}: want one of {', '.join(STAGES)}")
        for name in ("max_steps", "batch_size", "val_every", "val_max_frames", "log_every"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"TrainConfig.{name} must be an int >= 1, got {value!r}")
        for name in ("warmup_steps", "checkpoint_every", "seed"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 0):
                raise ValueError(f"TrainConfig.{name} must be an int >= 0, got {value!r}")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"TrainConfig.lr must be positive, got {self.lr}")
        if not (math.isfinite(self.weight_decay) and self.weight_decay >= 0):
            raise ValueError(f"TrainConfig.weight_decay must be >= 0, got {self.weight_decay}")
        if not 0.0 <= self.min_lr_ratio <= 1.0:
            raise ValueError(f"TrainConfig.min_lr_ratio must be in [0, 1], got {self.min_lr_ratio}")
        if not (math.isfinite(self.grad_clip) and self.grad_clip >= 0):
            raise ValueError(f"TrainConfig.grad_clip must be >= 0, got {self.grad_clip}")
        if not 0.0 <= self.shape_negative_prob <= 1.0:
            raise ValueError(
                f"TrainConfig.shape_negative_prob must be in [0, 1], got {self.shape_negative_prob}"
            )

    @classmethod
    def preset(
        cls, stage: Stage, preset: str = "cpu", *, device: str = "cpu", **overrides: Any
    ) -> TrainConfig:
        """Per-stage defaults of a preset, with field overrides (``None`` values are ignored).

        ``cpu`` fits the three stages on the shared CMU pool into ≤ 45 min on a 2-core CPU
        (docs/training.md); ``paper`` is for GPUs: longer runs and bigger batches. The
        preset's number format is resolved here, for the ``device`` type that trains
        (``"cpu"``, ``"cuda"``), so the run config records what ran: the ``cpu`` shape net
        trains 10000 steps in bf16 on a CPU with native bf16 (:func:`native_bf16`), 5000 in
        fp32 on one without (the same 20 minutes on the 2-core machine), and its 10000 steps in
        fp32 on a GPU (not every GPU has bf16). An explicit ``precision`` override sets the
        format, not the steps: bf16 asked for on a CPU without native bf16 trains the 5000
        steps of its fp32 fallback, in (emulated) bf16.

        Raises:
            ValueError: an unknown preset, stage, device type or field.
        """
        if preset not in PRESETS:
            raise ValueError(f"preset {preset!r}: want one of {', '.join(PRESETS)}")
        if stage not in STAGES:
            raise ValueError(f"stage {stage!r}: want one of {', '.join(STAGES)}")
        if device not in ("cpu", "cuda"):
            raise ValueError(f"device {device!r}: want the device type, cpu or cuda")
        base: dict[str, Any] = dict(_PRESET_VALUES[preset][stage])
        base["stage"] = stage
        if base.get("precision") == "bf16":
            if device != "cpu":
                base["precision"] = "fp32"
            elif not native_bf16():
                base.update(_WITHOUT_BF16[preset][stage])
        unknown = sorted(set(overrides) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ValueError(f"unknown TrainConfig fields {unknown}")
        base.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**base)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown TrainConfig fields {unknown}")
        values = dict(data)
        if "shape_augment" in values:  # a JSON list
            values["shape_augment"] = tuple(values["shape_augment"])
        return cls(**values)

    def differences(self, other: TrainConfig) -> dict[str, tuple[Any, Any]]:
        """Fields whose values differ: ``{name: (self's, other's)}``."""
        a, b = self.to_dict(), other.to_dict()
        return {k: (a[k], b[k]) for k in a if a[k] != b[k]}


# Step counts of the cpu preset are sized from the step times measured on the 2-core machine
# (docs/training.md, "Presets"); the paper preset is for one GPU.
_PRESET_VALUES: dict[str, dict[str, dict[str, Any]]] = {
    "cpu": {
        "shape": {"max_steps": 10000, "batch_size": 16, "lr": 3e-3, "warmup_steps": 100,
                  "val_every": 500, "val_max_frames": 512, "shape_augment": SHAPE_AUGMENTS,
                  "precision": "bf16"},
        "stage1": {"max_steps": 2000, "batch_size": 64, "lr": 1e-3, "warmup_steps": 100,
                   "val_every": 250, "val_max_frames": 1024},
        "stage2": {"max_steps": 1000, "batch_size": 32, "lr": 5e-4, "warmup_steps": 50,
                   "val_every": 250, "val_max_frames": 512},
    },
    "paper": {
        "shape": {"max_steps": 30000, "batch_size": 32, "lr": 1e-3, "warmup_steps": 500,
                  "val_every": 1000, "val_max_frames": 2048, "shape_augment": SHAPE_AUGMENTS},
        "stage1": {"max_steps": 60000, "batch_size": 256, "lr": 1e-3, "warmup_steps": 1000,
                   "val_every": 1000, "val_max_frames": 8192},
        "stage2": {"max_steps": 40000, "batch_size": 64, "lr": 5e-4, "warmup_steps": 1000,
                   "val_every": 1000, "val_max_frames": 4096},
    },
}  # fmt: skip

# What a preset's bf16 stage trains instead on a CPU without native bf16, where bf16 is
# emulated and slower than fp32: the steps that fit its time in fp32.
_WITHOUT_BF16: dict[str, dict[str, dict[str, Any]]] = {
    "cpu": {"shape": {"max_steps": 5000, "precision": "fp32"}},
}
