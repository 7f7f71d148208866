"""The ``egopose infer`` pictures: the frame overlay, the world-to-pixel skeleton, Fig. 11."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

from egopose.camera.fisheye import FisheyeCamera
from egopose.geometry import make_transform
from egopose.skeleton.keypoints import KEYPOINTS, NUM_KEYPOINTS, keypoint_index
from egopose.viz.infer import overlay_frame, skeleton_uv, trajectory_figure
from egopose.viz.io import save_figure

H = W = 256
GREY = 100
PANEL_BG = 24  # the body panel's background grey
SCALE = H / 2.1  # px per metre in the body panel: 1.1 m above the hips, 1.0 m below
HIP_ROW = 1.1 * SCALE - 0.5
FRONT_CENTRE = W + (H // 2 - 1) / 2
SIDE_CENTRE = W + H // 2 + (H - H // 2 - 1) / 2

STANDING = {
    "head": (0.0, 0.72, 0.05),
    "neck": (0.0, 0.55, 0.0),
    "spine": (0.0, 0.2, 0.0),
    "left_shoulder": (0.18, 0.5, 0.0),
    "left_elbow": (0.3, 0.25, 0.0),
    "left_wrist": (0.35, 0.0, 0.05),
    "right_shoulder": (-0.18, 0.5, 0.0),
    "right_elbow": (-0.3, 0.25, 0.0),
    "right_wrist": (-0.35, 0.0, 0.05),
    "left_hip": (0.1, 0.0, 0.0),
    "left_knee": (0.11, -0.45, 0.03),
    "left_ankle": (0.11, -0.85, 0.0),
    "left_toe": (0.11, -0.9, 0.15),
    "right_hip": (-0.1, 0.0, 0.0),
    "right_knee": (-0.11, -0.45, 0.03),
    "right_ankle": (-0.11, -0.85, 0.0),
    "right_toe": (-0.11, -0.9, 0.15),
}


def _standing() -> np.ndarray:
    return np.array([STANDING[name] for name in KEYPOINTS], dtype=np.float64)


def _grey_image() -> np.ndarray:
    return np.full((H, W, 3), GREY, dtype=np.uint8)


def _is_blue(px: np.ndarray) -> bool:
    """The left-side colour: strongly blue."""
    r, _, b = (int(v) for v in px)
    return b > 200 and r < 100


def _blue_near(img: np.ndarray, row: float, col: float) -> bool:
    """A left-side pixel within one row of ``(row, col)`` (lines are anti-aliased)."""
    r, c = int(round(row)), int(round(col))
    return any(_is_blue(img[k, c]) for k in (r - 1, r, r + 1))


def _only(names: dict[str, tuple[float, ...]], dim: int) -> np.ndarray:
    pts = np.full((NUM_KEYPOINTS, dim), np.nan)
    for name, value in names.items():
        pts[keypoint_index(name)] = value
    return pts


def test_shape_dtype_and_input_untouched() -> None:
    img = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)
    before = img.copy()
    mask = np.ones((64, 64), dtype=bool)
    uv = np.random.default_rng(1).uniform(20, 230, (NUM_KEYPOINTS, 2))
    out = overlay_frame(img, mask=mask, uv=uv, keypoints_body_m=_standing(), text="frame 3")
    assert out.shape == (H, W + H, 3)
    assert out.dtype == np.uint8
    np.testing.assert_array_equal(img, before)
    assert not np.shares_memory(out, img)


def test_non_square_frame_gets_square_panel() -> None:
    out = overlay_frame(np.zeros((120, 200, 3), dtype=np.uint8), keypoints_body_m=_standing())
    assert out.shape == (120, 320, 3)


def test_mask_tints_inside_and_leaves_outside() -> None:
    img = _grey_image()
    mask = np.zeros((64, 64), dtype=bool)
    mask[40:56, 8:24] = True  # rows 160..223, columns 32..95 at 256 px
    out = overlay_frame(img, mask=mask)[:, :W]
    tinted = np.rint(0.55 * GREY + 0.45 * np.array([255, 80, 40])).astype(np.uint8)
    np.testing.assert_array_equal(out[190, 60], tinted)
    np.testing.assert_array_equal(out[160, 32], tinted)
    np.testing.assert_array_equal(out[223, 95], tinted)
    np.testing.assert_array_equal(out[159, 60], img[159, 60])  # nearest, sampled at centres
    np.testing.assert_array_equal(out[190, 96], img[190, 96])
    full = np.zeros((H, W), dtype=bool)
    full[160:224, 32:96] = True
    below_text = np.s_[40:, :]
    np.testing.assert_array_equal(
        out[below_text][~full[below_text]], img[below_text][~full[below_text]]
    )
    assert (out[below_text][full[below_text]] == tinted).all()


def test_mask_at_higher_resolution() -> None:
    mask = np.zeros((512, 512), dtype=bool)
    mask[256:, 256:] = True
    out = overlay_frame(_grey_image(), mask=mask)[:, :W]
    assert (out[128:, 128:] != GREY).any(axis=-1).all()
    assert (out[40:128, :] == GREY).all()
    assert (out[128:, :128] == GREY).all()


def test_bone_drawn_between_valid_points() -> None:
    uv = _only({"left_shoulder": (60.0, 100.0), "left_elbow": (140.0, 100.0)}, 2)
    out = overlay_frame(_grey_image(), uv=uv)
    assert _is_blue(out[100, 100])
    assert (out[100, 100] != GREY).all()
    assert (out[180:, :W] == GREY).all()  # nothing else drawn in the frame's lower part

    valid = np.ones(NUM_KEYPOINTS, dtype=bool)
    valid[keypoint_index("left_elbow")] = False
    out = overlay_frame(_grey_image(), uv=uv, uv_valid=valid)
    np.testing.assert_array_equal(out[100, 100], [GREY] * 3)
    assert _is_blue(out[100, 60])  # the shoulder's dot is still drawn
    np.testing.assert_array_equal(out[100, 140], [GREY] * 3)


def test_nan_uv_is_not_drawn() -> None:
    uv = _only({"left_shoulder": (60.0, 100.0)}, 2)  # the elbow stays NaN
    valid = np.ones(NUM_KEYPOINTS, dtype=bool)
    out = overlay_frame(_grey_image(), uv=uv, uv_valid=valid)
    np.testing.assert_array_equal(out[100, 100], [GREY] * 3)
    assert _is_blue(out[100, 60])
    all_nan = overlay_frame(_grey_image(), uv=np.full((NUM_KEYPOINTS, 2), np.nan))
    assert (all_nan[40:, :W] == GREY).all()
    far = overlay_frame(_grey_image(), uv=np.full((NUM_KEYPOINTS, 2), 1e30))
    assert (far[40:, :W] == GREY).all()


def test_status_and_text_are_written_top_left() -> None:
    out = overlay_frame(_grey_image(), status="tracking_lost", text="frame 12")[:, :W]
    assert (out[:12, :60] != GREY).any()
    assert (out[16:28, :50] != GREY).any()  # the second line
    assert (out[40:] == GREY).all()


def test_front_view_puts_the_wearers_left_on_the_viewers_right() -> None:
    kp = _only({"left_elbow": (0.3, 0.3, 0.0), "left_wrist": (0.45, 0.3, 0.0)}, 3)
    panel = overlay_frame(_grey_image(), keypoints_body_m=kp)
    row = HIP_ROW - 0.3 * SCALE
    assert _blue_near(panel, row, FRONT_CENTRE + 0.4 * SCALE)
    mirrored = panel[int(row) - 1 : int(row) + 3, int(round(FRONT_CENTRE - 0.4 * SCALE))]
    assert (mirrored == PANEL_BG).all()
    band = panel[30 : H - 30, W : W + H // 2]
    cols = np.flatnonzero([any(_is_blue(px) for px in band[:, c]) for c in range(band.shape[1])])
    assert cols.size > 0 and cols.min() + W > FRONT_CENTRE + 20


def test_side_view_puts_forward_to_the_right() -> None:
    kp = _only({"left_ankle": (0.0, -0.5, 0.2), "left_toe": (0.0, -0.5, 0.4)}, 3)
    panel = overlay_frame(_grey_image(), keypoints_body_m=kp)
    row = HIP_ROW + 0.5 * SCALE
    assert _blue_near(panel, row, SIDE_CENTRE + 0.3 * SCALE)
    behind = panel[int(row) - 1 : int(row) + 3, int(round(SIDE_CENTRE - 0.3 * SCALE))]
    assert (behind == PANEL_BG).all()
    # the front view sees both points at x = 0, on its centre line
    assert _blue_near(panel, row, FRONT_CENTRE)


def test_facing_arrow_points_forward_in_the_side_view() -> None:
    kp = _standing()
    head = kp[keypoint_index("head")]
    f = np.array([0.0, 0.0, 1.0])
    panel = overlay_frame(_grey_image(), keypoints_body_m=kp, f_body=f)
    row = int(round(HIP_ROW - head[1] * SCALE))
    col = int(round(SIDE_CENTRE + (head[2] + 0.15) * SCALE))  # halfway along the 0.3 m arrow
    r, g, b = (int(v) for v in panel[row, col])
    assert r > 150 and g < 100 and b < 100
    behind = int(round(SIDE_CENTRE + (head[2] - 0.15) * SCALE))
    np.testing.assert_array_equal(panel[row, behind], [PANEL_BG] * 3)


def test_no_pose_panel() -> None:
    none = overlay_frame(_grey_image(), keypoints_body_m=None)
    nan = overlay_frame(_grey_image(), keypoints_body_m=np.full((NUM_KEYPOINTS, 3), np.nan))
    np.testing.assert_array_equal(none, nan)
    panel = none[:, W:]
    assert (panel[H // 2 - 12 : H // 2 + 4] > 200).all(axis=-1).sum() > 20  # the white words
    assert (panel[: H // 2 - 20] == PANEL_BG).all()
    posed = overlay_frame(_grey_image(), keypoints_body_m=_standing())[:, W:]
    assert sum(_is_blue(px) for px in posed.reshape(-1, 3)) > 100


def test_overlay_is_fast() -> None:
    rng = np.random.default_rng(2)
    img = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    mask = rng.random((64, 64)) > 0.5
    uv = rng.uniform(0, 255, (NUM_KEYPOINTS, 2))
    kw = {"mask": mask, "uv": uv, "keypoints_body_m": _standing(), "text": "frame 1"}
    kw |= {"f_body": np.array([0.0, -0.3, 0.95]), "u_body": np.array([0.0, 0.95, 0.3])}
    overlay_frame(img, **kw)
    times = []
    for _ in range(20):
        start = time.process_time()  # CPU time: the other test worker shares the cores
        overlay_frame(img, **kw)
        times.append(time.process_time() - start)
    assert np.median(times) < 0.020


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q * np.linalg.det(q)


def test_skeleton_uv_round_trip() -> None:
    rng = np.random.default_rng(3)
    camera = FisheyeCamera.from_fov(256, 256, 180.0)
    radius = rng.uniform(0, 115, NUM_KEYPOINTS)
    angle = rng.uniform(0, 2 * np.pi, NUM_KEYPOINTS)
    uv_true = np.array([127.5, 127.5]) + radius[:, None] * np.stack(
        [np.cos(angle), np.sin(angle)], axis=1
    )
    p_cam = np.asarray(camera.unproject(uv_true))  # unit rays: 1 m along each
    R, t = _random_rotation(rng), rng.normal(size=3)
    assert np.isclose(np.linalg.det(R), 1.0)
    T_world_cam = make_transform(R, t)
    p_world = p_cam @ R.T + t
    uv, valid = skeleton_uv(p_world, T_world_cam, camera)
    assert uv.shape == (NUM_KEYPOINTS, 2) and valid.shape == (NUM_KEYPOINTS,)
    assert valid.all()
    np.testing.assert_allclose(uv, uv_true, atol=1e-6)

    p_world[4] = np.nan
    p_world[7] = t + R @ np.array([0.0, 0.2, -1.0])  # behind the 180° lens
    uv, valid = skeleton_uv(p_world, T_world_cam, camera)
    assert not valid[4] and not valid[7]
    assert valid.sum() == NUM_KEYPOINTS - 2
    np.testing.assert_allclose(uv[valid], uv_true[valid], atol=1e-6)


def _walk(N: int, fps: float = 10.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    times = np.arange(N) / fps
    cams = np.stack([0.5 * times, np.full(N, 1.6), np.sin(times)], axis=1)
    body = _standing() + np.array([0.0, 0.95, 0.0])
    kps = body[None] + (cams * [1.0, 0.0, 1.0])[:, None]
    return cams, kps, times


def _skeletons(ax: object) -> int:
    return sum(c.get_gid() == "skeleton" for c in ax.collections)  # type: ignore[attr-defined]


@pytest.mark.parametrize(
    ("invalid", "every_s", "expected"),
    [
        (slice(0, 0), 1.0, 10),  # t = 0, 1, ..., 9
        (slice(10, 20), 1.0, 9),  # t = 1.0..1.9 missing: t = 0, 2, 3, ..., 9
        (slice(0, 0), 2.5, 4),  # t = 0, 2.5, 5, 7.5
        (slice(0, 5), 1.0, 10),  # starts at t = 0.5, then 1.5, ..., 9.5
    ],
)
def test_trajectory_figure_counts_skeletons(invalid: slice, every_s: float, expected: int) -> None:
    cams, kps, times = _walk(100)
    valid = np.ones(100, dtype=bool)
    valid[invalid] = False
    kps[invalid] = np.nan
    fig = trajectory_figure(cams, kps, valid, times, every_s=every_s, title="walk")
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 2
    assert [ax.name for ax in fig.axes] == ["3d", "rectilinear"]
    assert [_skeletons(ax) for ax in fig.axes] == [expected, expected]
    top = fig.axes[1]
    assert top.get_ylim()[0] > top.get_ylim()[1]  # +z down the page: seen from above
    assert sum(c.get_gid() == "path" for c in top.collections) == 1


def test_trajectory_figure_one_frame_and_no_pose(tmp_path: Path) -> None:
    cams, kps, times = _walk(1)
    fig = trajectory_figure(cams, kps, np.ones(1, dtype=bool), times)
    assert [_skeletons(ax) for ax in fig.axes] == [1, 1]
    assert save_figure(fig, tmp_path / "one.png").stat().st_size > 1000

    cams, kps, times = _walk(30)
    fig = trajectory_figure(cams, np.full_like(kps, np.nan), np.zeros(30, dtype=bool), times)
    assert [_skeletons(ax) for ax in fig.axes] == [0, 0]
    assert "no valid pose" in fig.get_suptitle()
    assert save_figure(fig, tmp_path / "none.png").stat().st_size > 1000

    # flagged valid but all NaN counts as no pose
    fig = trajectory_figure(cams, np.full_like(kps, np.nan), np.ones(30, dtype=bool), times)
    assert [_skeletons(ax) for ax in fig.axes] == [0, 0]


def test_trajectory_figure_rejects_bad_shapes() -> None:
    cams, kps, times = _walk(5)
    with pytest.raises(ValueError, match="shapes"):
        trajectory_figure(cams, kps[:4], np.ones(5, dtype=bool), times)
    with pytest.raises(ValueError, match="every_s"):
        trajectory_figure(cams, kps, np.ones(5, dtype=bool), times, every_s=0.0)
