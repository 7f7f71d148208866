"""Mirroring: the motion history sign pattern against a mirrored trajectory, the keypoint, head
vector, pixel and camera-frame fields against each other, and involution."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from egopose.camera import FisheyeCamera
from egopose.features import mhi_windows, motion_history_image, with_attitude
from egopose.geometry import axis_angle_matrix, invert_transform, make_transform
from egopose.skeleton.keypoints import KEYPOINTS
from egopose.training.augment import (
    MHI_MIRROR_SIGNS,
    MIRRORED_KEYPOINT_ORDER,
    mirror_flags,
    mirror_image,
    mirror_keypoints,
    mirror_label_map,
    mirror_mhi,
    mirror_trajectory,
    mirror_uv,
    mirror_vectors,
)


def random_trajectory(rng: np.random.Generator, n: int) -> np.ndarray:
    """A wandering camera 1.4-1.7 m above the floor with random head rotations."""
    rotvecs = np.cumsum(rng.normal(scale=0.08, size=(n, 3)), axis=0)
    pos = np.cumsum(rng.normal(scale=0.03, size=(n, 3)), axis=0)
    pos[:, 1] = 1.55 + 0.1 * np.sin(np.arange(n) / 5.0)
    return np.stack(
        [make_transform(axis_angle_matrix(r), p) for r, p in zip(rotvecs, pos, strict=True)]
    )


def test_sign_pattern_is_the_derived_one() -> None:
    expected = [1, -1, -1, -1, 1, 1, -1, 1, 1, -1, 1, 1, 1, -1, 1, 1]
    np.testing.assert_array_equal(MHI_MIRROR_SIGNS, expected)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_mirror_of_attitude_windows_equals_windows_of_mirrored_trajectory(seed: int) -> None:
    Ts = random_trajectory(np.random.default_rng(seed), 40)
    windows = [
        with_attitude(mhi_windows(motion_history_image(T, 1.7, 1.585), 30), T)
        for T in (Ts, mirror_trajectory(Ts))
    ]
    assert windows[0].shape == (40, 16, 30)
    np.testing.assert_allclose(mirror_mhi(windows[0]), windows[1], atol=1e-9)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_mirror_mhi_equals_mhi_of_mirrored_trajectory(seed: int) -> None:
    Ts = random_trajectory(np.random.default_rng(seed), 25)
    mirrored = mirror_trajectory(Ts)
    # The mirrored poses are proper rigid transforms (right-handed).
    np.testing.assert_allclose(np.linalg.det(mirrored[:, :3, :3]), 1.0, atol=1e-12)
    mhi = motion_history_image(Ts, 1.7, 1.585)
    mhi_of_mirror = motion_history_image(mirrored, 1.7, 1.585)
    np.testing.assert_allclose(mirror_mhi(mhi), mhi_of_mirror, atol=1e-12)
    # Not trivially symmetric: the mirror really changes the image.
    assert np.abs(mhi_of_mirror - mhi).max() > 1e-3


def test_keypoint_order_swaps_names_and_is_an_involution() -> None:
    for k, j in enumerate(MIRRORED_KEYPOINT_ORDER):
        a, b = KEYPOINTS[k], KEYPOINTS[j]
        assert a.replace("left_", "X").replace("right_", "left_").replace("X", "right_") == b
    assert tuple(MIRRORED_KEYPOINT_ORDER[j] for j in MIRRORED_KEYPOINT_ORDER) == tuple(range(17))
    kp = np.random.default_rng(0).normal(size=(4, 17, 3))
    np.testing.assert_array_equal(mirror_keypoints(mirror_keypoints(kp)), kp)
    m = mirror_keypoints(kp)
    li, ri = KEYPOINTS.index("left_wrist"), KEYPOINTS.index("right_wrist")
    np.testing.assert_array_equal(m[:, li], kp[:, ri] * [-1, 1, 1])


def test_mirror_is_consistent_between_body_frame_camera_frame_and_pixels() -> None:
    """Build a camera from (f, u) and a position in the body frame, project the keypoints; then
    mirror the body-frame quantities, rebuild the camera from the mirrored f, u (right-handed)
    and project again: the result equals the mirrored camera-frame points and pixels."""
    rng = np.random.default_rng(3)
    cam = FisheyeCamera.from_fov(64, 64, fov_deg=180.0)
    kp_body = rng.normal(scale=0.4, size=(17, 3))
    f = np.array([0.3, -0.5, 0.8])
    f /= np.linalg.norm(f)
    u = np.array([0.1, 1.0, 0.4])
    u -= f * (u @ f)
    u /= np.linalg.norm(u)
    c_body = np.array([0.05, 0.75, 0.12])

    def to_cam(kp: np.ndarray, f: np.ndarray, u: np.ndarray, c: np.ndarray) -> np.ndarray:
        R_body_cam = np.stack([np.cross(f, u), -u, f], axis=1)
        return (kp - c) @ R_body_cam  # R^T (p - c) for row vectors

    kp_cam = to_cam(kp_body, f, u, c_body)
    uv, _ = cam.project(kp_cam)
    kp_cam_m = to_cam(
        mirror_keypoints(kp_body), mirror_vectors(f), mirror_vectors(u), c_body * [-1, 1, 1]
    )
    np.testing.assert_allclose(kp_cam_m, mirror_keypoints(kp_cam), atol=1e-12)
    uv_m, _ = cam.project(kp_cam_m)
    np.testing.assert_allclose(uv_m, mirror_uv(uv, cam.cx), atol=1e-9)


def test_image_flip_moves_pixel_u_to_2cx_minus_u() -> None:
    img = np.zeros((5, 8, 3), np.uint8)
    img[2, 1] = 255
    out = mirror_image(img, cx=3.5, channels_last=True)
    assert out[2, 8 - 1 - 1].tolist() == [255, 255, 255] and out.sum() == 3 * 255
    with pytest.raises(ValueError, match="cx=3.0"):
        mirror_image(img, cx=3.0, channels_last=True)
    hands = np.array([[10.0, 4.0], [50.0, 7.0]])  # left, right
    np.testing.assert_allclose(mirror_uv(hands, 31.5), [[13.0, 7.0], [53.0, 4.0]])
    np.testing.assert_array_equal(mirror_flags(np.array([True, False])), [False, True])


def test_label_map_swaps_left_and_right_parts() -> None:
    names = ["background", "head", "left_hand", "right_hand", "left_foot", "right_foot"]
    np.testing.assert_array_equal(mirror_label_map(names), [0, 1, 3, 2, 5, 4])


def test_mirror_matches_a_synthetic_frame(tmp_path: Path) -> None:
    """On a rendered frame: the mirrored camera-frame keypoints project to the mirrored pixels,
    and mirroring the mask keeps it on the mirrored visible keypoints' pixels."""
    from egopose.data import SyntheticDataset
    from egopose.synthesis.config import SynthConfig
    from egopose.synthesis.dataset import build_dataset

    build_dataset(
        ["procedural:1"],
        tmp_path / "ds",
        SynthConfig(image_size=64, max_frames_per_sequence=6, seed=2),
        progress=False,
    )
    ds = SyntheticDataset(tmp_path / "ds", "all", fields=("mask",))
    cam = FisheyeCamera.from_dict(ds.manifest["camera"])
    s = ds[3]
    uv_m, valid = cam.project(mirror_keypoints(s.keypoints_cam_m.astype(np.float64)))
    np.testing.assert_allclose(uv_m[valid], mirror_uv(s.uv, cam.cx)[valid], atol=1e-3)
    mask_m = mirror_image(s.mask, cam.cx, channels_last=False)
    assert mask_m.sum() == s.mask.sum()
    vis = mirror_flags(s.visible)
    pix = np.rint(mirror_uv(s.uv, cam.cx)[vis]).astype(int)
    if len(pix):
        assert mask_m[pix[:, 1], pix[:, 0]].mean() > 0.5
    # Mirroring twice gives the frame back.
    np.testing.assert_array_equal(mirror_image(mask_m, cam.cx, channels_last=False), s.mask)
    T = invert_transform(s.T_world_body.astype(np.float64)) @ s.T_world_cam
    np.testing.assert_allclose(T[:3, 2], s.f_body, atol=1e-4)
