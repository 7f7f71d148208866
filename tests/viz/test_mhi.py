"""The MHI figure and the atomic figure writer, on synthetic arrays (no loader needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from egopose.features import motion_history_image
from egopose.geometry import make_transform, rot_y
from egopose.skeleton.keypoints import KEYPOINTS, NUM_KEYPOINTS
from egopose.viz import mhi_figure, save_figure, side_view_snapshot


def test_side_view_snapshot_projects_forward_and_height() -> None:
    kp = np.zeros((NUM_KEYPOINTS, 3))
    kp[KEYPOINTS.index("head")] = [0.1, 0.6, 0.05]
    snap = side_view_snapshot(
        1.5, kp, 0.9, np.array([0.0, 0.65, 0.12]), np.array([0, 0, 1.0]), np.array([0, 1.0, 0])
    )
    np.testing.assert_allclose(snap.keypoints_m[KEYPOINTS.index("head")], [0.05, 1.5])
    np.testing.assert_allclose(snap.cam_m, [0.12, 1.55])
    np.testing.assert_allclose(snap.f, [1.0, 0.0])
    np.testing.assert_allclose(snap.u, [0.0, 1.0])


def test_mhi_figure_png(tmp_path: Path) -> None:
    N = 60
    Ts = make_transform(
        rot_y(np.linspace(0, 1, N)) @ np.diag([-1.0, -1, 1]),
        np.stack([np.zeros(N), np.linspace(1.585, 1.2, N), np.linspace(0, 1, N)], 1),
    )
    cols = motion_history_image(Ts, 1.7, 1.585)
    kp = np.zeros((NUM_KEYPOINTS, 3))
    kp[:, 1] = np.linspace(0.6, -0.9, NUM_KEYPOINTS)
    snaps = [
        side_view_snapshot(
            t, kp, 0.95, np.array([0, 0.65, 0.1]), np.array([0, 0, 1.0]), np.array([0, 1.0, 0])
        )
        for t in (0.0, 1.0)
    ]
    fig = mhi_figure(cols, np.arange(N) / 30.0, snaps, title="test", figsize_in=(8.0, 5.0), dpi=50)
    out = save_figure(fig, tmp_path / "sub" / "f.png")
    image = imread(out)
    assert image.shape[:2] == (250, 400)
    assert image[..., :3].std() > 0.05
    assert sorted(p.name for p in out.parent.iterdir()) == ["f.png"]


def test_save_figure_failure_leaves_no_file(tmp_path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure()
    with pytest.raises(ValueError):
        save_figure(fig, tmp_path / "bad.notaformat")
    assert list(tmp_path.iterdir()) == []
