"""Motions shared by the procedural-motion tests (generated once per session)."""

from __future__ import annotations

import pytest

from egopose.motion import ACTIONS, ActionSpec, generate_script, generate_sequence
from egopose.skeleton.types import Motion


@pytest.fixture(scope="session")
def long_motions() -> list[Motion]:
    """Two 120 s sequences (two subjects): long enough for a full round of every action."""
    return [generate_sequence(seed, 120.0) for seed in (1, 2)]


@pytest.fixture(scope="session")
def per_action() -> dict[str, Motion]:
    """One motion per action, each a single segment performed by the seed-5 subject."""
    return {a: generate_script([ActionSpec(a)], seed=5) for a in ACTIONS}
