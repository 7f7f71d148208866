"""Train/test splits of a synthetic dataset, fixed at discovery time (so every shard agrees).

Design. Two methods, both deterministic functions of the sequence list and a seed. Sequences
come in *groups* (the phase and speed variants of one source, :mod:`egopose.synthesis.sources`);
a group never straddles the split, or the test side would hold a resampling of a training clip.

* ``paper``: the paper splits its 240 sequences into 180 train and 60 test, i.e. 3:1, at random.
  We shuffle the group ids (sorted first, so the input order does not matter) with
  ``default_rng(seed)`` and put ``round(n / 4)`` of the ``n`` groups into test, with all their
  variants. Without variants every group is one sequence, so this is the paper's rule, and
  adding or removing variants never moves a source to the other side.
* ``by-subject``: subjects are disjoint between train and test. Subjects are grouped and a set of
  test subjects is chosen whose frame total is as near as possible to a quarter of all frames:
  exhaustively for up to :data:`EXHAUSTIVE_MAX_SUBJECTS` subjects (ties broken by the seeded
  subject order), otherwise a seeded greedy fill followed by single-swap improvement. Both sides
  get at least one subject when there are two or more. The test subjects may instead be named
  (``test_subjects``, ``--test-subjects``): the test side is then exactly their sequences, e.g.
  the CMU subjects a CMU-only ``by-subject`` split chose plus one actor of another studio held
  out of every training pool (benchmarks/pool_ablation.py).

The variants of a group share its subject, so ``by-subject`` keeps groups together as it is
(a group spanning two subjects is an error). Frames are the discovery estimates (header frame
counts at the target rate, variants included), so the split never depends on which sequences
happen to render.

Train-only sequences (``train_only``, e.g. a second studio's clips used as extra training data
only) go to the train side whatever the method, and the split is made over the others: the test
side of a pool with extra data is then exactly the test side of the pool without it.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["EXHAUSTIVE_MAX_SUBJECTS", "SPLIT_METHODS", "TEST_FRACTION", "Split", "make_split"]

SPLIT_METHODS = ("paper", "by-subject")
TEST_FRACTION = 0.25
"""60 of 240 sequences in the paper (180 train / 60 test)."""
EXHAUSTIVE_MAX_SUBJECTS = 16


@dataclass(frozen=True)
class Split:
    """Sequence ids per side. ``frames`` holds the frame totals the split was balanced on."""

    method: str
    seed: int
    train: tuple[str, ...]
    test: tuple[str, ...]
    frames: dict[str, int] = field(default_factory=dict)
    train_only: tuple[str, ...] = ()
    test_subjects: tuple[str, ...] = ()
    """The named test subjects of a ``by-subject`` split (empty: chosen by frames)."""

    def side_of(self, seq_id: str) -> str:
        if seq_id in self.train:
            return "train"
        if seq_id in self.test:
            return "test"
        raise KeyError(f"sequence {seq_id!r} is in neither side of the {self.method} split")

    def to_dict(self) -> dict:
        return {
            "method": self.method,
            "seed": self.seed,
            "train": list(self.train),
            "test": list(self.test),
            "frames": dict(self.frames),
            **({"train_only": list(self.train_only)} if self.train_only else {}),
            **({"test_subjects": list(self.test_subjects)} if self.test_subjects else {}),
        }

    @classmethod
    def from_dict(cls, data: Mapping) -> Split:
        return cls(
            method=str(data["method"]),
            seed=int(data["seed"]),
            train=tuple(data["train"]),
            test=tuple(data["test"]),
            frames={k: int(v) for k, v in dict(data.get("frames", {})).items()},
            train_only=tuple(data.get("train_only", ())),
            test_subjects=tuple(data.get("test_subjects", ())),
        )


def _paper(ids: Sequence[str], groups: Mapping[str, str], seed: int) -> tuple[list[str], list[str]]:
    names = sorted({groups[i] for i in ids})
    perm = np.random.default_rng(seed).permutation(len(names))
    n_test = int(round(len(names) * TEST_FRACTION))
    test = {names[i] for i in perm[:n_test]}
    order = sorted(ids)
    return [i for i in order if groups[i] not in test], [i for i in order if groups[i] in test]


def _choose_test_subjects(totals: np.ndarray, target: float, rng: np.random.Generator) -> set[int]:
    """Indices of subjects whose total is nearest ``target`` (at least one out, one in)."""
    S = len(totals)
    order = rng.permutation(S)  # ties go to the first set found in this seeded order
    if S <= EXHAUSTIVE_MAX_SUBJECTS:
        best: tuple[float, int] | None = None
        best_set: set[int] = set()
        for r in range(1, S):
            for combo in itertools.combinations(order.tolist(), r):
                err = abs(float(totals[list(combo)].sum()) - target)
                key = (err, r)
                if best is None or key < best:
                    best, best_set = key, set(combo)
        return best_set
    chosen: set[int] = set()
    total = 0.0
    for s in order.tolist():
        if abs(total + totals[s] - target) < abs(total - target) and len(chosen) < S - 1:
            chosen.add(s)
            total += float(totals[s])
    if not chosen:
        s = int(order[np.argmin(np.abs(totals[order] - target))])
        chosen, total = {s}, float(totals[s])
    improved = True
    while improved:
        improved = False
        for a in sorted(chosen):
            for b in order.tolist():
                if b in chosen:
                    continue
                new = total - totals[a] + totals[b]
                if abs(new - target) < abs(total - target) - 1e-9:
                    chosen.remove(a)
                    chosen.add(b)
                    total = float(new)
                    improved = True
                    break
            if improved:
                break
    return chosen


def _by_subject(
    ids: Sequence[str],
    subjects: Mapping[str, str],
    frames: Mapping[str, int],
    seed: int,
    named: Sequence[str] = (),
) -> tuple[list[str], list[str]]:
    names = sorted({subjects[i] for i in ids})
    if len(names) < 2:
        raise ValueError(f"--split by-subject needs at least two subjects, found {names or 'none'}")
    if named:
        unknown = sorted(set(named) - set(names))
        if unknown:
            raise ValueError(
                f"--test-subjects {unknown[0]!r} is not a subject of the split (train-only "
                f"sources excluded); its subjects are {', '.join(names)}"
            )
        if set(named) >= set(names):
            raise ValueError(f"--test-subjects {sorted(set(named))} leaves no training subject")
        test_subjects = set(named)
    else:
        totals = np.array([sum(frames[i] for i in ids if subjects[i] == s) for s in names], float)
        test_idx = _choose_test_subjects(
            totals, TEST_FRACTION * totals.sum(), np.random.default_rng(seed)
        )
        test_subjects = {names[k] for k in test_idx}
    order = sorted(ids)
    return (
        [i for i in order if subjects[i] not in test_subjects],
        [i for i in order if subjects[i] in test_subjects],
    )


def make_split(
    method: str,
    ids: Sequence[str],
    *,
    subjects: Mapping[str, str],
    frames: Mapping[str, int],
    seed: int,
    groups: Mapping[str, str] | None = None,
    train_only: Sequence[str] = (),
    test_subjects: Sequence[str] = (),
) -> Split:
    """Split sequence ``ids`` into train and test, keeping each group on one side.

    Args:
        method: ``"paper"`` (random groups, 3:1) or ``"by-subject"`` (disjoint subjects, 3:1
            by frames as near as possible).
        ids: the sequence ids.
        subjects: subject of every id.
        frames: frame count of every id.
        seed: the split's seed.
        groups: group of every id (the source a variant comes from); ``None`` or a missing id
            makes the id its own group.
        train_only: ids that always go to the train side; the split is made over the rest
            (ids not in ``ids`` are ignored). When every id is train-only the test side is
            empty: a dataset of extra training data, read beside another (``--data A --data B``).
        test_subjects: (``by-subject`` only) the subjects whose sequences make the test side,
            instead of the frame-balanced choice; recorded in the split.

    Raises:
        ValueError: an unknown method, repeated ids, (``by-subject``) a group whose sequences
            have different subjects, or ``test_subjects`` with another method, naming a subject
            that is not among the non-train-only ids, or naming all of them.

    Example:
        >>> s = make_split("paper", [f"s{i}" for i in range(8)], subjects={}, frames={}, seed=0)
        >>> len(s.train), len(s.test)
        (6, 2)
    """
    if method not in SPLIT_METHODS:
        raise ValueError(f"split method {method!r} is not one of {', '.join(SPLIT_METHODS)}")
    if len(set(ids)) != len(ids):
        raise ValueError("sequence ids are not unique")
    if test_subjects and method != "by-subject":
        raise ValueError(f"--test-subjects needs the by-subject split method, not {method!r}")
    extra = set(train_only) & set(ids)
    pinned = sorted(extra)
    ids = [i for i in ids if i not in extra]
    group_of = {i: (groups or {}).get(i, i) for i in ids}
    train: list[str]
    test: list[str]
    if not ids:  # all train-only
        train, test = [], []
    elif method == "paper":
        train, test = _paper(ids, group_of, seed)
    else:
        subject_of_group: dict[str, str] = {}
        for i in ids:
            known = subject_of_group.setdefault(group_of[i], subjects[i])
            if known != subjects[i]:
                raise ValueError(
                    f"group {group_of[i]!r} holds sequences of subjects {known!r} and "
                    f"{subjects[i]!r}"
                )
        train, test = _by_subject(ids, subjects, frames, seed, test_subjects)
    train = sorted([*train, *pinned])
    counted = {
        "train": int(sum(frames.get(i, 0) for i in train)),
        "test": int(sum(frames.get(i, 0) for i in test)),
    }
    named = tuple(sorted(set(test_subjects)))
    return Split(method, int(seed), tuple(train), tuple(test), counted, tuple(pinned), named)
