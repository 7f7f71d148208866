"""Command-line options shared by several commands: one name, one meaning, one help text.

docs/cli.md holds the whole vocabulary. Choices are ``Literal`` types, so the parser refuses an
unknown value (exit 2) and ``--help`` lists the choices; ranges and combinations are checked once,
by the configs the commands build (:func:`egopose.commands.errors.config_arguments`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal, TypedDict

import typer

__all__ = [
    "Backend",
    "CameraTiltDeg",
    "Data",
    "DatasetView",
    "Device",
    "SplitMethod",
    "SplitMethodChoice",
    "Sources",
    "TimestampRegex",
    "TimestampUnit",
    "TrainOnly",
    "TrajectoryFps",
    "UpAxis",
    "dataset_view",
]

SplitMethodChoice = Literal["paper", "by-subject"]
"""How a dataset's train/test split is made (:data:`egopose.synthesis.splits.SPLIT_METHODS`)."""

UpAxis = Annotated[
    Literal["y", "z"] | None,
    typer.Option("--up-axis", help="tum/colmap/euroc: the file's up axis if known."),
]
TimestampUnit = Annotated[
    Literal["s", "ms", "us", "ns"] | None,
    typer.Option("--timestamp-unit", help="tum/colmap: unit of the timestamps."),
]
TimestampRegex = Annotated[
    str | None,
    typer.Option("--timestamp-regex", help="colmap: regex whose group 1 is the time in NAME."),
]
TrajectoryFps = Annotated[
    float | None,
    typer.Option("--trajectory-fps", help="colmap: times from the image order at this rate."),
]
SplitMethod = Annotated[
    SplitMethodChoice | None,
    typer.Option("--split-method", help="Remake the dataset's split (default: as written)."),
]
TrainOnly = Annotated[
    list[str] | None,
    typer.Option("--train-only", help="Source (e.g. bandai_namco_1) kept on the train side only."),
]
Sources = Annotated[
    list[str] | None,
    typer.Option("--sources", help="Only the sequences of these sources (e.g. cmu_mocap)."),
]
CameraTiltDeg = Annotated[
    float | None,
    typer.Option(
        "--camera-tilt-deg",
        help="The camera looks this many degrees below the training camera (a pitch about its "
        "x axis; negative: above). Or give R_train_cam in the camera JSON.",
    ),
]
Backend = Literal["torch", "onnx"]
"""Where the networks run: PyTorch, or the ONNX graphs in onnxruntime."""
Device = Literal["cpu", "cuda"]
"""The torch device."""
Data = Annotated[
    list[Path],
    typer.Option("--data", help="Synthetic dataset folder (repeat for shard folders)."),
]


class DatasetView(TypedDict):
    """The ``SyntheticDataset`` view keywords (``split_method``, ``train_only``, ``sources``)."""

    split_method: str | None
    train_only: list[str] | None
    sources: list[str] | None


def dataset_view(
    split_method: str | None, train_only: list[str] | None, sources: list[str] | None
) -> DatasetView:
    """The ``SyntheticDataset`` view keywords of ``--split-method/--train-only/--sources``."""
    return DatasetView(
        split_method=split_method,
        train_only=list(train_only) if train_only else None,
        sources=list(sources) if sources else None,
    )
