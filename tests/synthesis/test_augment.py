"""Tests for egopose.synthesis.augment: determinism, invariants and each step's effect, measured."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from jaxtyping import TypeCheckError

from egopose.camera import FisheyeCamera
from egopose.synthesis.augment import AugmentConfig, photometric_augment

CAM = FisheyeCamera.from_fov(64, 64, 180.0)
VALID = CAM.valid_mask()
OFF = AugmentConfig.identity()

# Under the jaxtyping import hook (pytest --jaxtyping-packages) a wrong type or shape is caught at
# the call (TypeCheckError, naming the parameter) before the function's own ValueError.
REJECTED = (ValueError, TypeCheckError)


def frames(b: int = 4, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = rng.uniform(0.05, 0.95, size=(b, 64, 64, 3)).astype(np.float32)
    return np.where(VALID[None, :, :, None], img, 0.0).astype(np.float32)


def grey(value: float, b: int = 2) -> np.ndarray:
    return np.where(VALID[None, :, :, None], np.float32(value), 0.0).astype(np.float32) * np.ones(
        (b, 1, 1, 3), np.float32
    )


def test_deterministic_and_keeps_shape_dtype_range_and_black_outside() -> None:
    x = frames()
    a = photometric_augment(x, np.random.default_rng(1))
    b = photometric_augment(x, np.random.default_rng(1))
    c = photometric_augment(x, np.random.default_rng(2))
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).mean() > 0.01
    assert isinstance(a, np.ndarray) and a.shape == x.shape and a.dtype == np.float32
    assert a.min() >= 0.0 and a.max() <= 1.0
    assert np.all(a[:, ~VALID] == 0.0)
    assert np.abs(a - x)[:, VALID].mean() > 0.01  # it did change the image inside
    # torch in, torch out, same values; float64 stays float64.
    t = photometric_augment(torch.from_numpy(x), np.random.default_rng(1))
    assert isinstance(t, torch.Tensor) and t.dtype == torch.float32
    np.testing.assert_allclose(t.numpy(), a, atol=1e-6)
    d = photometric_augment(x.astype(np.float64), np.random.default_rng(1))
    assert d.dtype == np.float64 and np.all(d[:, ~VALID] == 0.0)


def test_identity_config_is_the_identity() -> None:
    x = frames()
    np.testing.assert_array_equal(photometric_augment(x, np.random.default_rng(0), OFF), x)


def test_exposure_one_stop_doubles() -> None:
    cfg = dataclasses.replace(OFF, exposure_stops=(1.0, 1.0))
    out = photometric_augment(grey(0.2), np.random.default_rng(0), cfg)
    np.testing.assert_allclose(out[:, VALID], 0.4, atol=1e-6)
    # Clipped at 1.
    out = photometric_augment(grey(0.7), np.random.default_rng(0), cfg)
    np.testing.assert_allclose(out[:, VALID], 1.0, atol=1e-6)


def test_gamma_and_saturation_reference_values() -> None:
    cfg = dataclasses.replace(OFF, gamma=(2.0, 2.0))
    out = photometric_augment(grey(0.5), np.random.default_rng(0), cfg)
    np.testing.assert_allclose(out[:, VALID], 0.25, atol=1e-6)
    colour = np.where(VALID[None, :, :, None], np.array([0.8, 0.4, 0.2], np.float32), 0.0)
    colour = colour.astype(np.float32)
    out = photometric_augment(
        colour, np.random.default_rng(0), dataclasses.replace(OFF, saturation=(0.0, 0.0))
    )
    luma = 0.299 * 0.8 + 0.587 * 0.4 + 0.114 * 0.2
    np.testing.assert_allclose(out[:, VALID], luma, atol=1e-6)


@pytest.mark.parametrize("gamma", [0.2, 0.8, 1.25, 5.0])
def test_gamma_floors_dark_pixels_below_one_millionth_not_at_zero(gamma: float) -> None:
    # Zeros inside the circle would take cv2.pow's slow path: they come out as 2^-20 (0 in 8
    # bits), while all other values are those of the plain power. (A pixel
    # black in all three channels stays 0: no pixel here is.)
    x = frames(2)
    dark = np.tile(np.float32([0.0, 1e-9, 1e-4, 1.0]), x[:, VALID].size // 4)
    x[:, VALID] *= dark.reshape(x[:, VALID].shape)
    cfg = dataclasses.replace(OFF, gamma=(gamma, gamma))
    out = photometric_augment(x, np.random.default_rng(0), cfg)
    plain = np.power(x.astype(np.float64), gamma)
    inside = out[:, VALID]
    assert inside.min() == pytest.approx(2.0**-20, rel=1e-5)
    assert np.all(out[:, ~VALID] == 0.0)
    floored = plain[:, VALID] < 2.0**-20
    assert floored.mean() > 0.2  # the zeros (and 1e-9 for γ >= 0.8) were floored
    assert np.all(np.rint(255 * inside[floored]) == 0)  # black in 8 bits, as before
    np.testing.assert_allclose(inside[~floored], plain[:, VALID][~floored], rtol=2e-6)


def test_noise_std_matches_the_read_noise() -> None:
    cfg = dataclasses.replace(OFF, read_noise_std=(0.02, 0.02))
    out = photometric_augment(grey(0.5, b=4), np.random.default_rng(0), cfg)
    resid = out[:, VALID] - 0.5
    assert resid.std() == pytest.approx(0.02, rel=0.05)
    assert abs(resid.mean()) < 1e-3
    assert np.all(out[:, ~VALID] == 0.0)
    # Shot noise grows with the signal: std = shot · sqrt(x).
    cfg = dataclasses.replace(OFF, shot_noise=(0.04, 0.04))
    lo = photometric_augment(grey(0.1, b=4), np.random.default_rng(0), cfg)[:, VALID] - 0.1
    hi = photometric_augment(grey(0.8, b=4), np.random.default_rng(0), cfg)[:, VALID] - 0.8
    assert lo.std() == pytest.approx(0.04 * np.sqrt(0.1), rel=0.07)
    assert hi.std() == pytest.approx(0.04 * np.sqrt(0.8), rel=0.07)


def test_blur_smooths_and_preserves_the_mean() -> None:
    cfg = dataclasses.replace(OFF, blur_prob=1.0, blur_sigma_px=(1.0, 1.0))
    x = frames()
    out = photometric_augment(x, np.random.default_rng(0), cfg)
    inner = np.zeros_like(VALID)
    inner[16:48, 16:48] = True  # well inside the circle: no edge effects
    # White noise of variance s² through a unit Gaussian (σ = 1 px) keeps s² / (4π σ²).
    ratio = out[:, inner].var() / x[:, inner].var()
    assert ratio == pytest.approx(1.0 / (4.0 * np.pi), rel=0.15)
    assert out[:, inner].mean() == pytest.approx(x[:, inner].mean(), abs=5e-3)


def test_vignetting_darkens_the_rim() -> None:
    cfg = dataclasses.replace(OFF, vignetting=(0.5, 0.5))
    out = photometric_augment(grey(0.8), np.random.default_rng(0), cfg)[0, ..., 0]
    assert out[31, 31] == pytest.approx(0.8, abs=0.01)
    # Column 2 on the middle row: ρ = (31.5 - 2) / 32.
    rho = (31.5 - 2.0) / 32.0
    assert out[31, 2] == pytest.approx(0.8 * (1 - 0.5 * (rho**2 + (0.5 / 32) ** 2)), abs=1e-4)


def test_contrast_pivots_about_the_mean_inside_the_circle() -> None:
    x = grey(0.4)
    x[:, :32] *= 0.5  # upper half 0.2, lower half 0.4
    cfg = dataclasses.replace(OFF, contrast=(2.0, 2.0))
    out = photometric_augment(x, np.random.default_rng(0), cfg)
    mean = x[0][VALID].mean()
    np.testing.assert_allclose(
        out[:, VALID], np.clip(mean + 2.0 * (x[:, VALID] - mean), 0, 1), atol=1e-5
    )
    assert np.all(out[:, ~VALID] == 0.0)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("gamma", (1.2, 0.9)),
        ("gamma", (0.0, 1.0)),
        ("exposure_stops", (-5.0, 0.0)),
        ("blur_prob", 1.5),
        ("white_balance", -0.1),
        ("vignetting", (0.0, 2.0)),
        ("read_noise_std", (0.1,)),
    ],
)
def test_config_validation_names_the_field(field: str, value: object) -> None:
    with pytest.raises(REJECTED, match=field):
        AugmentConfig(**{field: value})


def test_rejects_bad_images() -> None:
    with pytest.raises(REJECTED, match="images"):
        photometric_augment(np.zeros((4, 64, 64), np.float32), np.random.default_rng(0))
    with pytest.raises(REJECTED, match="images"):
        photometric_augment(np.zeros((1, 8, 8, 3), np.uint8), np.random.default_rng(0))
