"""The OCamCalib camera: exact round trips, a hand-computed pixel, OCamCalib's own formulas in its
own (row, column, z-backwards) frame, validity, scaling and refused parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.polynomial import polynomial as P

from egopose.camera import OCamCamera

# A published calib_results.txt (1440x1440 fisheye): poly, invpol, centre (row, column, 0-based),
# affine c d e, size (height, width).
POLY = (-2.716972e02, 0.0, -2.741744e-06, 1.840940e-06, -8.024838e-10)
INVPOL = (583.439624, 470.805865, 97.165132, 120.712689, 100.686168, 55.067847, 67.348203,
          15.186683, 1.492255, 84.459767, 105.607698, 48.090642, 7.785426)  # fmt: skip
XC_ROW, YC_COL = 728.648728, 729.090632
C, D, E = 1.001407, -0.000818, 0.000221


def published(fov_deg: float = 200.0) -> OCamCamera:
    return OCamCamera(1440, 1440, YC_COL, XC_ROW, POLY, INVPOL, C, D, E, fov_deg)


def test_pixel_ray_pixel_round_trip_over_the_image_circle() -> None:
    cam = published()
    rng = np.random.default_rng(0)
    uv = rng.uniform(-0.5, 1439.5, size=(20000, 2))
    uv = uv[cam.pixel_valid(uv)]
    assert uv.shape[0] > 10000
    rays = cam.unproject(uv)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=-1), 1.0, atol=1e-12)
    back, valid = cam.project(rays)
    assert valid.all()
    assert np.abs(back - uv).max() <= 1e-6
    # ... and the other way: rays up to fov/2 give pixels whose rays are themselves.
    theta = rng.uniform(0.0, math.radians(99.0), 5000)
    phi = rng.uniform(-math.pi, math.pi, 5000)
    d = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1)
    px, ok = cam.project(2.5 * d)
    assert ok.all()
    assert np.abs(cam.unproject(px) - d).max() <= 1e-9


def test_a_hand_computed_point() -> None:
    # poly z(ρ) = -300 + 1e-3 ρ²; stretch c, d, e. The sensor point m = (80, -60) (column, row)
    # has ρ = 100 and z = -290: its ray is (80, -60, 290) in our frame; its pixel is
    # u = m_x + e m_y + cx = 80 + 1.2 + 400.5, v = d m_x + c m_y + cy = 0.8 - 61.2 + 300.25.
    cam = OCamCamera(800, 600, 400.5, 300.25, (-300.0, 0.0, 1e-3), c=1.02, d=0.01, e=-0.02)
    uv, valid = cam.project(np.array([80.0, -60.0, 290.0]) * 0.37)
    assert bool(valid)
    np.testing.assert_allclose(uv, [481.7, 239.85], atol=1e-9)
    ray = cam.unproject([481.7, 239.85])
    want = np.array([80.0, -60.0, 290.0]) / math.sqrt(80**2 + 60**2 + 290**2)
    np.testing.assert_allclose(ray, want, atol=1e-12)
    # On the axis: the centre; density on the axis is -a0 (u) and -a0·c (v).
    np.testing.assert_allclose(cam.project([0.0, 0.0, 1.0])[0], [400.5, 300.25], atol=1e-12)
    assert cam.pixels_per_radian == pytest.approx((300.0, 306.0))


def _ocamcalib_cam2world(row: np.ndarray, col: np.ndarray) -> np.ndarray:
    """OCamCalib's cam2world, written as its C code does, in its own frame."""
    invdet = 1.0 / (C - D * E)
    xp = invdet * ((row - XC_ROW) - D * (col - YC_COL))
    yp = invdet * (-E * (row - XC_ROW) + C * (col - YC_COL))
    zp = P.polyval(np.hypot(xp, yp), POLY)
    M = np.stack([xp, yp, zp], -1)
    return M / np.linalg.norm(M, axis=-1, keepdims=True)


def _ocamcalib_world2cam(M: np.ndarray) -> np.ndarray:
    """OCamCalib's world2cam (with invpol), in its frame: ``(row, column)``."""
    norm = np.hypot(M[:, 0], M[:, 1])
    rho = P.polyval(np.arctan(M[:, 2] / norm), INVPOL)
    x, y = M[:, 0] / norm * rho, M[:, 1] / norm * rho
    return np.stack([x * C + y * D + XC_ROW, x * E + y + YC_COL], -1)


def test_agrees_with_ocamcalib_in_its_own_frame() -> None:
    """Our (u, v) = (column, row) and (x, y, z) = (y, x, -z) of OCamCalib's: its central ray
    points away from the scene."""
    cam = published()
    rng = np.random.default_rng(1)
    row, col = rng.uniform(100.0, 1340.0, (2, 3000))
    M = _ocamcalib_cam2world(row, col)
    assert np.all(M[np.hypot(row - XC_ROW, col - YC_COL) < 300.0][:, 2] < 0)
    ours = cam.unproject(np.stack([col, row], -1))
    np.testing.assert_allclose(ours, np.stack([M[:, 1], M[:, 0], -M[:, 2]], -1), atol=1e-12)
    # world2cam with the fitted invpol lands within its fit error of our exact projection.
    uv, _ = cam.project(ours)
    rc = _ocamcalib_world2cam(M)
    assert np.abs(uv - rc[:, ::-1]).max() < 0.05
    np.testing.assert_allclose(uv, np.stack([col, row], -1), atol=1e-6)


def test_validity_follows_the_field_of_view_and_the_image() -> None:
    cam = published(fov_deg=180.0)
    edge = math.radians(90.0)
    on, in_, out = (
        np.array([math.sin(t), 0.0, math.cos(t)]) for t in (edge, edge - 1e-3, edge + 1e-3)
    )
    assert cam.project(on)[1] and cam.project(in_)[1] and not cam.project(out)[1]
    assert not cam.project(np.zeros(3))[1]
    # A pixel is valid exactly when its ray is (to round-off at the circle).
    uv = cam.pixel_uv()[::7, ::7]
    _, ray_ok = cam.project(cam.unproject(uv))
    pix_ok = cam.pixel_valid(uv)
    assert 0.4 < pix_ok.mean() < 0.6 and np.mean(ray_ok != pix_ok) < 1e-3
    # The circle's radius is invpol's ρ at t = 0 (θ = 90°), to the fit's accuracy.
    assert cam._rho_fov == pytest.approx(INVPOL[0], abs=0.05)


def test_scaled_keeps_the_pixel_centre_rule() -> None:
    cam = published()
    small = cam.scaled(360, 288)
    rng = np.random.default_rng(2)
    d = rng.normal(size=(500, 3))
    d[:, 2] = np.abs(d[:, 2])
    uv, _ = cam.project(d)
    uv_s, _ = small.project(d)
    s = np.array([360 / 1440, 288 / 1440])
    np.testing.assert_allclose(uv_s, (uv + 0.5) * s - 0.5, atol=1e-8)
    assert OCamCamera.from_dict(small.to_dict()) == small


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"poly": (300.0, 0.0, -1e-3)}, r"poly\[0\] must be < 0 .* negate every coefficient"),
        ({"poly": (-300.0, 0.0, -1e-3)}, r"stops increasing at θ = 42\.\d+° .* < fov_deg/2"),
        ({"poly": (-300.0, 0.0, 1e-4)}, r"only reaches it at twice the image's size at θ = 73"),
        ({"poly": "abc"}, r"poly must be a list of numbers"),
        ({"poly": (-300.0, None)}, r"poly\[1\] must be a number"),
        ({"c": 0.0}, r"positive determinant"),
        ({"invpol": (250.0, 150.0)}, r"invpol disagrees with poly by .* px"),
        ({"fov_deg": 400.0}, r"fov_deg must be in \(0, 360\)"),
        ({"width": 0}, r"width must be a positive integer"),
    ],
)
def test_bad_parameters_are_refused_by_name(kwargs: dict, match: str) -> None:
    base = {"width": 640, "height": 480, "cx": 320.0, "cy": 240.0, "poly": [-300.0, 0.0, 1e-3]}
    with pytest.raises(ValueError, match=match):
        OCamCamera.from_dict({**base, **kwargs})
