"""Two-bone IK and the smooth curves (reference values, properties)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from egopose.geometry import rot_x
from egopose.motion.curves import bump, keyframes, ramp, smootherstep
from egopose.motion.ik import hinge_distance, two_bone_ik
from egopose.motion.pose import Channels, assemble
from egopose.motion.skeleton import body_dims, build_skeleton, sample_subject
from egopose.skeleton.types import forward_kinematics


def test_smootherstep_reference_values():
    x = np.array([-1.0, 0.0, 0.25, 0.5, 1.0, 2.0])
    np.testing.assert_allclose(smootherstep(x), [0, 0, 0.103515625, 0.5, 1, 1])
    t = np.linspace(0, 2, 2001)
    r = ramp(t, 0.5, 1.5)
    v = np.gradient(r, t)
    assert abs(v.max() - 1.875) < 1e-3 and abs(v[0]) < 1e-12
    assert abs(bump(np.array([1.0]), 0.0, 2.0)[0] - 1.0) < 1e-12


def test_keyframes_hit_keys():
    times = np.array([0.0, 1.0, 3.0])
    values = np.array([[0.0, 1.0], [2.0, -1.0], [5.0, 0.0]])
    out = keyframes(times, times, values)
    np.testing.assert_allclose(out, values)
    np.testing.assert_allclose(keyframes(np.array([2.0]), times, values)[0], [3.5, -0.5])


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
    st.floats(0.2, 0.5),
    st.floats(0.2, 0.5),
)
def test_two_bone_ik_reaches_reachable_targets(target, pole, a, b):
    target = np.asarray(target)
    pole = np.asarray(pole)
    d = np.linalg.norm(target)
    lo, hi = np.deg2rad(3.0), np.deg2rad(145.0)
    if not (hinge_distance(a, b, hi) + 1e-3 < d < hinge_distance(a, b, lo) - 1e-3):
        return
    if np.linalg.norm(np.cross(target / d, pole)) < 1e-2:
        return
    for bend in (1.0, -1.0):
        R, flex, reached = two_bone_ik(
            np.zeros((1, 3)), target[None], pole[None], a, b, bend=bend, min_flex=lo, max_flex=hi
        )
        np.testing.assert_allclose(R[0] @ R[0].T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R[0]) > 0.999
        # FK with the hinge as the middle joint's local rotation gives the same end.
        mid = R[0] @ np.array([0.0, -a, 0.0])
        end = mid + R[0] @ rot_x(-bend * flex[0]) @ np.array([0.0, -b, 0.0])
        np.testing.assert_allclose(end, target, atol=1e-9)
        np.testing.assert_allclose(reached[0], target, atol=1e-9)
        assert np.dot(mid - np.dot(mid, target / d) * target / d, pole) > 0  # bends to the pole


def test_two_bone_ik_clamps_unreachable():
    R, flex, reached = two_bone_ik(
        np.zeros((1, 3)),
        np.array([[0.0, -5.0, 0.0]]),
        np.array([[0.0, 0.0, 1.0]]),
        0.4,
        0.4,
        bend=-1.0,
        min_flex=np.deg2rad(3.0),
        max_flex=np.deg2rad(145.0),
    )
    assert np.isclose(np.rad2deg(flex[0]), 3.0)
    assert np.isclose(np.linalg.norm(reached[0]), hinge_distance(0.4, 0.4, np.deg2rad(3.0)))


def test_neutral_pose_is_upright_and_feet_flat():
    subject = sample_subject(np.random.default_rng(0))
    dims = body_dims(subject)
    skel = build_skeleton(subject)
    ch = Channels.neutral(3, dims)
    R_loc, hips, _ = assemble(ch, dims, 30.0)
    T = np.broadcast_to(skel.offsets_m, (3, skel.num_joints, 3)).copy()
    T[:, 0] = hips
    Rw, p = forward_kinematics(skel, R_loc, T)
    names = skel.names
    head = names.index("Head")
    np.testing.assert_allclose(Rw[0, head], np.eye(3), atol=1e-9)  # +z forward, +y up
    for side in ("Left", "Right"):
        toe = p[0, names.index(f"{side}ToeBase")]
        np.testing.assert_allclose(toe[1], dims.toe_base_y_m, atol=1e-9)
        np.testing.assert_allclose(Rw[0, names.index(f"{side}Foot")], np.eye(3), atol=1e-9)
    assert p[0, names.index("LeftHand"), 0] > 0  # +x is the wearer's left
    assert abs(p[0, names.index("HeadTop_End"), 1] - subject.height_m) < 0.01
