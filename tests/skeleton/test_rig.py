"""Rig mapping, height normalisation and body poses: synthetic rigs with exact answers, and the
shared CMU / Bandai Namco mocap (head axes against the walking direction, heights, the floor)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from egopose.motion.bvh_loading import load_body_poses, load_motion
from egopose.skeleton.body import body_frames, body_poses
from egopose.skeleton.builtin_rigs import BUILTIN_RIGS, builtin_rig
from egopose.skeleton.bvh_header import read_bvh_header
from egopose.skeleton.height import ANKLE_HEIGHT_RATIO, HEAD_TOP_RATIO
from egopose.skeleton.keypoints import KEYPOINTS
from egopose.skeleton.rig_detection import detect_rig, estimate_head_axes, resolve_rig
from egopose.skeleton.rig_mapping import RigMapping, RigMappingError
from egopose.skeleton.types import Motion, Skeleton

LH, RH = KEYPOINTS.index("left_hip"), KEYPOINTS.index("right_hip")

# -- synthetic T-pose rigs: facing +z, +x the wearer's left, y up ------------------------------

LEG = (0.4, 0.4)  # thigh, shin
SPINE = (0.1, 0.15, 0.15, 0.1)  # root→abdomen/spine, →chest, →neck, →head
HIP_DROP = 0.1  # hip joints below the root
TOP = 0.2  # head joint → head top (for rigs with a trusted head-top joint)


def _names(style: str) -> dict[str, str]:
    if style == "daz":
        n = dict(root="hip", s1="abdomen", s2="chest", neck="neck", head="head", top="head_End")
        for s in "lr":
            n |= {
                f"{s}{k}": f"{s}{v}"
                for k, v in dict(
                    clav="Collar",
                    arm="Shldr",
                    fore="ForeArm",
                    hand="Hand",
                    thigh="Thigh",
                    shin="Shin",
                    foot="Foot",
                    toe="Toe",
                    toeend="Toe_End",
                ).items()
            }
        return n
    if style == "mixamo":
        n = dict(root="Hips", s1="Spine1", s2="Spine2", neck="Neck", head="Head", top="HeadTop_End")
        for s, side in (("l", "Left"), ("r", "Right")):
            n |= {
                f"{s}{k}": f"{side}{v}"
                for k, v in dict(
                    clav="Shoulder",
                    arm="Arm",
                    fore="ForeArm",
                    hand="Hand",
                    thigh="UpLeg",
                    shin="Leg",
                    foot="Foot",
                    toe="ToeBase",
                    toeend="Toe_End",
                ).items()
            }
        return n
    if style == "unreal":
        n = dict(
            root="pelvis", s1="spine_01", s2="spine_03", neck="neck_01", head="head", top="head_End"
        )
        for s in "lr":
            n |= {
                f"{s}{k}": f"{v}_{s}"
                for k, v in dict(
                    clav="clavicle",
                    arm="upperarm",
                    fore="lowerarm",
                    hand="hand",
                    thigh="thigh",
                    shin="calf",
                    foot="foot",
                    toe="ball",
                    toeend="ball_End",
                ).items()
            }
        return n
    raise ValueError(style)


def _tpose_skeleton(style: str, ankle_m: float, prefix: str = "", drop: tuple[str, ...] = ()):
    n = _names(style)
    rows: list[tuple[str, str | None, tuple[float, float, float]]] = [
        (n["root"], None, (0.0, 0.0, 0.0)),
        (n["s1"], n["root"], (0.0, SPINE[0], 0.0)),
        (n["s2"], n["s1"], (0.0, SPINE[1], 0.0)),
        (n["neck"], n["s2"], (0.0, SPINE[2], 0.0)),
        (n["head"], n["neck"], (0.0, SPINE[3], 0.0)),
        (n["top"], n["head"], (0.0, TOP, 0.0)),
    ]
    for s, x in (("l", 1.0), ("r", -1.0)):
        rows += [
            (n[f"{s}clav"], n["s2"], (x * 0.05, 0.1, 0.0)),
            (n[f"{s}arm"], n[f"{s}clav"], (x * 0.12, 0.0, 0.0)),
            (n[f"{s}fore"], n[f"{s}arm"], (x * 0.28, 0.0, 0.0)),
            (n[f"{s}hand"], n[f"{s}fore"], (x * 0.25, 0.0, 0.0)),
            (n[f"{s}thigh"], n["root"], (x * 0.1, -HIP_DROP, 0.0)),
            (n[f"{s}shin"], n[f"{s}thigh"], (0.0, -LEG[0], 0.0)),
            (n[f"{s}foot"], n[f"{s}shin"], (0.0, -LEG[1], 0.0)),
            (n[f"{s}toe"], n[f"{s}foot"], (0.0, -ankle_m, 0.12)),
            (n[f"{s}toeend"], n[f"{s}toe"], (0.0, 0.0, 0.05)),
        ]
    rows = [r for r in rows if r[0] not in drop]
    names = tuple(prefix + r[0] for r in rows)
    index = {r[0]: i for i, r in enumerate(rows)}
    parents = tuple(-1 if r[1] is None else index[r[1]] for r in rows)
    return Skeleton(names, parents, np.array([r[2] for r in rows]))


def _walk(skeleton: Skeleton, root_height_m: float, n: int = 20, speed_m_s: float = 1.2) -> Motion:
    J = skeleton.num_joints
    t = np.broadcast_to(skeleton.offsets_m, (n, J, 3)).copy()
    t[:, 0] = [[0.3, root_height_m + 0.5, 2.0 + speed_m_s * k / 30.0] for k in range(n)]
    R = np.broadcast_to(np.eye(3), (n, J, 3, 3)).copy()
    return Motion(skeleton, R, t, 30.0, "synthetic")


def _expected_height(trusted_top: bool) -> float:
    legs_torso = sum(LEG) + HIP_DROP + sum(SPINE)
    if trusted_top:
        return (legs_torso + TOP) / (1 - ANKLE_HEIGHT_RATIO)
    return legs_torso / (1 - ANKLE_HEIGHT_RATIO - HEAD_TOP_RATIO)


@pytest.mark.parametrize(
    ("style", "prefix"), [("daz", ""), ("mixamo", ""), ("mixamo", "mixamorig:")]
)
def test_synthetic_rigs_map_and_normalise_exactly(style: str, prefix: str) -> None:
    trusted = style == "mixamo"
    height = _expected_height(trusted)
    ankle = ANKLE_HEIGHT_RATIO * height
    sk = _tpose_skeleton(style, ankle, prefix)
    rig = detect_rig(sk)
    assert rig.name == style
    n = _names(style)
    assert rig.keypoints["left_knee"] == prefix + n["lshin"]
    assert rig.keypoints["right_shoulder"] == prefix + n["rarm"]
    assert rig.keypoints["neck"] == prefix + n["neck"]
    assert rig.head_top_joint == (prefix + n["top"] if trusted else None)

    poses = body_poses(_walk(sk, LEG[0] + LEG[1] + HIP_DROP + ankle), rig, height_m=1.70)
    assert poses.meta["original_height_m"] == pytest.approx(height, abs=1e-12)
    # toe End Sites rest on the floor; the head top is exactly at 1.70 m
    assert poses.meta["floor_offset_m"] == pytest.approx(0.5, abs=1e-12)
    assert np.allclose(poses.p_world_head_top_m[:, 1], 1.70, atol=1e-9)
    np.testing.assert_allclose(poses.f_world, np.tile([0.0, 0.0, 1.0], (20, 1)), atol=1e-12)
    np.testing.assert_allclose(poses.u_world, np.tile([0.0, 1.0, 0.0], (20, 1)), atol=1e-12)
    np.testing.assert_allclose(
        poses.Rs_world_head[:, :, 0], np.tile([1, 0, 0], (20, 1)), atol=1e-12
    )
    scale = 1.70 / height
    lh_body = poses.keypoints_body_m[:, LH]
    np.testing.assert_allclose(lh_body, np.tile([0.1 * scale, 0, 0], (20, 1)), atol=1e-12)
    # facing +z with +x to the left: the head is straight above the hip centre, ankles below
    head_body = poses.keypoints_body_m[:, KEYPOINTS.index("head")]
    np.testing.assert_allclose(
        head_body, np.tile([0, sum(SPINE) * scale + HIP_DROP * scale, 0], (20, 1)), atol=1e-12
    )


def test_pattern_fallback_estimates_head_axes() -> None:
    sk = _tpose_skeleton("unreal", 0.06)
    rig = detect_rig(sk)
    assert rig.name == "pattern"
    expected = {
        "left_hip": "thigh_l",
        "right_knee": "calf_r",
        "left_toe": "ball_l",
        "left_shoulder": "upperarm_l",
        "right_wrist": "hand_r",
        "neck": "neck_01",
        "spine": "spine_03",
        "head": "head",
    }
    assert {k: rig.keypoints[k] for k in expected} == expected
    assert rig.head_forward_local is None
    poses = body_poses(_walk(sk, 0.96), rig)
    assert poses.meta["head_axes_estimated"] is True
    np.testing.assert_allclose(poses.meta["head_forward_local"], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(poses.meta["head_up_local"], [0, 1, 0], atol=1e-12)


def test_unmapped_keypoints_are_listed() -> None:
    sk = _tpose_skeleton(
        "daz",
        0.06,
        drop=("lShin", "rShin", "lFoot", "rFoot", "lToe", "rToe", "lToe_End", "rToe_End"),
    )
    with pytest.raises(RigMappingError) as info:
        detect_rig(sk)
    assert info.value.missing == (
        "left_knee",
        "left_ankle",
        "left_toe",
        "right_knee",
        "right_ankle",
        "right_toe",
    )
    assert "left_knee, left_ankle, left_toe, right_knee" in str(info.value)
    with pytest.raises(RigMappingError, match=r"rig 'cmu' .*neck \(Neck1\)"):
        resolve_rig(_tpose_skeleton("daz", 0.06), "cmu")
    with pytest.raises(RigMappingError, match="built-in rigs: cmu, bandai, daz, mixamo"):
        builtin_rig("vicon")


def test_mapping_json_round_trip_and_field_errors(tmp_path: Path) -> None:
    for rig in BUILTIN_RIGS.values():
        path = tmp_path / f"{rig.name}.json"
        rig.to_json(path)
        assert RigMapping.from_json(path) == rig
    data = builtin_rig("bandai").to_dict()
    bad = tmp_path / "bad.json"
    cases = [
        ({**data, "keypoints": {**data["keypoints"], "left_knee": 3}}, "keypoints.left_knee"),
        (
            {**data, "keypoints": {k: v for k, v in data["keypoints"].items() if k != "neck"}},
            "no joint given for neck",
        ),
        ({**data, "head_up_local": [0, 1, 0]}, "nearly parallel"),
        ({**data, "head_up_local": [0, 0]}, "head_up_local must be 3"),
        ({**data, "colour": "red"}, "unknown fields"),
        (
            {k: v for k, v in data.items() if k != "head_joint"},
            "missing required field 'head_joint'",
        ),
    ]
    for content, message in cases:
        bad.write_text(json.dumps(content))
        with pytest.raises(RigMappingError, match=message) as info:
            RigMapping.from_json(bad)
        assert str(bad) in str(info.value)
    bad.write_text('{"name": "x",\n "keypoints": }')
    with pytest.raises(RigMappingError, match=r"bad.json:2: invalid JSON"):
        RigMapping.from_json(bad)


def test_body_frame_degenerate_hip_line_keeps_previous_yaw() -> None:
    left = np.array([[0.1, 1.0, 0.0], [0.0, 1.1, 0.0], [0.0, 1.0, 0.1]])
    right = np.array([[-0.1, 1.0, 0.0], [0.0, 0.9, 0.0], [0.0, 1.0, -0.1]])
    T = body_frames(left, right)
    np.testing.assert_allclose(T[1, :3, :3], T[0, :3, :3], atol=1e-15)
    np.testing.assert_allclose(T[0, :3, 2], [0, 0, 1], atol=1e-15)  # x left → faces +z
    np.testing.assert_allclose(T[2, :3, 2], [-1, 0, 0], atol=1e-15)  # x = +z → faces -x
    np.testing.assert_allclose(T[:, :3, 3], [[0, 1, 0]] * 3, atol=1e-15)
    all_vertical = body_frames(left[1:2], right[1:2], fallback_forward=np.array([[1.0, 0.3, 0.0]]))
    np.testing.assert_allclose(all_vertical[0, :3, 2], [1, 0, 0], atol=1e-15)


# -- shared data -------------------------------------------------------------------------------

WALKS = [
    "cmu_mocap/07/07_01.bvh",
    "cmu_mocap/09/09_01.bvh",
    "bandai_namco_1/dataset-1_walk_normal_001.bvh",
    "bandai_namco_1/dataset-1_walk_happy_001.bvh",
]


@pytest.mark.shared_data
@pytest.mark.parametrize("rel", WALKS)
def test_walking_head_axes_body_frame_and_height(data_root: Path, rel: str) -> None:
    poses = load_body_poses(data_root / rel)
    assert poses.meta["rig"] == ("cmu" if rel.startswith("cmu") else "bandai")
    f, u = poses.f_world, poses.u_world
    hip_centre = poses.Ts_world_body[:, :3, 3]
    velocity = np.gradient(hip_centre, axis=0)
    velocity[:, 1] = 0.0
    travel = velocity.mean(axis=0) / np.linalg.norm(velocity.mean(axis=0))
    f_h = f * [1, 0, 1]
    f_h /= np.linalg.norm(f_h, axis=1, keepdims=True)
    assert np.abs(f[:, 1]).mean() < 0.35
    assert (f_h @ travel).mean() > 0.8
    assert u[:, 1].mean() > 0.85
    R = poses.Rs_world_head
    np.testing.assert_allclose(
        np.swapaxes(R, 1, 2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    # body-local frame: hip centre at the origin, hip line along +x
    kb = poses.keypoints_body_m
    np.testing.assert_allclose(0.5 * (kb[:, LH] + kb[:, RH]), 0.0, atol=1e-9)
    assert (kb[:, LH, 0] > 0).all()
    np.testing.assert_allclose(kb[:, [LH, RH], 2], 0.0, atol=1e-9)  # hip line ⟂ z: z equal
    np.testing.assert_allclose(
        poses.Ts_world_body[:, :3, 1], np.tile([0, 1, 0], (poses.num_frames, 1)), atol=1e-15
    )
    # height: normalised to 1.70 m, head top while walking within a few cm of it, floor at 0
    assert poses.height_m == pytest.approx(1.70, abs=1e-12)
    assert 1.62 < np.median(poses.p_world_head_top_m[:, 1]) < 1.73
    assert np.percentile(poses.p_world_head_top_m[:, 1], 95) == pytest.approx(1.70, abs=0.05)
    feet = [poses.joint_names.index(n) for n in poses.joint_names if "Toe" in n or "Foot" in n]
    assert np.percentile(poses.joints_world_m[:, feet, 1].min(axis=1), 2) == pytest.approx(
        0.0, abs=0.005
    )


@pytest.mark.shared_data
@pytest.mark.parametrize(
    ("rel", "forward", "up"),
    [
        ("cmu_mocap/07/07_01.bvh", (0, 0, 1), (0, 1, 0)),
        ("bandai_namco_1/dataset-1_walk_normal_001.bvh", (0, 1, 0), (1, 0, 0)),
    ],
)
def test_built_in_head_axes_agree_with_estimate_from_data(data_root, rel, forward, up) -> None:
    rig = builtin_rig(rel.split("_")[0] if rel.startswith("cmu") else "bandai")
    motion = load_motion(data_root / rel, drop_leading_frames=rig.leading_frames_to_drop)
    blank = RigMapping(name="blank", keypoints=rig.keypoints, head_joint=rig.head_joint)
    est = estimate_head_axes(motion, blank)
    assert np.dot(est.head_forward_local, forward) > 0.9
    assert np.dot(est.head_up_local, up) > 0.9


@pytest.mark.shared_data
def test_every_shared_file_maps_and_heights_are_plausible(data_root: Path) -> None:
    files = sorted((data_root / "cmu_mocap").rglob("*.bvh")) + sorted(
        (data_root / "bandai_namco_1").rglob("*.bvh")
    )
    assert len(files) == 84 + 174
    heights: dict[str, set[float]] = {"cmu": set(), "bandai": set()}
    for path in files:
        info = read_bvh_header(path)
        rig = detect_rig(Skeleton(info.names, info.parents, info.offsets))
        assert rig.name == ("cmu" if "cmu_mocap" in str(path) else "bandai"), path
    for path in files[::7]:
        poses = load_body_poses(path)
        heights[poses.meta["rig"]].add(round(poses.meta["original_height_m"], 3))
    # six CMU subjects, 1.51-1.61 m from their skeletons; Bandai's clips share one skeleton
    assert all(1.45 < h < 1.65 for h in heights["cmu"] | heights["bandai"])
    assert heights["bandai"] == {1.49}
