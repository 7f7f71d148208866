"""Tests for egopose.camera.fisheye: reference values (hand and OpenCV), round trips past 90°,
validity, gradients, batch shapes and numpy/torch parity."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import array_shapes
from jaxtyping import TypeCheckError

from egopose.camera import (
    FisheyeCamera,
    equidistant_project,
    equidistant_unproject,
    kb_distort,
    kb_distort_theta,
    kb_undistort,
    kb_undistort_theta,
    ray_theta,
)

# A realistic OpenCV fisheye calibration (θ < 90°) and a strongly distorted 200° lens whose
# polynomial still increases up to 100°.
K_OPENCV_LIKE = (-0.013, 0.021, -0.0097, 0.0018)
K_STRONG = (0.05, -0.01, 0.002, -0.0003)

CAMERAS = {
    "default_180": FisheyeCamera.from_fov(),
    "equidistant_200": FisheyeCamera.from_fov(256, 256, fov_deg=200.0),
    "kb_200": FisheyeCamera.from_fov(256, 256, fov_deg=200.0, k=K_STRONG),
    "kb_180_anisotropic": FisheyeCamera(
        width=320, height=300, fx=98.0, fy=93.5, cx=161.2, cy=148.7, k=K_OPENCV_LIKE
    ),
}


def rays_from_angles(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    s = np.sin(theta)
    return np.stack([s * np.cos(phi), s * np.sin(phi), np.cos(theta)], axis=-1)


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between vectors, accurate for tiny angles (atan2 of cross and dot)."""
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


def sample_rays(cam: FisheyeCamera, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Rays with θ in [0, fov/2] (endpoints included, plus (90°, 100°] where the FOV allows)."""
    rng = np.random.default_rng(seed)
    theta = rng.uniform(0.0, cam.half_fov_rad, n)
    extra = [0.0, 1e-9, 1e-4, cam.half_fov_rad]
    if cam.half_fov_rad > math.pi / 2:
        extra += list(np.linspace(math.radians(90.001), cam.half_fov_rad, 20))
    theta = np.concatenate([theta, extra])
    phi = rng.uniform(-math.pi, math.pi, theta.shape)
    return rays_from_angles(theta, phi), theta


# ---- reference values ----------------------------------------------------------------------


def test_default_camera_intrinsics():
    cam = FisheyeCamera.from_fov()
    assert (cam.width, cam.height, cam.fov_deg, cam.k) == (256, 256, 180.0, (0.0,) * 4)
    assert cam.fx == cam.fy == pytest.approx(128.0 / (math.pi / 2), rel=1e-15)
    assert cam.fx == pytest.approx(81.48733086305042, rel=1e-14)
    assert (cam.cx, cam.cy) == (127.5, 127.5)


def test_default_camera_maps_theta_90_to_border_circle():
    cam = FisheyeCamera.from_fov()
    phi = np.linspace(-math.pi, math.pi, 73)
    uv, valid = cam.project(rays_from_angles(np.full_like(phi, math.pi / 2), phi))
    radius = np.linalg.norm(uv - [cam.cx, cam.cy], axis=-1)
    np.testing.assert_allclose(radius, 128.0, atol=1e-9)
    assert valid.all()
    # The circle touches the border exactly: the rightmost and bottom points are W-0.5, H-0.5.
    uv_right, _ = cam.project(np.array([1.0, 0.0, 0.0]))
    uv_down, _ = cam.project(np.array([0.0, 1.0, 0.0]))
    np.testing.assert_allclose(uv_right, [255.5, 127.5], atol=1e-12)
    np.testing.assert_allclose(uv_down, [127.5, 255.5], atol=1e-12)


def test_equidistant_hand_values():
    cam = FisheyeCamera.from_fov()
    # θ = 60°, φ = 30°: r = 128 · (60/90) px; u = 127.5 + r cos 30°, v = 127.5 + r sin 30°.
    ray = rays_from_angles(np.radians(60.0), np.radians(30.0))
    uv, valid = cam.project(2.5 * ray)
    np.testing.assert_allclose(uv, [201.40083446, 170.16666667], atol=1e-8)
    assert valid
    # 200° lens, θ = 95° towards -x (behind the image plane): r = 128 · 95/100 px.
    cam200 = FisheyeCamera.from_fov(256, 256, fov_deg=200.0)
    uv, valid = cam200.project(rays_from_angles(np.radians(95.0), np.pi))
    np.testing.assert_allclose(uv, [5.9, 127.5], atol=1e-9)
    assert valid
    # On the optical axis: the principal point.
    uv, valid = cam.project(np.array([0.0, 0.0, 3.0]))
    np.testing.assert_allclose(uv, [127.5, 127.5], atol=0)
    assert valid


def test_projection_is_distance_invariant():
    rays, _ = sample_rays(CAMERAS["kb_200"], 50, seed=1)
    cam = CAMERAS["kb_200"]
    uv1, _ = cam.project(rays)
    uv2, _ = cam.project(rays * np.geomspace(1e-3, 1e3, len(rays))[:, None])
    np.testing.assert_allclose(uv1, uv2, atol=1e-9)


@pytest.mark.parametrize("name", ["kb_180_anisotropic", "default_180"])
def test_project_matches_opencv_fisheye(name):
    cam = CAMERAS[name]
    rng = np.random.default_rng(7)
    theta = rng.uniform(0.0, math.radians(89.0), 200)
    phi = rng.uniform(-math.pi, math.pi, 200)
    points = rays_from_angles(theta, phi) * rng.uniform(0.1, 10.0, (200, 1))
    K, D = cam.to_opencv()
    expected, _ = cv2.fisheye.projectPoints(
        points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D.reshape(4, 1)
    )
    uv, valid = cam.project(points)
    np.testing.assert_allclose(uv, expected.reshape(-1, 2), atol=1e-8)
    assert valid.all()


def test_unproject_matches_opencv_fisheye():
    cam = CAMERAS["kb_180_anisotropic"]
    rng = np.random.default_rng(8)
    rays = rays_from_angles(rng.uniform(0, math.radians(85.0), 100), rng.uniform(-3, 3, 100))
    uv, _ = cam.project(rays)
    K, D = cam.to_opencv()
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    xy = cv2.fisheye.undistortPoints(uv.reshape(-1, 1, 2), K, D, criteria=criteria)
    ours = cam.unproject(uv)
    np.testing.assert_allclose(ours[:, :2] / ours[:, 2:], xy.reshape(-1, 2), rtol=1e-7, atol=1e-9)


# ---- round trips ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(CAMERAS))
def test_unproject_project_round_trip_rays(name):
    cam = CAMERAS[name]
    rays, theta = sample_rays(cam, 500, seed=2)
    uv, valid = cam.project(rays)
    back = cam.unproject(uv)
    np.testing.assert_allclose(np.linalg.norm(back, axis=-1), 1.0, atol=1e-14)
    assert angle_between(back, rays).max() < 1e-9
    np.testing.assert_allclose(ray_theta(back), theta, atol=1e-9)
    inside = cam.pixel_valid(uv)
    np.testing.assert_array_equal(valid, inside)
    assert valid[theta <= cam.half_fov_rad - 1e-9].mean() > 0.9  # circle (mostly) in the image


@pytest.mark.parametrize("name", list(CAMERAS))
def test_project_unproject_round_trip_pixels(name):
    cam = CAMERAS[name]
    rng = np.random.default_rng(3)
    uv = rng.uniform(-0.5, [cam.width - 0.5, cam.height - 0.5], (2000, 2))
    uv = uv[cam.pixel_valid(uv)]
    assert len(uv) > 1000
    back, valid = cam.project(cam.unproject(uv))
    np.testing.assert_allclose(back, uv, atol=1e-6)
    assert np.abs(back - uv).max() < 1e-9
    assert valid.all()


def test_round_trip_past_90_degrees_with_distortion():
    cam = CAMERAS["kb_200"]
    theta = np.linspace(math.radians(90.0), math.radians(100.0), 101)[1:]
    phi = np.linspace(0.0, 2 * math.pi, 100)
    rays = rays_from_angles(theta, phi)
    assert (rays[:, 2] < 0).all()  # behind the image plane
    uv, valid = cam.project(rays)
    assert valid.all()
    # The image radius grows with θ past 90° (no fold-over): θ_d(θ) · f, monotone.
    radius = np.linalg.norm(uv - [cam.cx, cam.cy], axis=-1)
    assert np.all(np.diff(radius) > 0)
    np.testing.assert_allclose(radius, cam.fx * kb_distort_theta(theta, K_STRONG), atol=1e-9)
    assert angle_between(cam.unproject(uv), rays).max() < 1e-9


def test_newton_inverse_converges_to_1e_12():
    theta = np.linspace(0.0, math.radians(100.0), 2001)
    for k in (K_STRONG, K_OPENCV_LIKE, (0.0, 0.0, 0.0, 0.0), (-0.1, 0.01, 0.0, 0.0)):
        theta_d = kb_distort_theta(theta, k)
        solved = kb_undistort_theta(theta_d, k)
        assert np.abs(solved - theta).max() < 1e-12, k
        assert np.abs(kb_distort_theta(solved, k) - theta_d).max() < 1e-12, k
    rng = np.random.default_rng(4)
    m = rng.normal(size=(500, 2))
    m *= (rng.uniform(0, math.radians(100.0), 500) / np.linalg.norm(m, axis=-1))[:, None]
    np.testing.assert_allclose(kb_undistort(kb_distort(m, K_STRONG), K_STRONG), m, atol=1e-12)


# ---- validity ------------------------------------------------------------------------------


def test_valid_false_behind_fov_and_at_origin():
    cam = FisheyeCamera.from_fov()
    theta = np.radians([0.0, 45.0, 89.99, 90.0, 90.01, 120.0, 180.0])
    _, valid = cam.project(rays_from_angles(theta, np.full_like(theta, 0.3)))
    np.testing.assert_array_equal(valid, [True, True, True, True, False, False, False])
    _, valid = cam.project(np.zeros((2, 3)))
    assert not valid.any()
    _, valid = cam.project(np.array([0.0, 0.0, -1.0]))
    assert not valid


def test_valid_false_outside_image_rectangle():
    # 200° lens on a 256×192 image: the circle (radius 128 px) is cut at the top and bottom.
    cam = FisheyeCamera.from_fov(256, 192, fov_deg=200.0)
    rays = rays_from_angles(
        np.radians([95.0, 95.0, 60.0, 60.0]), np.radians([0.0, 90.0, 90.0, -90])
    )
    uv, valid = cam.project(rays)
    np.testing.assert_allclose(uv[1], [127.5, 95.5 + 121.6], atol=1e-9)  # v = 217.1 > 191.5
    np.testing.assert_array_equal(valid, [True, False, True, True])
    assert not cam.pixel_valid(np.array([127.5, 200.0]))
    assert not cam.pixel_valid(np.array([-0.6, 95.5]))
    assert cam.pixel_valid(np.array([-0.5, 95.5]))


def test_valid_mask_is_the_image_circle():
    cam = FisheyeCamera.from_fov()
    uv = cam.pixel_uv()
    assert uv.shape == (256, 256, 2)
    np.testing.assert_array_equal(uv[3, 5], [5.0, 3.0])
    radius = np.linalg.norm(uv - [127.5, 127.5], axis=-1)
    mask = cam.valid_mask()
    np.testing.assert_array_equal(mask, radius <= 128.0)
    assert mask.sum() == 51468  # ≈ π · 128² = 51471.9 pixel centres
    assert not mask[0, 0] and mask[127, 0] and mask[128, 255]


def test_pixel_rays_and_theta_of_pixels():
    for cam in (CAMERAS["default_180"], CAMERAS["kb_200"]):
        rays = cam.pixel_rays()
        assert rays.shape == (cam.height, cam.width, 3)
        np.testing.assert_allclose(np.linalg.norm(rays, axis=-1), 1.0, atol=1e-14)
        theta = cam.theta_of_pixels()
        mask = cam.valid_mask()
        np.testing.assert_allclose(theta[mask], ray_theta(rays)[mask], atol=1e-10)
        np.testing.assert_array_equal(mask, theta <= cam.half_fov_rad)
        uv, valid = cam.project(rays)
        np.testing.assert_allclose(uv[mask], cam.pixel_uv()[mask], atol=1e-9)
        np.testing.assert_array_equal(valid, mask)
    cam = CAMERAS["default_180"]
    radius = np.linalg.norm(cam.pixel_uv() - [cam.cx, cam.cy], axis=-1)
    np.testing.assert_allclose(cam.theta_of_pixels(), radius / cam.fx, atol=1e-12)


# ---- gradients -----------------------------------------------------------------------------


GRAD_POINTS = torch.tensor(
    [
        [0.3, -0.2, 1.0],  # generic
        [0.0, 0.0, 1.0],  # on the optical axis
        [1e-5, -2e-5, 0.7],  # series branch near the axis
        [2e-3, 1e-3, 1.0],  # just off the series branch
        [0.9, 0.4, -0.15],  # θ ≈ 99°, behind the image plane
        [1.0, 0.0, 0.0],  # θ = 90°
    ],
    dtype=torch.float64,
)


@pytest.mark.parametrize("name", ["equidistant_200", "kb_200"])
def test_gradcheck_project(name):
    cam = CAMERAS[name]
    p = GRAD_POINTS.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: cam.project(x)[0], (p,))


@pytest.mark.parametrize("name", ["equidistant_200", "kb_200"])
def test_gradcheck_unproject(name):
    cam = CAMERAS[name]
    uv_far, _ = cam.project(GRAD_POINTS[[0, 4, 5]])
    uv = torch.cat(
        [
            torch.tensor(
                [[cam.cx, cam.cy], [cam.cx + 1e-5, cam.cy - 1e-5], [cam.cx + 0.05, cam.cy]]
            ),
            uv_far,
        ]
    ).to(torch.float64)
    assert torch.autograd.gradcheck(cam.unproject, (uv.requires_grad_(True),))


def test_gradcheck_distortion_coefficients():
    m = torch.tensor([[0.3, -0.4], [0.0, 0.0], [1.2, 1.0]], dtype=torch.float64)
    k = torch.tensor(K_STRONG, dtype=torch.float64, requires_grad=True)
    m_d = kb_distort(m, k).detach()
    assert torch.autograd.gradcheck(lambda kk: kb_undistort(m_d, kk), (k,))
    assert torch.autograd.gradcheck(lambda kk: kb_distort(m, kk), (k,))


def test_jacobian_on_optical_axis_is_focal_length():
    cam = CAMERAS["kb_180_anisotropic"]
    p = torch.tensor([0.0, 0.0, 2.0], dtype=torch.float64)
    J = torch.autograd.functional.jacobian(lambda x: cam.project(x)[0], p)
    expected = torch.tensor(
        [[cam.fx / 2.0, 0.0, 0.0], [0.0, cam.fy / 2.0, 0.0]], dtype=torch.float64
    )
    torch.testing.assert_close(J, expected, atol=1e-12, rtol=0)
    uv = torch.tensor([cam.cx, cam.cy], dtype=torch.float64)
    J = torch.autograd.functional.jacobian(cam.unproject, uv)
    expected = torch.tensor([[1 / cam.fx, 0.0], [0.0, 1 / cam.fy], [0.0, 0.0]], dtype=torch.float64)
    torch.testing.assert_close(J, expected, atol=1e-12, rtol=0)


def test_gradients_finite_everywhere_in_fov():
    cam = CAMERAS["kb_200"]
    rays, _ = sample_rays(cam, 300, seed=5)
    p = torch.tensor(np.concatenate([rays, np.zeros((1, 3))]), requires_grad=True)
    uv, _ = cam.project(p)
    uv.sum().backward()
    assert torch.isfinite(p.grad).all()
    pix = torch.tensor(cam.pixel_uv().reshape(-1, 2), requires_grad=True)
    cam.unproject(pix).sum().backward()
    assert torch.isfinite(pix.grad).all()


# ---- batch shapes and numpy/torch parity ---------------------------------------------------


@settings(max_examples=25, deadline=None)
@given(shape=array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=4), seed=st.integers(0, 99))
def test_any_batch_shape(shape, seed):
    cam = CAMERAS["kb_200"]
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(*shape, 3))
    uv, valid = cam.project(p)
    assert uv.shape == (*shape, 2) and valid.shape == shape
    flat_uv, flat_valid = cam.project(p.reshape(-1, 3))
    np.testing.assert_array_equal(uv.reshape(-1, 2), flat_uv)
    np.testing.assert_array_equal(valid.reshape(-1), flat_valid)
    rays = cam.unproject(uv)
    assert rays.shape == (*shape, 3)
    np.testing.assert_array_equal(rays.reshape(-1, 3), cam.unproject(flat_uv))
    ok = valid.reshape(-1)
    unit = p.reshape(-1, 3)[ok] / np.linalg.norm(p.reshape(-1, 3)[ok], axis=-1, keepdims=True)
    assert np.all(angle_between(rays.reshape(-1, 3)[ok], unit) < 1e-9)
    assert cam.pixel_valid(uv).shape == shape


def test_numpy_torch_parity_and_dtypes():
    cam = CAMERAS["kb_200"]
    rays, _ = sample_rays(cam, 100, seed=6)
    uv_np, valid_np = cam.project(rays)
    assert isinstance(uv_np, np.ndarray) and uv_np.dtype == np.float64 and valid_np.dtype == bool
    uv_t, valid_t = cam.project(torch.from_numpy(rays))
    assert uv_t.dtype == torch.float64 and valid_t.dtype == torch.bool
    np.testing.assert_allclose(uv_t.numpy(), uv_np, atol=1e-12)
    np.testing.assert_array_equal(valid_t.numpy(), valid_np)
    np.testing.assert_allclose(cam.unproject(uv_t).numpy(), cam.unproject(uv_np), atol=1e-12)
    # float32 stays float32 and agrees to float32 precision.
    uv32, _ = cam.project(torch.from_numpy(rays).float())
    assert uv32.dtype == torch.float32 and uv32.device == torch.device("cpu")
    np.testing.assert_allclose(uv32.numpy(), uv_np, atol=2e-4)
    rays32 = cam.unproject(uv32)
    assert rays32.dtype == torch.float32
    assert angle_between(rays32.double().numpy(), rays).max() < 1e-5
    # Lists and integer tensors are accepted.
    uv_list, _ = cam.project([[0, 0, 1]])
    np.testing.assert_allclose(uv_list, [[cam.cx, cam.cy]])
    uv_int, _ = cam.project(torch.tensor([0, 0, 1]))
    assert uv_int.dtype == torch.get_default_dtype()


def test_pure_functions_shape_checks_and_round_trip():
    # Our shape check, or the shape annotation's when the suite runs with the jaxtyping hook.
    with pytest.raises((ValueError, TypeCheckError), match="p_cam"):
        CAMERAS["default_180"].project(np.zeros((4, 2)))
    with pytest.raises((ValueError, TypeCheckError), match="uv"):
        CAMERAS["default_180"].unproject(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="k must hold 4"):
        kb_distort(np.zeros((2, 2)), (0.1, 0.2))
    rays, theta = sample_rays(CAMERAS["equidistant_200"], 50, seed=9)
    m = equidistant_project(rays)
    np.testing.assert_allclose(np.linalg.norm(m, axis=-1), theta, atol=1e-14)
    np.testing.assert_allclose(equidistant_unproject(m), rays, atol=1e-14)


# ---- construction, serialisation, validation -----------------------------------------------


def test_dict_round_trip_is_json():
    for cam in CAMERAS.values():
        data = json.loads(json.dumps(cam.to_dict()))
        assert FisheyeCamera.from_dict(data) == cam
    with pytest.raises(ValueError, match="focal"):
        FisheyeCamera.from_dict({**CAMERAS["default_180"].to_dict(), "focal": 1.0})
    with pytest.raises(ValueError, match="cy"):
        data = CAMERAS["default_180"].to_dict()
        del data["cy"]
        FisheyeCamera.from_dict(data)


def test_from_opencv_round_trip():
    cam = CAMERAS["kb_180_anisotropic"]
    K, D = cam.to_opencv()
    assert FisheyeCamera.from_opencv(K, D.reshape(4, 1), 320, 300, fov_deg=180.0) == cam
    with pytest.raises(ValueError, match="skew"):
        FisheyeCamera.from_opencv(K + np.array([[0, 1.0, 0], [0, 0, 0], [0, 0, 0]]), D, 320, 300)
    with pytest.raises(ValueError, match="D must"):
        FisheyeCamera.from_opencv(K, D[:3], 320, 300)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"width": 0}, "width"),
        ({"height": 2.5}, "height"),
        ({"fx": -1.0}, "fx"),
        ({"fy": float("nan")}, "fy"),
        ({"cx": "centre"}, "cx"),
        ({"k": (0.0, 0.0, 0.0)}, "k"),
        ({"k": (0.0, float("inf"), 0.0, 0.0)}, r"k\[1\]"),
        ({"fov_deg": 360.0}, "fov_deg"),
        ({"k": (-0.5, 0.0, 0.0, 0.0)}, "stops increasing"),  # θ_d'(θ) = 0 at θ ≈ 47°
    ],
)
def test_validation_names_the_bad_field(change, field):
    fields = {**CAMERAS["default_180"].to_dict(), **change}
    with pytest.raises(ValueError, match=field):
        FisheyeCamera.from_dict(fields)
    fields.pop("model")
    fields["k"] = tuple(fields["k"])
    # A value of the wrong type (2.5 for an int) meets the runtime type checker first when the
    # suite runs with the jaxtyping hook; its message names the parameter too.
    with pytest.raises((ValueError, TypeCheckError), match=field):
        FisheyeCamera(**fields)


def test_scaled_follows_pixel_centre_rule():
    cam = FisheyeCamera.from_fov()
    half = cam.scaled(128, 128)
    ref = FisheyeCamera.from_fov(128, 128)
    assert (half.cx, half.cy) == (63.5, 63.5)
    assert half.fx == pytest.approx(ref.fx, rel=1e-15)
    cam = CAMERAS["kb_200"]
    small = cam.scaled(96, 80)
    rays, _ = sample_rays(cam, 100, seed=10)
    uv, _ = cam.project(rays)
    uv_small, _ = small.project(rays)
    np.testing.assert_allclose(uv_small, (uv + 0.5) * [96 / 256, 80 / 256] - 0.5, atol=1e-9)
    assert small.k == cam.k and small.fov_deg == cam.fov_deg


@pytest.mark.parametrize(
    "cam",
    [
        FisheyeCamera.from_fov(128, 128, 180.0),
        FisheyeCamera.from_fov(384, 384, 200.0),
        FisheyeCamera(
            fx=100.0,
            fy=101.0,
            cx=63.2,
            cy=64.1,
            width=128,
            height=128,
            fov_deg=190.0,
            k=(0.02, -0.01, 0.001, 0.0),
        ),  # fmt: skip
    ],
)
def test_project_no_grad_equals_project(cam: FisheyeCamera) -> None:
    """The pose volume's fast path: the same pixels (float32 round-off) and the same validity,
    on the axis, at the origin, behind the camera and past 90 degrees off-axis."""
    p = torch.randn(100_000, 3, generator=torch.Generator().manual_seed(0))
    p[:10] = 0.0  # the origin
    p[10:20, :2] = 0.0  # on the axis, both directions
    p[20:30, :2] = 1e-5  # next to it
    uv, valid = cam.project(p)
    uv2, valid2 = cam.project_no_grad(p)
    assert torch.equal(valid, valid2) and 0.1 < float(valid.float().mean()) < 0.9
    assert float((uv - uv2)[valid].abs().max()) <= 1e-3
