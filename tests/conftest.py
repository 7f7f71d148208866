"""Shared fixtures and the run-time type checks. The shared mocap is read in place from
``$EGOPOSE_DATA`` (default ``../shared/data`` next to the repository); tests that need it skip
when it is absent."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from jaxtyping import install_import_hook

# Under pytest-xdist (``make test`` runs ``-n auto``) every worker is one process per core: one
# intra-op thread each, for the tests and for the interpreters they start, or OpenMP barriers of
# threads that the other worker preempts make small ops many times slower (results do not depend
# on the thread count). Set before torch is first imported.
if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ["MKL_NUM_THREADS"] = "1"
    import torch

    torch.set_num_threads(1)

# Every egopose module the tests import is type-checked at run time: jaxtyping's shape and dtype
# annotations and every other annotation, by beartype. Installed before any egopose import.
# (Subprocesses the tests start run unchecked.)
_TYPE_CHECK_HOOK = install_import_hook("egopose", "beartype.beartype")

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session", autouse=True)
def _onnx_cache_per_session(tmp_path_factory: pytest.TempPathFactory):
    """The onnx backend caches its exports (egopose.runtime.onnx_export.onnx_cache_dir): in a
    folder of this test session, never the user's home."""
    old = os.environ.get("EGOPOSE_CACHE_DIR")
    os.environ["EGOPOSE_CACHE_DIR"] = str(tmp_path_factory.mktemp("egopose_cache"))
    yield
    if old is None:
        os.environ.pop("EGOPOSE_CACHE_DIR", None)
    else:
        os.environ["EGOPOSE_CACHE_DIR"] = old


def shared_data_root() -> Path:
    return Path(os.environ.get("EGOPOSE_DATA", REPO_ROOT.parent / "shared" / "data"))


@pytest.fixture(scope="session")
def data_root() -> Path:
    root = shared_data_root()
    if not (root / "cmu_mocap").is_dir():
        pytest.skip(f"shared mocap not found at {root} (set EGOPOSE_DATA)")
    return root


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny procedural synthetic dataset (4 subjects, 24 frames each, 64 px), built once per
    session and shared read-only by the training, baseline and evaluation tests."""
    from egopose.synthesis.config import SynthConfig
    from egopose.synthesis.dataset import build_dataset

    root = tmp_path_factory.mktemp("tiny_dataset") / "ds"
    build_dataset(
        ["procedural:4"],
        root,
        SynthConfig(image_size=64, max_frames_per_sequence=24, seed=1),
        progress=False,
    )
    return root


def train_tiny(ds: Path, stage: str, out: Path, *extra: str, steps: int = 2) -> None:
    """``egopose train STAGE`` for a few steps at tiny batch sizes (the CLI, in-process)."""
    from typer.testing import CliRunner

    from egopose.cli import app

    args = ["train", stage, "--data", str(ds), "--out", str(out), "--preset", "cpu"]
    args += ["--max-steps", str(steps), "--batch-size", "4", "--val-every", str(steps)]
    args += ["--val-max-frames", "4", "--no-progress", *extra]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output


@pytest.fixture(scope="session")
def tiny_trainer():
    """:func:`train_tiny`, for tests and module fixtures."""
    return train_tiny


@pytest.fixture(scope="module")
def one_torch_thread():
    """One intra-op thread for a module (``pytest.mark.usefixtures("one_torch_thread")``): on a
    shared 2-core machine, OpenMP barriers of 2 threads that another process preempts make small
    ops 100x slower (the numbers do not depend on it)."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
