"""Rigs without toe joints: the toe from the foot's End Site (a "Daz-friendly" CMU BVH the test
writes, daz_friendly_bvh.py), or the documented fallback ahead of the foot; ``bvh inspect`` says
what was derived."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

sys.path.insert(0, str(Path(__file__).parent))

from daz_friendly_bvh import FOOT_END_CM, daz_friendly_joints, write_bvh  # noqa: E402

from egopose.cli import app  # noqa: E402
from egopose.motion.bvh_loading import load_body_poses  # noqa: E402
from egopose.skeleton.body import body_poses  # noqa: E402
from egopose.skeleton.builtin_rigs import builtin_rig  # noqa: E402
from egopose.skeleton.derived_keypoints import TOE_DROP_RATIO, TOE_FORWARD_RATIO  # noqa: E402
from egopose.skeleton.keypoints import KEYPOINTS  # noqa: E402
from egopose.skeleton.rig_detection import detect_rig, resolve_rig  # noqa: E402
from egopose.skeleton.rig_mapping import RigMapping, RigMappingError  # noqa: E402
from egopose.skeleton.types import Motion, Skeleton  # noqa: E402

K = {k: i for i, k in enumerate(KEYPOINTS)}


def _pitch(frames: int) -> np.ndarray:
    """Foot pitch per frame, degrees: alternating ±20° (ZXY channel values)."""
    out = np.zeros((frames, 3))
    out[:, 1] = np.where(np.arange(frames) % 2 == 0, 20.0, -20.0)
    return out


def test_daz_friendly_bvh_maps_with_toes_at_the_foot_end_sites(tmp_path: Path) -> None:
    joints = daz_friendly_joints()
    assert len(joints) == 43
    path = write_bvh(tmp_path / "daz_friendly.bvh", joints, {"lFoot": _pitch(12)}, 12)
    poses = load_body_poses(path, target_fps=30.0)
    assert poses.meta["rig"] == "daz"
    assert poses.meta["keypoint_joints"]["left_toe"] == "lFoot_End"
    assert poses.meta["keypoint_joints"]["right_toe"] == "rFoot_End"
    derived = poses.meta["derived_keypoints"]
    assert {k: v["method"] for k, v in derived.items()} == {
        "left_toe": "end_site",
        "right_toe": "end_site",
    }
    assert derived["left_toe"]["foot"] == "lFoot"
    # The toe is the End Site: 0.06 m below, 0.12 m ahead of the ankle (cm file, scaled to
    # 1.70 m), turned by the foot's pitch; the right foot does not turn.
    scale = poses.meta["units_to_m"] * poses.meta["height_scale"]
    rest = np.asarray(FOOT_END_CM) * scale
    np.testing.assert_allclose(derived["left_toe"]["offset_local_m"], rest, atol=1e-6)
    kp = poses.keypoints_world_m
    theta = np.where(np.arange(12) % 2 == 0, 20.0, -20.0)
    expected = Rotation.from_euler("x", theta[:, None], degrees=True).apply(rest)
    np.testing.assert_allclose(kp[:, K["left_toe"]] - kp[:, K["left_ankle"]], expected, atol=1e-9)
    np.testing.assert_allclose(
        kp[:, K["right_toe"]] - kp[:, K["right_ankle"]], np.tile(rest, (12, 1)), atol=1e-9
    )
    assert abs(expected[0, 1]) > 0.01 and abs(expected[0, 1] - expected[1, 1]) > 0.04


def test_bvh_inspect_says_which_keypoints_were_derived(tmp_path: Path) -> None:
    path = write_bvh(tmp_path / "daz_friendly.bvh", daz_friendly_joints(), {}, 6)
    runner = CliRunner()
    result = runner.invoke(app, ["bvh", "inspect", str(path), "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["rig"] == "daz" and report["keypoints"]["left_toe"] == "lFoot_End"
    assert report["derived_keypoints"]["right_toe"]["method"] == "end_site"
    assert report["derived_keypoints"]["right_toe"]["joint"] == "rFoot_End"
    text = runner.invoke(app, ["bvh", "inspect", str(path)]).output
    assert "left_toe        lFoot_End (derived: the End Site of the foot joint lFoot" in text
    assert "left_ankle      lFoot\n" in text


def _toeless(end_site_m: float | None) -> Skeleton:
    """A daz-named T-pose (m) whose feet have no toe joint and, unless ``end_site_m`` is given
    (an End Site of that length ahead of the foot), no End Site."""
    rows: list[tuple[str, str | None, tuple[float, float, float]]] = [
        ("hip", None, (0, 0, 0)),
        ("abdomen", "hip", (0, 0.1, 0)),
        ("chest", "abdomen", (0, 0.15, 0)),
        ("neck", "chest", (0, 0.15, 0)),
        ("head", "neck", (0, 0.1, 0)),
    ]
    for s, x in (("l", 1.0), ("r", -1.0)):
        rows += [
            (f"{s}Collar", "chest", (0.05 * x, 0.1, 0)),
            (f"{s}Shldr", f"{s}Collar", (0.12 * x, 0, 0)),
            (f"{s}ForeArm", f"{s}Shldr", (0.28 * x, 0, 0)),
            (f"{s}Hand", f"{s}ForeArm", (0.25 * x, 0, 0)),
            (f"{s}Thigh", "hip", (0.1 * x, -0.1, 0)),
            (f"{s}Shin", f"{s}Thigh", (0, -0.4, 0)),
            (f"{s}Foot", f"{s}Shin", (0, -0.4, 0)),
        ]
        if end_site_m is not None:
            rows.append((f"{s}Foot_End", f"{s}Foot", (0, 0, end_site_m)))
    index = {r[0]: i for i, r in enumerate(rows)}
    parents = tuple(-1 if r[1] is None else index[r[1]] for r in rows)
    return Skeleton(tuple(r[0] for r in rows), parents, np.array([r[2] for r in rows], float))


@pytest.mark.parametrize("end_site_m", [None, 0.0])
def test_toe_without_end_site_is_ahead_of_the_foot(end_site_m: float | None) -> None:
    sk = _toeless(end_site_m)  # no End Site, or a zero-length one (as Bandai's)
    rig = detect_rig(sk)
    assert rig.name == "daz"
    assert dict(rig.derived_keypoints) == {"left_toe": "foot_forward", "right_toe": "foot_forward"}
    assert rig.keypoints["left_toe"] == "lFoot_DerivedToe"
    n = 20
    R = np.broadcast_to(np.eye(3), (n, sk.num_joints, 3, 3)).copy()
    theta = np.where(np.arange(n) % 2 == 0, 20.0, -20.0)
    R[:, sk.index("lFoot")] = Rotation.from_euler("x", theta[:, None], degrees=True).as_matrix()
    t = np.broadcast_to(sk.offsets_m, (n, sk.num_joints, 3)).copy()
    t[:, 0] = np.stack([np.zeros(n), np.full(n, 0.96), 0.04 * np.arange(n)], axis=1)
    poses = body_poses(Motion(sk, R, t, 30.0, "synthetic"))
    kp = poses.keypoints_world_m
    shin = float(np.linalg.norm(kp[0, K["left_knee"]] - kp[0, K["left_ankle"]]))
    # Ahead (+z, the body's forward) and down the shin (-y) by the documented fractions of the
    # shin, fixed in the foot's frame: it turns with the foot's ±20° pitch.
    rest = shin * np.array([0.0, -TOE_DROP_RATIO, TOE_FORWARD_RATIO])
    expected = Rotation.from_euler("x", theta[:, None], degrees=True).apply(rest)
    np.testing.assert_allclose(kp[:, K["left_toe"]] - kp[:, K["left_ankle"]], expected, atol=1e-9)
    np.testing.assert_allclose(
        kp[:, K["right_toe"]] - kp[:, K["right_ankle"]], np.tile(rest, (n, 1)), atol=1e-9
    )
    derived = poses.meta["derived_keypoints"]["left_toe"]
    assert derived["method"] == "foot_forward" and "0.28 shin lengths ahead" in derived["how"]
    np.testing.assert_allclose(derived["offset_local_m"], rest, atol=1e-6)
    assert "lFoot_DerivedToe" in poses.joint_names


def test_pattern_rig_and_user_mapping_derive_toes_too() -> None:
    sk = _toeless(0.1)
    names = {"lFoot": "LeftAnkle", "rFoot": "RightAnkle", "lFoot_End": "LeftAnkle_End"}
    names |= {"rFoot_End": "RightAnkle_End", "head": "Head", "neck": "Neck", "chest": "Chest"}
    renamed = Skeleton(tuple(names.get(n, n) for n in sk.names), sk.parents, sk.offsets_m)
    rig = detect_rig(renamed)
    assert rig.name == "pattern" and rig.keypoints["left_toe"] == "LeftAnkle_End"
    assert rig.derived_keypoints["right_toe"] == "end_site"
    mine = RigMapping.from_dict(builtin_rig("daz").to_dict() | {"name": "mine"})
    fitted = resolve_rig(sk, mine)
    assert fitted.name == "mine" and fitted.keypoints["right_toe"] == "rFoot_End"
    assert RigMapping.from_dict(fitted.to_dict()) == fitted  # JSON round trip keeps them


def test_derived_keypoints_are_validated() -> None:
    data = builtin_rig("daz").to_dict()
    with pytest.raises(RigMappingError, match="'left_knee' cannot be derived"):
        RigMapping.from_dict(data | {"derived_keypoints": {"left_knee": "end_site"}})
    with pytest.raises(RigMappingError, match="derived_keypoints.left_toe must be one of"):
        RigMapping.from_dict(data | {"derived_keypoints": {"left_toe": "guess"}})
    with pytest.raises(RigMappingError, match="keypoints.left_toe must be 'lFoot_DerivedToe'"):
        RigMapping.from_dict(data | {"derived_keypoints": {"left_toe": "foot_forward"}})
    with pytest.raises(RigMappingError, match="mapping: field 'derived_keypoints' must be"):
        RigMapping.from_dict(data | {"derived_keypoints": ["left_toe"]})
