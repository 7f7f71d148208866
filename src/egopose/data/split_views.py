"""Split views: the stored split of a dataset, or one remade at read time.

Design. A build fixes its split (:mod:`egopose.synthesis.splits`) and records it in the
manifest. A reader may look at the same sequences through another split: another method
(``"paper"`` or ``"by-subject"``, with the dataset's seed and frames balanced on the rendered
counts) or more sources pinned to the train side (:func:`resplit`). The dataset's own
train-only sequences stay on the train side, and a phase/speed variant stays with its source
(its ``group``); a ``by-subject`` split made with named test subjects (``--test-subjects``)
keeps them when it is remade ``by-subject``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from egopose.data.manifest import DatasetError
from egopose.synthesis.sources import ids_of_sources
from egopose.synthesis.splits import SPLIT_METHODS, Split, make_split

__all__ = ["resplit"]


def resplit(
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
        method = method or stored.method
        return make_split(
            method,
            [rec["id"] for rec in records],
            subjects={rec["id"]: rec["subject"] for rec in records},
            frames={rec["id"]: int(rec["frames"]) for rec in records},
            groups={rec["id"]: rec.get("group") or rec["id"] for rec in records},
            seed=stored.seed,
            train_only=sorted(pinned),
            test_subjects=stored.test_subjects if method == "by-subject" else (),
        )
    except ValueError as exc:
        raise DatasetError(f"cannot remake the split: {exc}") from None
