"""Photometric augmentation of composited fisheye frames (seeded, batched).

The design is described in ``docs/appearance.md``; images are ``(B, H, W, 3)`` float RGB in
``[0, 1]``, channels last (docs/conventions.md).

Design
------
One frozen :class:`AugmentConfig` holds the ranges; :func:`photometric_augment` draws one set
of parameters per image from a numpy generator, so the same generator state gives the same
output. The steps follow the imaging chain:

1. **blur** (defocus / motion, with probability ``blur_prob``): a Gaussian of random sigma;
2. **vignetting**: gain ``1 − v · ρ²`` with ``ρ`` the distance from the image centre over
   ``min(H, W)/2`` (the fisheye circle's radius for the default camera);
3. **colour**: exposure ``2^stops`` and white balance (per-channel gains), contrast about the
   image's mean grey (over the non-black pixels), saturation about each pixel's grey. All four
   are affine in RGB, so they are composed into one 3×4 matrix and applied in one pass;
4. **sensor noise**: Gaussian with variance ``read² + shot² · x`` (read + shot noise);
5. **gamma** ``x^γ`` on the image clamped to ``[2^(−20/γ), 1]``, so ``x^γ ≥ 2⁻²⁰`` (about
   ``1e-6``, 0 in 8 bits): not to 0, because ``cv2.pow`` is ~1.6x slower on SIMD vectors
   holding a zero (and takes another path for their other values, up to 5 ulps apart).

Pixels that are exactly black (0 in all three channels) in the input stay exactly 0: that is
the region outside a fisheye's image circle (see ``composite``), which a real sensor reads as
black up to its dark noise. (An exactly black pixel inside the circle stays black too.)

Speed: the per-pixel work runs in numpy/OpenCV (SIMD, no per-op dispatch), about 1 ms per
256×256 frame on one core; torch's CPU kernels were several times slower here. Torch tensors
are accepted and returned (CPU tensors without a copy; other devices go through the CPU).
The Gaussian noise is a run of a fixed standard-normal field (:func:`_noise_field`, 2²⁰
values for a 256×256 image, generated once per process from a constant seed) starting at an
offset drawn from ``rng`` (one of ~850 000): drawing fresh normals would cost more than all
other steps together, and the result stays a deterministic function of the seed.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np
import torch
from jaxtyping import Float
from torch import Tensor

__all__ = ["AugmentConfig", "photometric_augment"]

# Luma weights (ITU-R BT.601) for the grey that saturation and contrast pivot about.
_LUMA = (0.299, 0.587, 0.114)
# The gamma's least output (step 5): its input is clamped to this ** (1 / γ), not to 0.
_GAMMA_OUT_FLOOR = 2.0**-20


def _range(name: str, value: object, lo: float, hi: float) -> tuple[float, float]:
    if isinstance(value, tuple | list) and len(value) == 2:
        a, b = (float(v) for v in value)
        if lo <= a <= b <= hi:
            return (a, b)
    raise ValueError(f"{name} must be (lo, hi) with {lo} <= lo <= hi <= {hi}, got {value!r}")


@dataclass(frozen=True)
class AugmentConfig:
    """Ranges of the photometric augmentation, each drawn uniformly per image.

    Attributes:
        exposure_stops: ``(lo, hi)`` exposure change in stops (gain ``2^stops``), in ``[-3, 3]``.
        white_balance: max relative deviation of each channel's gain, ``[0, 0.5]``.
        contrast: ``(lo, hi)`` contrast factor about the image's mean grey, in ``[0, 3]``.
        saturation: ``(lo, hi)`` saturation factor (0 = grey), in ``[0, 3]``.
        gamma: ``(lo, hi)`` exponent, in ``[0.2, 5]``.
        blur_prob: probability that an image is blurred, ``[0, 1]``.
        blur_sigma_px: ``(lo, hi)`` Gaussian blur sigma (pixels), in ``[0, 5]``.
        vignetting: ``(lo, hi)`` relative light loss at the circle's rim, in ``[0, 1]``.
        read_noise_std: ``(lo, hi)`` read-noise standard deviation, in ``[0, 0.5]``.
        shot_noise: ``(lo, hi)`` shot-noise scale (std ``shot · √x``), in ``[0, 0.5]``.
    """

    exposure_stops: tuple[float, float] = (-0.7, 0.5)
    white_balance: float = 0.08
    contrast: tuple[float, float] = (0.8, 1.2)
    saturation: tuple[float, float] = (0.7, 1.3)
    gamma: tuple[float, float] = (0.8, 1.25)
    blur_prob: float = 0.3
    blur_sigma_px: tuple[float, float] = (0.3, 1.2)
    vignetting: tuple[float, float] = (0.0, 0.4)
    read_noise_std: tuple[float, float] = (0.0, 0.015)
    shot_noise: tuple[float, float] = (0.0, 0.03)

    def __post_init__(self) -> None:
        set_ = functools.partial(object.__setattr__, self)
        set_("exposure_stops", _range("exposure_stops", self.exposure_stops, -3.0, 3.0))
        set_("contrast", _range("contrast", self.contrast, 0.0, 3.0))
        set_("saturation", _range("saturation", self.saturation, 0.0, 3.0))
        set_("gamma", _range("gamma", self.gamma, 0.2, 5.0))
        set_("blur_sigma_px", _range("blur_sigma_px", self.blur_sigma_px, 0.0, 5.0))
        set_("vignetting", _range("vignetting", self.vignetting, 0.0, 1.0))
        set_("read_noise_std", _range("read_noise_std", self.read_noise_std, 0.0, 0.5))
        set_("shot_noise", _range("shot_noise", self.shot_noise, 0.0, 0.5))
        for name, hi in (("white_balance", 0.5), ("blur_prob", 1.0)):
            v = float(getattr(self, name))
            if not 0.0 <= v <= hi:
                raise ValueError(f"{name} must be in [0, {hi}], got {getattr(self, name)!r}")
            set_(name, v)

    @classmethod
    def identity(cls) -> AugmentConfig:
        """A config that leaves images unchanged (up to float round-off)."""
        return cls(
            exposure_stops=(0.0, 0.0),
            white_balance=0.0,
            contrast=(1.0, 1.0),
            saturation=(1.0, 1.0),
            gamma=(1.0, 1.0),
            blur_prob=0.0,
            vignetting=(0.0, 0.0),
            read_noise_std=(0.0, 0.0),
            shot_noise=(0.0, 0.0),
        )


@functools.lru_cache(maxsize=4)
def _noise_field(size: int) -> np.ndarray:
    """A fixed flat float32 standard-normal field of ``size`` values (constant seed, read-only).

    An image's noise is the contiguous run ``field[offset : offset + H·W·3]`` (no copy).
    """
    field = np.random.default_rng(0x5EED).standard_normal(size, dtype=np.float32)
    field.setflags(write=False)
    return field


@functools.lru_cache(maxsize=8)
def _rho2(h: int, w: int) -> np.ndarray:
    """``ρ²`` per pixel ``(H, W, 3)`` float32: squared distance from the centre / ``(min/2)²``."""
    yy = (np.arange(h, dtype=np.float32) - (h - 1) / 2.0) ** 2
    xx = (np.arange(w, dtype=np.float32) - (w - 1) / 2.0) ** 2
    rho2 = (yy[:, None] + xx[None, :]) / np.float32((min(h, w) / 2.0) ** 2)
    out = np.repeat(rho2[..., None], 3, axis=-1)
    out.setflags(write=False)
    return out


def _colour_matrix(
    gain_rgb: np.ndarray, contrast: float, saturation: float, mean_rgb: np.ndarray
) -> np.ndarray:
    """3×4 affine map: channel gains, then contrast about the mean grey, then saturation."""
    luma = np.asarray(_LUMA)
    G = np.diag(gain_rgb)
    mean_grey = float(luma @ (G @ mean_rgb))
    S = saturation * np.eye(3) + (1.0 - saturation) * np.outer(np.ones(3), luma)
    linear = S @ (contrast * G)
    offset = S @ np.full(3, (1.0 - contrast) * mean_grey)
    return np.concatenate([linear, offset[:, None]], axis=1).astype(np.float32)


def photometric_augment(
    images: Float[Tensor, "b h w 3"] | Float[np.ndarray, "b h w 3"],
    rng: np.random.Generator,
    config: AugmentConfig = AugmentConfig(),
) -> Float[Tensor, "b h w 3"] | Float[np.ndarray, "b h w 3"]:
    """Random blur, vignetting, exposure, white balance, contrast, saturation, noise and gamma.

    Args:
        images: ``(B, H, W, 3)`` float RGB in ``[0, 1]`` (torch or numpy; values outside are
            clamped first).
        rng: the only source of randomness (same state, same output).
        config: the ranges.

    Returns:
        Same shape, dtype, array type (and torch device) as ``images``, values in ``[0, 1]``;
        input pixels that are 0 in all channels (outside the fisheye circle) stay exactly 0.
        Computed in float32.
    """
    device = images.device if isinstance(images, Tensor) else None
    x = images.detach().cpu().numpy() if isinstance(images, Tensor) else np.asarray(images)
    if x.ndim != 4 or x.shape[-1] != 3 or not np.issubdtype(x.dtype, np.floating):
        raise ValueError(f"images must be float (B, H, W, 3), got {x.shape} {x.dtype}")
    b, h, w = int(x.shape[0]), int(x.shape[1]), int(x.shape[2])
    c = config

    # All per-image parameters first, in a fixed order (the stream does not depend on content).
    blurred = rng.uniform(size=b) < c.blur_prob
    sigma = np.where(blurred, rng.uniform(*c.blur_sigma_px, size=b), 0.0)
    vignette = rng.uniform(*c.vignetting, size=b)
    gain = 2.0 ** rng.uniform(*c.exposure_stops, size=b)
    wb = 1.0 + rng.uniform(-c.white_balance, c.white_balance, size=(b, 3))
    contrast = rng.uniform(*c.contrast, size=b)
    saturation = rng.uniform(*c.saturation, size=b)
    read = rng.uniform(*c.read_noise_std, size=b)
    shot = rng.uniform(*c.shot_noise, size=b)
    gamma = rng.uniform(*c.gamma, size=b)
    n_noise = h * w * 3
    n_field = max(1 << 20, 4 * n_noise)
    noise_offset = rng.integers(0, n_field - n_noise + 1, size=b)

    out = np.empty((b, h, w, 3), dtype=np.float32)
    ones = np.ones((1, 3), dtype=np.float32)
    # Every step writes into one of three scratch images (no allocation, no page faults):
    # ``img`` is the current image, ``tmp`` and ``spare`` the others.
    img, tmp, spare = (np.empty((h, w, 3), dtype=np.float32) for _ in range(3))
    grey = np.empty((h, w), dtype=np.float32)
    for i in range(b):
        np.clip(x[i], 0.0, 1.0, out=img, dtype=np.float32)
        lit = cv2.transform(img, ones, dst=grey) != 0  # not all channels 0 (values are >= 0)
        if sigma[i] > 0:
            cv2.GaussianBlur(img, (0, 0), float(sigma[i]), dst=tmp, borderType=cv2.BORDER_REPLICATE)
            img, tmp = tmp, img
        if vignette[i] > 0:
            cv2.multiply(img, _rho2(h, w), dst=tmp)
            cv2.scaleAdd(tmp, -float(vignette[i]), img, dst=spare)
            img, spare = spare, img
        gain_rgb = gain[i] * wb[i]
        if contrast[i] != 1.0 or saturation[i] != 1.0 or np.any(gain_rgb != 1.0):
            mean_rgb = np.zeros(3)
            if contrast[i] != 1.0:  # mean over the non-black input pixels
                n_inside = max(int(np.count_nonzero(lit)), 1)
                mean_rgb = np.array(cv2.sumElems(img)[:3]) / n_inside
            M = _colour_matrix(gain_rgb, float(contrast[i]), float(saturation[i]), mean_rgb)
            cv2.transform(img, M, dst=tmp)
            img, tmp = tmp, img
        if read[i] > 0 or shot[i] > 0:
            np.clip(img, 0.0, 1.0, out=img)
            start = int(noise_offset[i])
            field = _noise_field(n_field)[start : start + n_noise].reshape(h, w, 3)
            cv2.addWeighted(img, float(shot[i] ** 2), img, 0.0, float(read[i] ** 2), dst=tmp)
            cv2.sqrt(tmp, dst=tmp)
            cv2.multiply(tmp, field, dst=tmp)
            cv2.add(img, tmp, dst=spare)
            img, spare = spare, img
        # Clamped to [2^(-20/γ), 1] rather than [0, 1] (step 5 of the module's docstring).
        floor = np.float32(_GAMMA_OUT_FLOOR ** (1.0 / gamma[i]) if gamma[i] != 1.0 else 0.0)
        np.clip(img, floor, 1.0, out=img)
        if gamma[i] != 1.0:
            cv2.pow(img, float(gamma[i]), dst=tmp)
            img, tmp = tmp, img
        # Black input pixels stay 0: copy only the lit ones into the zeroed output (a masked
        # copy, several times faster than numpy's boolean assignment).
        out[i].fill(0.0)
        cv2.bitwise_and(img, img, dst=out[i], mask=lit.view(np.uint8))
    result = out.astype(x.dtype, copy=False)
    if device is not None:
        return torch.from_numpy(result).to(device)
    return result
