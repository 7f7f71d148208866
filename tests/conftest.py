"""Shared fixtures. The shared mocap is read in place from ``$EGOPOSE_DATA`` (default
``../shared/data`` next to the repository); tests that need it skip when it is absent."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


def shared_data_root() -> Path:
    return Path(os.environ.get("EGOPOSE_DATA", REPO_ROOT.parent / "shared" / "data"))


@pytest.fixture(scope="session")
def data_root() -> Path:
    root = shared_data_root()
    if not (root / "cmu_mocap").is_dir():
        pytest.skip(f"shared mocap not found at {root} (set EGOPOSE_DATA)")
    return root
