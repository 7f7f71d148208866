"""Runs trained by the CLI for a few steps (shape → stage 1 → stage 2), shared by the tests of
:mod:`egopose.runs`."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def runs(tiny_dataset: Path, tiny_trainer, tmp_path_factory: pytest.TempPathFactory) -> dict:
    root = tmp_path_factory.mktemp("tiny_runs")
    tiny_trainer(tiny_dataset, "shape", root / "shape")
    tiny_trainer(tiny_dataset, "stage1", root / "s1", "--shape-run", str(root / "shape"))
    tiny_trainer(tiny_dataset, "stage2", root / "s2", "--stage1-run", str(root / "s1"))
    # With the attitude input (beyond the paper): 16-row motion windows, the head snapped to it.
    shape = ("--shape-run", str(root / "shape"))
    attitude = ("--attitude", "head", "--attitude-snap")
    tiny_trainer(tiny_dataset, "stage1", root / "s1a", *shape, *attitude)
    tiny_trainer(tiny_dataset, "stage2", root / "s2a", "--stage1-run", str(root / "s1a"))
    return {
        "shape": root / "shape",
        "stage1": root / "s1",
        "stage2": root / "s2",
        "stage1_attitude": root / "s1a",
        "stage2_attitude": root / "s2a",
    }
