"""The attitude rows: gravity in the camera frame, walked back through the window's rotations,
against the attitude computed directly from every pose of the trajectory."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from egopose.features import (
    ATTITUDE_ROWS,
    attitude_rows,
    gravity_in_camera,
    mhi_windows,
    motion_history_image,
    with_attitude,
)
from egopose.features.motion_history import MotionHistoryConfig
from egopose.geometry import axis_angle_matrix, make_transform
from egopose.runs.inputs import motion_window

from ..training.test_mirror import random_trajectory

wandering = random_trajectory


def test_gravity_of_level_and_downward_cameras() -> None:
    # Level, looking along world +z: image +y (down) is world -y, x = y × z.
    level = make_transform(np.diag([-1.0, -1.0, 1.0]), np.zeros(3))
    # Pitched down by 90°: forward (+z) is world -y, the image's bottom points backwards.
    down = make_transform(np.column_stack([[-1.0, 0, 0], [0, 0, -1.0], [0, -1.0, 0]]), np.zeros(3))
    np.testing.assert_allclose(gravity_in_camera(level), [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(gravity_in_camera(down), [0.0, 0.0, 1.0], atol=1e-12)
    # Rolled by 30° about the optical axis: gravity leans by 30° in the image plane.
    roll = level @ make_transform(axis_angle_matrix(np.array([0.0, 0.0, np.pi / 6])), np.zeros(3))
    g = gravity_in_camera(roll)
    assert abs(np.degrees(np.arctan2(abs(g[0]), g[1])) - 30.0) < 1e-9


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 70))
def test_rows_walked_back_equal_the_poses_own_attitude(seed: int, n: int) -> None:
    Ts = wandering(np.random.default_rng(seed), n)
    windows = with_attitude(mhi_windows(motion_history_image(Ts, 1.7, 1.585), 30), Ts)
    assert windows.shape == (n, 16, 30)
    g = gravity_in_camera(Ts)  # (n, 3)
    for t in range(n):
        frames = np.maximum(np.arange(t - 29, t + 1), 0)  # the padding repeats frame 0
        np.testing.assert_allclose(windows[t, ATTITUDE_ROWS].T, g[frames], atol=1e-10)
    # Unit vectors, untouched by a yaw of the whole trajectory or a move.
    np.testing.assert_allclose(np.linalg.norm(windows[:, ATTITUDE_ROWS], axis=1), 1.0, atol=1e-9)
    yaw = make_transform(axis_angle_matrix(np.array([0.0, 1.1, 0.0])), np.array([3.0, 0.0, -2.0]))
    turned = with_attitude(mhi_windows(motion_history_image(yaw @ Ts, 1.7, 1.585), 30), yaw @ Ts)
    np.testing.assert_allclose(turned, windows, atol=1e-9)


def test_live_window_equals_the_sequence_window() -> None:
    Ts = wandering(np.random.default_rng(3), 50)
    seq = with_attitude(mhi_windows(motion_history_image(Ts, 1.7, 1.585), 30), Ts)
    cfg = MotionHistoryConfig()
    for t in (0, 5, 29, 30, 49):
        k = max(0, t - 30)
        live = motion_window(
            Ts[k : t + 1], cfg, height_m=1.7, standing_cam_m=1.585, full=t >= 30, attitude=True
        )
        np.testing.assert_allclose(live, seq[t], atol=1e-9)


def test_bad_shapes_are_named() -> None:
    with pytest.raises(ValueError, match=r"want \(N, >= 13, W\)"):
        attitude_rows(np.zeros((2, 10, 30)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"want \(N, 13, W\)"):
        with_attitude(np.zeros((2, 16, 30)), np.tile(np.eye(4), (2, 1, 1)))
