"""Command-line options shared by several commands (one definition, one help text)."""

from __future__ import annotations

from typing import Annotated

import typer

__all__ = [
    "SplitMethod",
    "Sources",
    "TimestampRegex",
    "TimestampUnit",
    "TrainOnly",
    "UpAxis",
    "dataset_view",
]

UpAxis = Annotated[
    str | None,
    typer.Option("--up-axis", help="tum/colmap/euroc: the file's up axis (y or z) if known."),
]
TimestampUnit = Annotated[
    str | None,
    typer.Option("--timestamp-unit", help="tum/colmap: unit of the timestamps (s, ms, us, ns)."),
]
TimestampRegex = Annotated[
    str | None,
    typer.Option("--timestamp-regex", help="colmap: regex whose group 1 is the time in NAME."),
]
SplitMethod = Annotated[
    str | None,
    typer.Option("--split-method", help="Remake the dataset's split: paper or by-subject."),
]
TrainOnly = Annotated[
    list[str] | None,
    typer.Option("--train-only", help="Source (e.g. bandai_namco_1) kept on the train side only."),
]
Sources = Annotated[
    list[str] | None,
    typer.Option("--sources", help="Only the sequences of these sources (e.g. cmu_mocap)."),
]


def dataset_view(
    split_method: str | None, train_only: list[str] | None, sources: list[str] | None
) -> dict[str, object]:
    """The ``SyntheticDataset`` view keywords of ``--split-method/--train-only/--sources``."""
    return {
        "split_method": split_method,
        "train_only": list(train_only) if train_only else None,
        "sources": list(sources) if sources else None,
    }
