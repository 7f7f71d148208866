"""The stage-1 runs of the folds a stage 2 trains on (``egopose train stage2 --fold-run``).

Why. Stage 2 trained on the stage-1 run's outputs for the frames that run was trained on learns
to correct errors smaller than those it meets on unseen wearers (docs/training.md, "Stage 2 and
held-out error"). With ``n`` fold runs, each a stage 1 trained with one fold of the train side
left out (``egopose train stage1 --fold k/n``, :mod:`egopose.training.folds`), every training
frame gets its stage-1 keypoints, head pose and pose volume from the fold run that never saw it:
out-of-fold outputs, with the errors of unseen frames. Validation, evaluation and streaming use
the stage-1 run itself, trained on all of it.

Checks (a :class:`~egopose.runs.tensors.CheckpointError` or ``ValueError`` naming the run):
every fold run is a ``stage1`` run on the same dataset, with the same model config, validation
subjects and shape net as the stage-1 run; their folds are ``1/n .. n/n`` once each; and the
sequences each left out are the fold that stage 2 deals itself from its training pool (so both
dealt the same folds from the same pool). The stage-1 run itself must not be a fold run.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from egopose.runs.config import CONFIG_NAME, RunConfig, UpstreamRun
from egopose.runs.networks import load_stage1
from egopose.runs.tensors import CheckpointError
from egopose.training.data import TrainingData
from egopose.training.folds import deal_folds

__all__ = ["FoldRuns", "load_fold_runs"]


@dataclass(frozen=True, eq=False)
class FoldRuns:
    """The fold runs' frozen stage-1 networks and the fold of every training-pool frame.

    Attributes:
        nets: stage 1 of fold ``k + 1`` at index ``k``.
        refs: how the stage-2 run records them (path, weights' sha256), in fold order.
        frame_fold: ``(len(pool),)`` int, the 0-based fold of each training-pool frame.
    """

    nets: tuple[torch.nn.Module, ...]
    refs: tuple[UpstreamRun, ...]
    frame_fold: np.ndarray

    def groups(self, indices: np.ndarray) -> list[tuple[torch.nn.Module, np.ndarray]]:
        """``(network, positions)`` for the pool frames ``indices``: each fold's network and the
        positions in ``indices`` of the frames it left out."""
        fold = self.frame_fold[np.asarray(indices, dtype=np.int64)]
        return [
            (net, np.flatnonzero(fold == k)) for k, net in enumerate(self.nets) if (fold == k).any()
        ]


def load_fold_runs(runs: Sequence[Path], stage1: RunConfig, data: TrainingData) -> FoldRuns:
    """Load and check the fold runs of ``stage1`` (its config) for stage 2's training ``data``."""
    main = stage1.require_dataset()
    if main.fold is not None:
        raise ValueError(
            f"the stage-1 run is itself the run of fold {main.fold[0]}/{main.fold[1]}; stage 2's "
            "stage-1 run is the one trained on the whole train side (--fold-run names the folds)"
        )
    shape = stage1.upstream_run("shape")
    by_fold: dict[int, tuple[Path, torch.nn.Module, RunConfig]] = {}
    seen: list[tuple[int, int]] = []
    for run in runs:
        where = Path(run) / CONFIG_NAME
        net, config = load_stage1(Path(run))
        theirs = config.require_dataset()
        if theirs.fold is None:
            raise ValueError(
                f"{where}: not a fold run (train it with egopose train stage1 --fold K/N)"
            )
        k, n = theirs.fold
        problems = []
        if theirs.manifest_hash != main.manifest_hash:
            problems.append("another dataset")
        if config.model_config != stage1.model_config:
            problems.append("another model config than the stage-1 run")
        if tuple(theirs.val_subjects) != tuple(data.info.val_subjects):
            problems.append(f"validation subjects {list(theirs.val_subjects)}, where stage 2 "
                            f"holds out {list(data.info.val_subjects)}")  # fmt: skip
        their_shape = config.upstream_run("shape")
        if (their_shape is None) != (shape is None) or (
            their_shape and shape and their_shape.sha256 != shape.sha256
        ):
            problems.append("another shape net than the stage-1 run")
        if seen and n != seen[0][1]:
            problems.append(f"folds of {n}, where {by_fold[seen[0][0]][0]} is of {seen[0][1]}")
        elif k in by_fold:
            problems.append(f"fold {k}/{n} twice (also {by_fold[k][0]})")
        if problems:
            raise CheckpointError(f"{where}: fold run {k}/{n}: {'; '.join(problems)}")
        by_fold[k] = (Path(run), net, config)
        seen.append((k, n))
    n = max((n for _, n in seen), default=0)
    if sorted(seen) != [(k, n) for k in range(1, n + 1)]:
        found = ", ".join(f"{k}/{n}" for k, n in sorted(seen)) or "none"
        raise ValueError(f"--fold-run: want the runs of folds 1/n .. n/n once each, got {found}")
    pool = data.train
    frames = np.bincount(pool.sequence_of_frame, minlength=len(pool.sequence_ids)).tolist()
    dealt = deal_folds(dict(zip(pool.sequence_ids, frames, strict=True)), pool.sequence_ids, n)
    for k, (run, _, config) in by_fold.items():
        mine = sorted(i for i, f in dealt.items() if f == k)
        left_out = list(config.require_dataset().fold_sequences)
        if left_out != mine:
            raise CheckpointError(
                f"{Path(run) / CONFIG_NAME}: fold {k}/{n} left out {left_out[:3]} "
                f"({len(left_out)} sequences), but stage 2 deals {mine[:3]} ({len(mine)}) into "
                f"fold {k} of its training pool: another --sources or --split-method view"
            )
    seq_fold = np.array([dealt[i] - 1 for i in pool.sequence_ids], dtype=np.int64)
    order = sorted(by_fold)
    return FoldRuns(
        nets=tuple(by_fold[k][1] for k in order),
        # load_stage1 verified each run's weights against its config: record that sha256
        refs=tuple(
            UpstreamRun("stage1", by_fold[k][0].resolve(), str(by_fold[k][2].weights_sha256))
            for k in order
        ),
        frame_fold=seq_fold[pool.sequence_of_frame],
    )
