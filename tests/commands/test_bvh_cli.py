"""``egopose bvh inspect``: JSON report values, rig overrides, and one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from egopose.cli import app
from egopose.skeleton.builtin_rigs import builtin_rig

runner = CliRunner()

# A tiny Daz-named BVH (cm): standing T-pose facing +z, walking forward 1 cm per frame.
_DAZ_JOINTS = [
    ("hip", None, (0, 0, 0)),
    ("abdomen", "hip", (0, 10, 0)),
    ("chest", "abdomen", (0, 15, 0)),
    ("neck", "chest", (0, 15, 0)),
    ("head", "neck", (0, 10, 0)),
    ("lCollar", "chest", (5, 10, 0)),
    ("lShldr", "lCollar", (12, 0, 0)),
    ("lForeArm", "lShldr", (28, 0, 0)),
    ("lHand", "lForeArm", (25, 0, 0)),
    ("rCollar", "chest", (-5, 10, 0)),
    ("rShldr", "rCollar", (-12, 0, 0)),
    ("rForeArm", "rShldr", (-28, 0, 0)),
    ("rHand", "rForeArm", (-25, 0, 0)),
    ("lThigh", "hip", (10, -10, 0)),
    ("lShin", "lThigh", (0, -40, 0)),
    ("lFoot", "lShin", (0, -40, 0)),
    ("lToe", "lFoot", (0, -6, 12)),
    ("rThigh", "hip", (-10, -10, 0)),
    ("rShin", "rThigh", (0, -40, 0)),
    ("rFoot", "rShin", (0, -40, 0)),
    ("rToe", "rFoot", (0, -6, 12)),
]


def _write_bvh(path: Path, joints=_DAZ_JOINTS, frames: int = 12) -> Path:
    children: dict[str | None, list] = {}
    for j in joints:
        children.setdefault(j[1], []).append(j)
    lines = ["HIERARCHY"]

    def emit(joint, depth: int) -> None:
        name, parent, off = joint
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if parent is None else 'JOINT'} {name}")
        lines.append(pad + "{")
        lines.append(f"{pad}  OFFSET {off[0]} {off[1]} {off[2]}")
        chans = "6 Xposition Yposition Zposition" if parent is None else "3"
        lines.append(f"{pad}  CHANNELS {chans} Zrotation Xrotation Yrotation")
        kids = children.get(name, [])
        for kid in kids:
            emit(kid, depth + 1)
        if not kids:
            lines.extend([f"{pad}  End Site", pad + "  {", f"{pad}    OFFSET 0 0 5", pad + "  }"])
        lines.append(pad + "}")

    emit(children[None][0], 0)
    lines += ["MOTION", f"Frames: {frames}", "Frame Time: 0.0333333"]
    n_chan = 3 + 3 * len(joints)
    for k in range(frames):
        lines.append(" ".join(["0", "96", str(k)] + ["0"] * (n_chan - 3)))
    path.write_text("\n".join(lines) + "\n")
    return path


def _inspect(*args: str):
    return runner.invoke(app, ["bvh", "inspect", *args])


def test_help_lists_options() -> None:
    result = _inspect("--help")
    assert result.exit_code == 0
    for option in ("--json", "--rig", "--mapping", "--fps"):
        assert option in result.output


def test_json_report_for_a_synthetic_daz_file(tmp_path: Path) -> None:
    path = _write_bvh(tmp_path / "daz.bvh")
    result = _inspect(str(path), "--json")
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["rig"] == "daz"
    assert report["num_joints"] == len(_DAZ_JOINTS) + 5  # five End Sites
    assert report["frames"] == 12 and report["fps"] == 30.0
    assert report["duration_s"] == pytest.approx(0.4)
    assert report["keypoints"]["left_knee"] == "lShin"
    assert report["keypoints"]["right_shoulder"] == "rShldr"
    # straightened chain: legs 0.8 m + hip drop 0.1 m + spine 0.5 m, head top by the ratio
    assert report["original_height_m"] == pytest.approx(1.4 / (1 - 0.039 - 0.09), rel=1e-9)
    assert report["head_forward_local"] == [0.0, 0.0, 1.0]
    assert report["joints"][1] == {"name": "abdomen", "parent": "hip", "depth": 1}


def test_text_report_and_rig_override(tmp_path: Path) -> None:
    path = _write_bvh(tmp_path / "daz.bvh")
    result = _inspect(str(path), "--fps", "15")
    assert result.exit_code == 0, result.output
    assert "rig: daz" in result.output
    assert "left_knee       lShin" in result.output
    assert "6 at 15 fps" in result.output
    result = _inspect(str(path), "--rig", "cmu")
    assert result.exit_code == 1
    assert "unmapped keypoints" in result.output and "neck (Neck1)" in result.output
    assert "Traceback" not in result.output


def test_mapping_file_is_used(tmp_path: Path) -> None:
    path = _write_bvh(tmp_path / "daz.bvh")
    mapping = builtin_rig("daz").to_dict() | {"name": "mine"}
    mapping["keypoints"]["spine"] = "abdomen"
    (tmp_path / "m.json").write_text(json.dumps(mapping))
    result = _inspect(str(path), "--json", "--mapping", str(tmp_path / "m.json"))
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["rig"] == "mine" and report["keypoints"]["spine"] == "abdomen"
    (tmp_path / "m.json").write_text(json.dumps(mapping | {"head_joint": 7}))
    result = _inspect(str(path), "--mapping", str(tmp_path / "m.json"))
    assert result.exit_code == 1 and "head_joint must be a joint name" in result.output


def test_unmappable_rig_lists_missing_keypoints(tmp_path: Path) -> None:
    joints = [j for j in _DAZ_JOINTS if j[0] not in ("lShin", "rShin", "lFoot", "rFoot")]
    joints = [
        (n, {"lToe": "lThigh", "rToe": "rThigh"}.get(n, p) if p else p, o) for n, p, o in joints
    ]
    joints = [
        (n, "lThigh" if n == "lToe" else "rThigh" if n == "rToe" else p, o) for n, p, o in joints
    ]
    path = _write_bvh(tmp_path / "noknees.bvh", joints)
    result = _inspect(str(path))
    assert result.exit_code == 1
    assert (
        "could not map keypoints: left_knee, left_ankle, right_knee, right_ankle" in result.output
    )
    assert "Traceback" not in result.output


def test_malformed_file_is_one_line_with_file_and_line(tmp_path: Path) -> None:
    path = tmp_path / "bad.bvh"
    path.write_text("HIERARCHY\nROOT hip\n{\n  OFFSET 0 0 x\n}\n")
    result = _inspect(str(path))
    assert result.exit_code == 1
    assert f"{path}:4:" in result.output
    assert "Traceback" not in result.output
    result = _inspect(str(tmp_path / "missing.bvh"))
    assert result.exit_code == 2 and "missing.bvh: no such file" in result.output
