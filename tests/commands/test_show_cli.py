"""``egopose show mhi`` end to end on a tiny hand-written Mixamo-style BVH."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread
from typer.testing import CliRunner

from egopose.cli import app
from egopose.skeleton.bvh_reader import load_bvh

FPS = 30
N_FRAMES = 60

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "synthesis"))
from synth_fake_backend import tiny_bvh_text as _shared_tiny_bvh_text  # noqa: E402


def tiny_bvh_text() -> str:
    """The shared tiny walking Mixamo-named BVH (tests/synthesis/synth_fake_backend.py)."""
    return _shared_tiny_bvh_text(frames=N_FRAMES, fps=FPS)


@pytest.fixture
def tiny_bvh(tmp_path: Path) -> Path:
    path = tmp_path / "tiny_walk.bvh"
    path.write_text(tiny_bvh_text())
    return path


def test_show_mhi_writes_a_readable_png(tiny_bvh: Path, tmp_path: Path) -> None:
    out = tmp_path / "figs" / "mhi.png"
    args = [
        "show",
        "mhi",
        "--source",
        str(tiny_bvh),
        "--out",
        str(out),
        "--window-s",
        "1.5",
        "--snapshots",
        "6",
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "wrote" in result.output and "45 frames, 6 snapshots" in result.output
    image = imread(out)
    assert image.shape[:2] == (700, 1400)
    rgb = image[..., :3]
    assert rgb.std() > 0.05  # not blank
    # the diverging colormap is really used: strongly red and strongly blue pixels both appear
    red = (rgb[..., 0] > 0.6) & (rgb[..., 2] < 0.35)
    blue = (rgb[..., 2] > 0.5) & (rgb[..., 0] < 0.3)
    assert red.sum() > 500 and blue.sum() > 500
    assert not list(out.parent.glob(".*.tmp"))  # the temporary file was renamed away


def test_show_mhi_start_past_the_end(tiny_bvh: Path, tmp_path: Path) -> None:
    out = tmp_path / "x.png"
    result = CliRunner().invoke(
        app, ["show", "mhi", "--source", str(tiny_bvh), "--out", str(out), "--start-s", "9"]
    )
    assert result.exit_code == 2
    assert "--start-s" in result.output
    assert not out.exists()


def test_show_mhi_missing_file(tmp_path: Path) -> None:
    out = tmp_path / "x.png"
    result = CliRunner().invoke(
        app, ["show", "mhi", "--source", str(tmp_path / "nope.bvh"), "--out", str(out)]
    )
    assert result.exit_code == 2
    assert "no such file" in result.output
    assert not out.exists()


def test_show_mhi_procedural_takes_a_seed_not_a_count(tmp_path: Path) -> None:
    """``procedural:N`` is a count (synth); here the motion is ``procedural --seed S``."""
    result = CliRunner().invoke(
        app, ["show", "mhi", "--source", "procedural:3", "--out", str(tmp_path / "x.png")]
    )
    assert result.exit_code == 2
    assert "--source procedural:3: no such file" in result.output


def test_show_mhi_procedural(tmp_path: Path) -> None:
    out = tmp_path / "proc.png"
    result = CliRunner().invoke(
        app,
        [
            "show",
            "mhi",
            "--source",
            "procedural",
            "--seed",
            "3",
            "--out",
            str(out),
            "--window-s",
            "2",
        ],
    )
    assert result.exit_code == 0, result.output
    image = imread(out)
    assert image.shape[:2] == (700, 1400)
    assert image[..., :3].std() > 0.05


def test_tiny_bvh_round_trips_through_the_reader(tiny_bvh: Path) -> None:
    motion = load_bvh(tiny_bvh)
    assert motion.num_frames == N_FRAMES
    assert motion.fps == pytest.approx(FPS)
    _, ps = motion.forward_kinematics()
    hips = ps[:, motion.skeleton.index("Hips")]
    # walking at 1.2 m/s along +z in metres
    np.testing.assert_allclose(np.diff(hips[:, 2]) * FPS, 1.2, atol=1e-3)
