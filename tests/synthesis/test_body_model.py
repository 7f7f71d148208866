"""Tests of the body shape distribution and of how primitives follow the skeleton."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from egopose.camera import HeadRigConfig, head_camera
from egopose.geometry import make_transform, rot_x, rot_y
from egopose.skeleton.keypoints import KEYPOINTS
from egopose.skeleton.types import BodyPoses
from egopose.synthesis.body_model import HEAD_CAMERA_CLEARANCE_M, build_primitives
from egopose.synthesis.body_shape import (
    SHAPE_RANGES_M,
    BodyShape,
    body_shape_bank,
    sample_body_shape,
)
from egopose.synthesis.primitives import PART_NAMES

_LAYOUT = {
    "head": (0.0, 1.496, 0.0),
    "neck": (0.0, 1.411, 0.0),
    "spine": (0.0, 1.275, 0.0),
    "left_shoulder": (0.19, 1.37, 0.0),
    "left_elbow": (0.20, 1.054, 0.0),
    "left_wrist": (0.20, 0.806, 0.0),
    "right_shoulder": (-0.19, 1.37, 0.0),
    "right_elbow": (-0.20, 1.054, 0.05),
    "right_wrist": (-0.20, 0.90, 0.28),
    "left_hip": (0.088, 0.901, 0.0),
    "left_knee": (0.09, 0.485, 0.0),
    "left_ankle": (0.09, 0.066, 0.0),
    "left_toe": (0.10, 0.02, 0.145),
    "right_hip": (-0.088, 0.901, 0.0),
    "right_knee": (-0.09, 0.485, 0.0),
    "right_ankle": (-0.09, 0.066, 0.0),
    "right_toe": (-0.10, 0.02, 0.145),
}


def body(
    T_world: np.ndarray | None = None, scale: float = 1.0, joints: dict | None = None
) -> BodyPoses:
    """The layout (right elbow bent) with the head pitched 20° down, moved rigidly by T_world."""
    T = np.eye(4) if T_world is None else T_world
    kps = scale * np.array([_LAYOUT[k] for k in KEYPOINTS])[None] @ T[:3, :3].T + T[:3, 3]
    R_head = T[:3, :3] @ rot_x(np.radians(20.0))
    pivot = kps[:, 0]
    hip_c = 0.5 * (kps[:, 9] + kps[:, 13])
    names, jw = (), None
    if joints:
        names = tuple(joints)
        jw = np.stack([np.asarray(v, float) for v in joints.values()])[None]
    return BodyPoses(
        keypoints_world_m=kps,
        Ts_world_body=make_transform(T[None, :3, :3], hip_c),
        keypoints_body_m=kps - hip_c[:, None],
        Rs_world_head=R_head[None],
        p_world_head_m=pivot,
        p_world_head_top_m=pivot + 0.204 * scale * R_head[None, :, 1],
        height_m=1.70 * scale,
        fps=30.0,
        joints_world_m=jw,
        joint_names=names,
    )


def test_bank_has_190_clearly_different_plausible_bodies() -> None:
    bank = body_shape_bank(190, seed=0)
    assert len(bank) == 190
    V = np.stack([s.as_vector() for s in bank])
    assert V.min() >= -1e-9 and V.max() <= 1 + 1e-9  # inside the documented ranges
    dist = np.abs(V[:, None] - V[None]).max(axis=-1) + 2.0 * np.eye(len(bank))
    assert dist.min() >= 0.15
    assert (V.max(axis=0) - V.min(axis=0) >= 0.6).all()  # every dimension really varies
    # Girth is shared: thick trunks go with thick limbs.
    f = [f.name for f in dataclasses.fields(BodyShape)]
    assert (
        np.corrcoef(V[:, f.index("waist_half_depth_m")], V[:, f.index("thigh_radius_m")])[0, 1]
        > 0.3
    )
    assert body_shape_bank(190, seed=0) == bank
    assert body_shape_bank(190, seed=1) != bank


def test_sample_is_seeded_and_validated() -> None:
    a = sample_body_shape(np.random.default_rng(7))
    assert a == sample_body_shape(np.random.default_rng(7))
    assert set(a.to_dict()) == set(SHAPE_RANGES_M)
    with pytest.raises(ValueError, match="hand_length_m=0.3"):
        BodyShape(hand_length_m=0.3)
    with pytest.raises(ValueError, match="n must be"):
        body_shape_bank(0)


def test_primitives_cover_every_part_and_follow_keypoints() -> None:
    b = body()
    prims = build_primitives(b, BodyShape())
    assert prims.num_frames == 1 and prims.num_capsules == 16 and prims.num_ellipsoids == 9
    assert set(prims.part_ids.tolist()) == set(range(1, len(PART_NAMES)))
    kp = b.keypoints_world_m[0]
    i = prims.names.index("left_forearm")
    np.testing.assert_allclose(prims.capsule_a_world_m[0, i], kp[KEYPOINTS.index("left_elbow")])
    np.testing.assert_allclose(prims.capsule_b_world_m[0, i], kp[KEYPOINTS.index("left_wrist")])
    # The hand extends beyond the wrist along the forearm.
    e = prims.names.index("right_hand") - prims.num_capsules
    wrist, elbow = kp[KEYPOINTS.index("right_wrist")], kp[KEYPOINTS.index("right_elbow")]
    fore = (wrist - elbow) / np.linalg.norm(wrist - elbow)
    along = prims.ellipsoid_Rs_world[0, e][:, 2]
    assert along @ fore > 0.999
    tip = prims.ellipsoid_center_world_m[0, e] + prims.ellipsoid_semi_axes_m[0, e, 2] * along
    assert np.linalg.norm(tip - wrist) == pytest.approx(BodyShape().hand_length_m, abs=0.002)
    # Standing foot: the sole touches the floor and runs horizontally forward.
    e = prims.names.index("left_foot") - prims.num_capsules
    R, c, s = (
        prims.ellipsoid_Rs_world[0, e],
        prims.ellipsoid_center_world_m[0, e],
        prims.ellipsoid_semi_axes_m[0, e],
    )
    lowest = c[1] - np.sqrt(((R[1] * s) ** 2).sum())
    assert abs(lowest) < 0.012
    assert abs(R[:, 2][1]) < 0.1 and R[:, 2][2] > 0.99
    # Torso width follows the shoulder line, depth the facing direction.
    e = prims.names.index("chest") - prims.num_capsules
    assert abs(prims.ellipsoid_Rs_world[0, e][:, 0] @ [1.0, 0.0, 0.0]) > 0.999
    assert prims.ellipsoid_semi_axes_m[0, e, 0] > prims.ellipsoid_semi_axes_m[0, e, 2]


def test_hand_follows_the_rigs_hand_end_joint() -> None:
    kp = dict(_LAYOUT)
    end = np.array(kp["left_wrist"]) + np.array([0.1, -0.1, 0.1])
    b = body(joints={"LeftHand": kp["left_wrist"], "LeftHand_End": tuple(end)})
    prims = build_primitives(b, BodyShape())
    e = prims.names.index("left_hand") - prims.num_capsules
    want = (end - np.array(kp["left_wrist"])) / np.linalg.norm(end - np.array(kp["left_wrist"]))
    assert prims.ellipsoid_Rs_world[0, e][:, 2] @ want > 0.9999


def test_primitives_move_rigidly_with_the_body_and_scale_with_height() -> None:
    shape = body_shape_bank(3, seed=5)[2]
    T = make_transform(rot_y(0.8), np.array([1.0, 0.0, -2.0]))
    p0, p1 = build_primitives(body(), shape), build_primitives(body(T), shape)
    np.testing.assert_allclose(
        p1.capsule_a_world_m[0], p0.capsule_a_world_m[0] @ T[:3, :3].T + T[:3, 3], atol=1e-12
    )
    np.testing.assert_allclose(
        p1.ellipsoid_center_world_m[0],
        p0.ellipsoid_center_world_m[0] @ T[:3, :3].T + T[:3, 3],
        atol=1e-12,
    )
    np.testing.assert_allclose(
        p1.ellipsoid_Rs_world[0], T[:3, :3] @ p0.ellipsoid_Rs_world[0], atol=1e-12
    )
    np.testing.assert_allclose(p1.ellipsoid_semi_axes_m, p0.ellipsoid_semi_axes_m, atol=1e-12)
    p2 = build_primitives(body(scale=1.1), shape)
    np.testing.assert_allclose(p2.capsule_radius_m, 1.1 * p0.capsule_radius_m, rtol=1e-12)
    np.testing.assert_allclose(p2.ellipsoid_semi_axes_m, 1.1 * p0.ellipsoid_semi_axes_m, rtol=1e-9)


def test_head_is_behind_the_camera() -> None:
    b = body()
    for rig in (HeadRigConfig(), HeadRigConfig(eye_forward_m=0.07, mount_pitch_deg=-10.0)):
        prims = build_primitives(b, BodyShape(), rig=rig)
        e = prims.names.index("head") - prims.num_capsules
        R, c, s = (
            prims.ellipsoid_Rs_world[0, e],
            prims.ellipsoid_center_world_m[0, e],
            prims.ellipsoid_semi_axes_m[0, e],
        )
        f = b.Rs_world_head[0, :, 2]
        p_cam = head_camera(b, rig).Ts_world_cam[0, :3, 3]
        front = c @ f + np.sqrt(((f @ R) * s) ** 2 @ np.ones(3))  # support along f
        assert p_cam @ f - front == pytest.approx(HEAD_CAMERA_CLEARANCE_M, abs=1e-9)
