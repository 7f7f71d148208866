"""Folds of a train side: the sequences a stage-1 run leaves out, so that stage 2 can train on
stage-1 outputs for frames the stage 1 that made them never saw (out of fold).

A **fold** is ``k`` of ``n`` (1-based: ``egopose train stage1 --fold 2/3``). The training
sequences of a train side (after the validation subjects are held out) are dealt into ``n``
folds of about equal frames, by sequence: each sequence in turn, the longest first, goes to the
fold with the fewest frames so far (ties to the lower fold). The order depends on the sequence
ids and frame counts only (ties between equal lengths broken by the SHA-256 of the id), never on
a training seed, so a stage-1 run and the stage 2 reading it deal the same folds. Folds are by
sequence, not by subject: the shared pool's largest source, Bandai Namco, is one subject with
most of the frames, so folds by subject could not be balanced.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

__all__ = ["Fold", "deal_folds", "parse_fold"]

_FOLD = re.compile(r"^\s*(\d+)\s*/\s*(\d+)\s*$")


@dataclass(frozen=True)
class Fold:
    """Fold ``k`` of ``n`` (1-based)."""

    k: int
    n: int

    def __post_init__(self) -> None:
        if not (isinstance(self.k, int) and isinstance(self.n, int) and 2 <= self.n):
            raise ValueError(f"a fold is k/n with n >= 2, got {self.k}/{self.n}")
        if not 1 <= self.k <= self.n:
            raise ValueError(f"fold {self.k}/{self.n}: k must be in 1..{self.n}")

    def __str__(self) -> str:
        return f"{self.k}/{self.n}"


def parse_fold(text: str) -> Fold:
    """``"2/3"`` as :class:`Fold` (raises ``ValueError`` naming the text otherwise)."""
    m = _FOLD.match(text)
    if m is None:
        raise ValueError(f"fold {text!r}: want K/N, e.g. 2/3")
    return Fold(int(m.group(1)), int(m.group(2)))


def deal_folds(frames: Mapping[str, int], ids: Sequence[str], n: int) -> dict[str, int]:
    """The fold (1..n) of each sequence in ``ids`` (``frames``: each one's frame count).

    Raises:
        ValueError: ``n < 2``, fewer sequences than folds, or an id without a frame count.
    """
    if n < 2:
        raise ValueError(f"folds: n must be >= 2, got {n}")
    missing = [i for i in ids if i not in frames]
    if missing:
        raise ValueError(f"folds: no frame count for sequences {missing[:3]}")
    if len(set(ids)) < n:
        raise ValueError(f"{n} folds need at least {n} training sequences, got {len(set(ids))}")

    def order(i: str) -> tuple[int, str]:
        return (-int(frames[i]), hashlib.sha256(i.encode()).hexdigest())

    load = [0] * n
    out: dict[str, int] = {}
    for i in sorted(set(ids), key=order):
        f = min(range(n), key=lambda j: (load[j], j))
        out[i] = f + 1
        load[f] += int(frames[i])
    return out
