"""Rotations and rigid transforms: properties and reference values (docs/conventions.md)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from egopose.geometry import (
    invert_transform,
    make_transform,
    relative_transforms,
    rot_x,
    rot_y,
    rot_z,
    slerp_matrices,
    transform_points,
)

angles = st.floats(-np.pi, np.pi, allow_nan=False)


def test_basic_rotations_match_right_hand_rule() -> None:
    # +90 deg about z takes +x to +y; about x takes +y to +z; about y takes +z to +x.
    np.testing.assert_allclose(rot_z(np.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(rot_x(np.pi / 2) @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(rot_y(np.pi / 2) @ [0, 0, 1], [1, 0, 0], atol=1e-12)


@given(angles, angles, angles)
@settings(max_examples=50, deadline=None)
def test_basic_rotations_agree_with_scipy(a: float, b: float, c: float) -> None:
    R = rot_z(a) @ rot_y(b) @ rot_x(c)
    ref = Rotation.from_euler("ZYX", [a, b, c]).as_matrix()  # intrinsic, written order
    np.testing.assert_allclose(R, ref, atol=1e-12)


def test_batched_rotation_shapes() -> None:
    R = rot_y(np.zeros((4, 5)))
    assert R.shape == (4, 5, 3, 3)
    np.testing.assert_allclose(R, np.broadcast_to(np.eye(3), (4, 5, 3, 3)))


@given(angles, angles, st.lists(st.floats(-5, 5), min_size=3, max_size=3))
@settings(max_examples=50, deadline=None)
def test_invert_transform_is_exact_inverse(a: float, b: float, t: list[float]) -> None:
    T = make_transform(rot_x(a) @ rot_y(b), np.array(t))
    np.testing.assert_allclose(invert_transform(T) @ T, np.eye(4), atol=1e-12)
    p = np.array([0.3, -1.0, 2.0])
    np.testing.assert_allclose(transform_points(invert_transform(T), transform_points(T, p)), p)


def test_relative_transforms_of_a_turning_walk() -> None:
    # Camera walks 0.1 m per frame along its own +z while yawing 10 deg per frame.
    n = 6
    Ts = np.empty((n, 4, 4))
    pos = np.zeros(3)
    for i in range(n):
        R = rot_y(np.deg2rad(10.0 * i))
        if i:
            pos = pos + Ts[i - 1, :3, :3] @ [0, 0, 0.1]
        Ts[i] = make_transform(R, pos)
    rel = relative_transforms(Ts)
    np.testing.assert_allclose(rel[0], np.eye(4), atol=1e-12)
    for i in range(1, n):
        np.testing.assert_allclose(rel[i, :3, :3], rot_y(np.deg2rad(10.0)), atol=1e-12)
        np.testing.assert_allclose(rel[i, :3, 3], [0, 0, 0.1], atol=1e-12)


@given(angles, st.floats(0, 1))
@settings(max_examples=50, deadline=None)
def test_slerp_follows_the_geodesic(angle: float, w: float) -> None:
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    R0 = rot_x(0.4)
    R1 = R0 @ Rotation.from_rotvec(axis * angle * 0.99).as_matrix()
    Rw = slerp_matrices(R0, R1, w)
    expected = R0 @ Rotation.from_rotvec(axis * angle * 0.99 * w).as_matrix()
    np.testing.assert_allclose(Rw, expected, atol=1e-9)
