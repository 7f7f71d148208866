"""``egopose show mhi`` end to end on a tiny hand-written Mixamo-style BVH."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread
from typer.testing import CliRunner

from egopose.cli import app

FPS = 30
N_FRAMES = 60

# (name, parent, offset in cm): a Mixamo-named rig, Y up, facing +Z, arms hanging down.
_JOINTS = [
    ("Hips", None, (0, 0, 0)),
    ("Spine", "Hips", (0, 10, 0)),
    ("Spine1", "Spine", (0, 12, 0)),
    ("Spine2", "Spine1", (0, 12, 0)),
    ("Neck", "Spine2", (0, 16, 0)),
    ("Head", "Neck", (0, 10, 2)),
    ("HeadTop_End", "Head", (0, 17, 1)),
]
for _side, _s in (("Left", 1), ("Right", -1)):
    _JOINTS += [
        (f"{_side}Shoulder", "Spine2", (6 * _s, 10, 0)),
        (f"{_side}Arm", f"{_side}Shoulder", (12 * _s, 0, 0)),
        (f"{_side}ForeArm", f"{_side}Arm", (0, -28, 0)),
        (f"{_side}Hand", f"{_side}ForeArm", (0, -26, 0)),
        (f"{_side}HandMiddle4", f"{_side}Hand", (0, -8, 0)),
        (f"{_side}UpLeg", "Hips", (9 * _s, -5, 0)),
        (f"{_side}Leg", f"{_side}UpLeg", (0, -42, 0)),
        (f"{_side}Foot", f"{_side}Leg", (0, -42, 0)),
        (f"{_side}ToeBase", f"{_side}Foot", (0, -5, 12)),
        (f"{_side}Toe_End", f"{_side}ToeBase", (0, 0, 5)),
    ]


def _channels(name: str, t: float) -> list[float]:
    """Per-joint channel values at time t: a walk along +Z with swinging legs and a nodding head."""
    phase = 2 * math.pi * t / 1.1
    if name == "Hips":
        return [0.0, 95.0 + 2.0 * math.cos(2 * phase), 120.0 * t, 0.0, 0.0, 8.0 * t]
    swing = {"LeftUpLeg": 25.0, "RightUpLeg": -25.0, "LeftArm": -15.0, "RightArm": 15.0}
    if name in swing:
        return [0.0, swing[name] * math.sin(phase), 0.0]
    if name == "Head":
        return [0.0, 12.0 * math.sin(2 * math.pi * t / 1.5), 20.0 * math.sin(2 * math.pi * t / 2)]
    return [0.0, 0.0, 0.0]


def tiny_bvh_text() -> str:
    children: dict[str | None, list[str]] = {}
    offsets = {}
    for name, parent, off in _JOINTS:
        children.setdefault(parent, []).append(name)
        offsets[name] = off
    lines: list[str] = ["HIERARCHY"]
    order: list[str] = []

    def emit(name: str, depth: int) -> None:
        pad = "  " * depth
        kind = "ROOT" if depth == 0 else "JOINT"
        lines.append(f"{pad}{kind} {name}")
        lines.append(pad + "{")
        lines.append(f"{pad}  OFFSET " + " ".join(f"{v:.4f}" for v in offsets[name]))
        rot = "Zrotation Xrotation Yrotation"
        if depth == 0:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition {rot}")
        else:
            lines.append(f"{pad}  CHANNELS 3 {rot}")
        order.append(name)
        kids = children.get(name, [])
        for kid in kids:
            emit(kid, depth + 1)
        if not kids:
            lines.extend(
                [f"{pad}  End Site", pad + "  {", f"{pad}    OFFSET 0.0 2.0 0.0", pad + "  }"]
            )
        lines.append(pad + "}")

    emit("Hips", 0)
    lines += ["MOTION", f"Frames: {N_FRAMES}", f"Frame Time: {1 / FPS:.7f}"]
    for k in range(N_FRAMES):
        t = k / FPS
        lines.append(" ".join(f"{v:.5f}" for name in order for v in _channels(name, t)))
    return "\n".join(lines) + "\n"


@pytest.fixture
def tiny_bvh(tmp_path: Path) -> Path:
    path = tmp_path / "tiny_walk.bvh"
    path.write_text(tiny_bvh_text())
    return path


def _loader_ready() -> bool:
    try:
        from egopose.skeleton.body import load_body_poses  # noqa: F401
    except ImportError:
        return False
    return True


def test_show_mhi_writes_a_readable_png(tiny_bvh: Path, tmp_path: Path) -> None:
    if not _loader_ready():
        pytest.skip("egopose.skeleton.body.load_body_poses is not available yet")
    out = tmp_path / "figs" / "mhi.png"
    args = [
        "show",
        "mhi",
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
    if not _loader_ready():
        pytest.skip("egopose.skeleton.body.load_body_poses is not available yet")
    out = tmp_path / "x.png"
    result = CliRunner().invoke(
        app, ["show", "mhi", str(tiny_bvh), "--out", str(out), "--start-s", "9"]
    )
    assert result.exit_code == 2
    assert "--start-s" in result.output
    assert not out.exists()


def test_show_mhi_missing_file(tmp_path: Path) -> None:
    out = tmp_path / "x.png"
    result = CliRunner().invoke(app, ["show", "mhi", str(tmp_path / "nope.bvh"), "--out", str(out)])
    assert result.exit_code == 2
    assert "no such file" in result.output
    assert not out.exists()


def test_show_mhi_bad_procedural_seed(tmp_path: Path) -> None:
    result = CliRunner().invoke(
        app, ["show", "mhi", "procedural:abc", "--out", str(tmp_path / "x.png")]
    )
    assert result.exit_code == 2
    assert "procedural:SEED" in result.output


def test_show_mhi_procedural(tmp_path: Path) -> None:
    motion = pytest.importorskip("egopose.motion")
    if not hasattr(motion, "generate_sequence"):
        pytest.skip("egopose.motion.generate_sequence is not available yet")
    out = tmp_path / "proc.png"
    result = CliRunner().invoke(
        app, ["show", "mhi", "procedural:3", "--out", str(out), "--window-s", "2"]
    )
    assert result.exit_code == 0, result.output
    image = imread(out)
    assert image.shape[:2] == (700, 1400)
    assert image[..., :3].std() > 0.05


def test_tiny_bvh_round_trips_through_the_reader(tiny_bvh: Path) -> None:
    bvh = pytest.importorskip("egopose.skeleton.bvh")
    motion = bvh.load_bvh(tiny_bvh)
    assert motion.num_frames == N_FRAMES
    assert motion.fps == pytest.approx(FPS)
    _, ps = motion.forward_kinematics()
    hips = ps[:, motion.skeleton.index("Hips")]
    # walking at 1.2 m/s along +z in metres
    np.testing.assert_allclose(np.diff(hips[:, 2]) * FPS, 1.2, atol=1e-3)
