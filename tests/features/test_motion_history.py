"""Tests for the motion history image: reference values, invariances and causal windows."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jaxtyping import TypeCheckError

from egopose.features import (
    HEIGHT_ROW,
    MHI_ROW_LABELS,
    ROTATION_ROWS,
    TRANSLATION_ROWS,
    MotionHistoryConfig,
    mhi_windows,
    motion_history_image,
    motion_history_windows,
)
from egopose.geometry import axis_angle_matrix, make_transform, rot_y, yaw_matrix

# Under the jaxtyping import hook (pytest --jaxtyping-packages) a wrong type or shape is caught at
# the call (TypeCheckError, naming the parameter) before the function's own ValueError.
REJECTED = (ValueError, TypeCheckError)

HEIGHT_M = 1.70
STAND_CAM_M = 1.585
# An upright camera facing world +z: x_cam = world -x (the wearer's right), y_cam = down.
R_UPRIGHT = np.diag([-1.0, -1.0, 1.0])


def wobbly_trajectory(seed: int, N: int = 40) -> np.ndarray:
    """A generic camera path: random smooth rotations and positions above the floor."""
    rng = np.random.default_rng(seed)
    rotvec = np.cumsum(rng.normal(0, 0.05, (N, 3)), axis=0)
    pos = np.cumsum(rng.normal(0, 0.03, (N, 3)), axis=0) + [0, 1.5, 0]
    return make_transform(axis_angle_matrix(rotvec) @ R_UPRIGHT, pos)


def test_row_labels() -> None:
    assert len(MHI_ROW_LABELS) == 13
    assert MHI_ROW_LABELS[HEIGHT_ROW] == "c(g−m)"


def test_standing_still() -> None:
    Ts = make_transform(
        np.broadcast_to(R_UPRIGHT, (10, 3, 3)), np.tile([2.0, STAND_CAM_M, -3.0], (10, 1))
    )
    mhi = motion_history_image(Ts, HEIGHT_M, STAND_CAM_M)
    assert mhi.shape == (13, 10) and mhi.dtype == np.float64
    np.testing.assert_allclose(mhi[:12], 0.0, atol=1e-15)
    np.testing.assert_allclose(mhi[HEIGHT_ROW], 0.3 * (1 - 0.5), atol=1e-15)


def test_frame_zero_has_no_motion_and_height_row_tracks_g() -> None:
    Ts = wobbly_trajectory(1)
    mhi = motion_history_image(Ts, HEIGHT_M, STAND_CAM_M, a=10.0, m=0.4, c=0.2)
    np.testing.assert_allclose(mhi[:12, 0], 0.0, atol=0)
    np.testing.assert_allclose(mhi[HEIGHT_ROW], 0.2 * (Ts[:, 1, 3] / STAND_CAM_M - 0.4), atol=1e-15)


def test_straight_walk_constant_forward_translation() -> None:
    N, v, fps = 45, 1.3, 30.0
    for yaw in (0.0, 1.1, -2.5):
        R = yaw_matrix(yaw) @ R_UPRIGHT
        fwd = R[:, 2]
        pos = np.arange(N)[:, None] / fps * v * fwd + [0.5, STAND_CAM_M, 0.2]
        mhi = motion_history_image(
            make_transform(np.broadcast_to(R, (N, 3, 3)), pos), HEIGHT_M, STAND_CAM_M
        )
        expected = np.array([0.0, 0.0, v / HEIGHT_M / fps * 15.0])
        np.testing.assert_allclose(
            mhi[TRANSLATION_ROWS, 1:].T, np.tile(expected, (N - 1, 1)), atol=1e-12
        )
        np.testing.assert_allclose(mhi[ROTATION_ROWS], 0.0, atol=1e-12)
        np.testing.assert_allclose(mhi[HEIGHT_ROW], 0.15, atol=1e-12)


def test_squat_shows_in_translation_and_height() -> None:
    N = 21
    y = np.linspace(STAND_CAM_M, STAND_CAM_M - 0.6, N)
    Ts = make_transform(np.broadcast_to(R_UPRIGHT, (N, 3, 3)), np.stack([0 * y, y, 0 * y], 1))
    mhi = motion_history_image(Ts, HEIGHT_M, STAND_CAM_M)
    # moving down is +y in the (OpenCV) camera frame
    np.testing.assert_allclose(mhi[10, 1:], 15.0 * 0.03 / HEIGHT_M, atol=1e-12)
    np.testing.assert_allclose(mhi[[9, 11], 1:], 0.0, atol=1e-12)
    assert mhi[HEIGHT_ROW, -1] == pytest.approx(0.3 * ((STAND_CAM_M - 0.6) / STAND_CAM_M - 0.5))


def test_pure_yaw_turn_entries() -> None:
    N, w = 12, math.radians(4.0)  # turning left by 4 deg per frame
    Ts = make_transform(rot_y(w * np.arange(N)) @ R_UPRIGHT, np.tile([0, STAND_CAM_M, 0], (N, 1)))
    mhi = motion_history_image(Ts, HEIGHT_M, STAND_CAM_M)
    c, s = math.cos(w), math.sin(w)
    # y_cam points down, so a left turn is a rotation by -w about y_cam: [[c,0,-s],[0,1,0],[s,0,c]].
    expected = np.array([c - 1, 0, -s, 0, 0, 0, s, 0, c - 1])
    np.testing.assert_allclose(mhi[ROTATION_ROWS, 1:].T, np.tile(expected, (N - 1, 1)), atol=1e-12)
    np.testing.assert_allclose(mhi[ROTATION_ROWS, 0], 0.0, atol=0)
    np.testing.assert_allclose(mhi[TRANSLATION_ROWS], 0.0, atol=1e-12)


@given(
    yaw=st.floats(-math.pi, math.pi),
    dx=st.floats(-50.0, 50.0),
    dz=st.floats(-50.0, 50.0),
    seed=st.integers(0, 5),
)
@settings(max_examples=40, deadline=None)
def test_invariant_to_world_yaw_and_horizontal_shift(
    yaw: float, dx: float, dz: float, seed: int
) -> None:
    Ts = wobbly_trajectory(seed)
    T_move = make_transform(yaw_matrix(yaw), np.array([dx, 0.0, dz]))
    a = motion_history_image(Ts, HEIGHT_M, STAND_CAM_M)
    b = motion_history_image(T_move @ Ts, HEIGHT_M, STAND_CAM_M)
    np.testing.assert_allclose(b, a, atol=1e-9, rtol=0)


def test_vertical_shift_changes_only_height_row() -> None:
    Ts = wobbly_trajectory(3)
    up = make_transform(np.eye(3), np.array([0.0, 0.2, 0.0])) @ Ts
    a = motion_history_image(Ts, HEIGHT_M, STAND_CAM_M)
    b = motion_history_image(up, HEIGHT_M, STAND_CAM_M)
    np.testing.assert_allclose(b[:12], a[:12], atol=1e-12)
    np.testing.assert_allclose(b[HEIGHT_ROW] - a[HEIGHT_ROW], 0.3 * 0.2 / STAND_CAM_M, atol=1e-12)


def test_no_height_variant_zeroes_the_row() -> None:
    Ts = wobbly_trajectory(4)
    a = motion_history_image(Ts, HEIGHT_M, STAND_CAM_M)
    b = motion_history_image(Ts, HEIGHT_M, STAND_CAM_M, include_height=False)
    assert b.shape == (13, len(Ts))
    np.testing.assert_array_equal(b[:12], a[:12])
    np.testing.assert_array_equal(b[HEIGHT_ROW], 0.0)


def test_windows_are_causal_and_padded() -> None:
    Ts = wobbly_trajectory(5, N=30)
    cols = motion_history_image(Ts, HEIGHT_M, STAND_CAM_M)
    win = mhi_windows(cols, 8)
    assert win.shape == (30, 13, 8)
    np.testing.assert_array_equal(win[20], cols[:, 13:21])  # last column is frame t
    # frame 2: five padding columns (standing still at the first height), then frames 0..2
    np.testing.assert_array_equal(win[2][:, 5:], cols[:, :3])
    np.testing.assert_array_equal(win[2][:12, :5], 0.0)
    np.testing.assert_array_equal(win[2][HEIGHT_ROW, :5], cols[HEIGHT_ROW, 0])

    # changing the future leaves every window up to t unchanged
    t = 17
    Ts_future = Ts.copy()
    Ts_future[t + 1 :] = wobbly_trajectory(99, N=30)[t + 1 :]
    win_future = mhi_windows(motion_history_image(Ts_future, HEIGHT_M, STAND_CAM_M), 8)
    np.testing.assert_array_equal(win_future[: t + 1], win[: t + 1])
    assert not np.allclose(win_future[t + 1], win[t + 1])


def test_window_longer_than_sequence_and_window_one() -> None:
    cols = motion_history_image(wobbly_trajectory(6, N=4), HEIGHT_M, STAND_CAM_M)
    win = mhi_windows(cols, 10)
    assert win.shape == (4, 13, 10)
    np.testing.assert_array_equal(win[3][:, 6:], cols)
    np.testing.assert_array_equal(mhi_windows(cols, 1)[:, :, 0], cols.T)


def test_config_defaults_and_windows_helper() -> None:
    cfg = MotionHistoryConfig()
    assert (cfg.window, cfg.fps, cfg.a, cfg.m, cfg.c, cfg.include_height) == (
        30,
        30.0,
        15.0,
        0.5,
        0.3,
        True,
    )
    assert cfg.window_s == pytest.approx(1.0)
    Ts = wobbly_trajectory(7)
    out = motion_history_windows(
        Ts, HEIGHT_M, STAND_CAM_M, MotionHistoryConfig(window=5, a=2.0), fps=30.0
    )
    np.testing.assert_array_equal(
        out, mhi_windows(motion_history_image(Ts, HEIGHT_M, STAND_CAM_M, a=2.0), 5)
    )
    with pytest.raises(ValueError, match="fps"):
        motion_history_windows(Ts, HEIGHT_M, STAND_CAM_M, cfg, fps=60.0)


@pytest.mark.parametrize(
    ("field", "value"),
    [("window", 0), ("window", 2.5), ("fps", -1.0), ("a", 0.0), ("c", -0.3), ("m", float("inf"))],
)
def test_config_validation(field: str, value: float) -> None:
    with pytest.raises(REJECTED, match=field):
        MotionHistoryConfig(**{field: value})


def test_input_validation() -> None:
    with pytest.raises(REJECTED, match="Ts_world_cam"):
        motion_history_image(np.zeros((3, 3, 3)), HEIGHT_M, STAND_CAM_M)
    with pytest.raises(ValueError, match="height_m"):
        motion_history_image(wobbly_trajectory(0), 0.0, STAND_CAM_M)
    with pytest.raises(REJECTED, match="columns"):
        mhi_windows(np.zeros((12, 4)), 3)
