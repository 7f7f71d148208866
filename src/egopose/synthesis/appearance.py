"""Appearance of the rendered wearer: skin, clothing materials and Lambertian shading.

The renderer (:mod:`egopose.synthesis.render`) gives, per pixel, a body-part label, a depth and a
camera-frame normal; this module turns that into an RGB foreground. Geometry conventions (OpenCV
camera frame, pixel centres at integers): ``docs/conventions.md``; the design is described in
``docs/appearance.md``.

Design
------
* An :class:`Appearance` is one dressed person, drawn by :func:`sample_appearance`: four
  :class:`Material` slots (``skin``, ``top``, ``bottom``, ``shoes``) and the garment cut (sleeve
  length, shorts or trousers, barefoot or shod), which decides which body part wears which
  material (:meth:`Appearance.part_material_ids`). Everything is plain numbers, frozen and
  validated, so an appearance can be stored with a sample.
* A material is a procedural pattern (``solid``, ``stripes``, ``checks``, ``noise``) mixing two
  colours, evaluated at a 3D *texture coordinate* per pixel (metres): the render's body-frame
  surface points when it provides ``points_body``; otherwise the camera-frame surface point
  ``ray · depth`` when a camera is given; otherwise the pixel position scaled as if the surface
  were :data:`NOMINAL_SURFACE_DISTANCE_M` away. Patterns are smooth (a sine squashed by a
  sharpness factor, not a step) so they do not alias at 256 px.
* :func:`shade` applies ``albedo · light_rgb · (a + (1 − a) · k · max(0, n · l))`` (ambient
  ``a``, intensity ``k``) with a light
  direction ``l`` drawn per frame (biased towards image-up, where ceilings and the sky are), then
  clamps to ``[0, 1]``. Only foreground pixels are computed (gathered into a flat list), so the
  cost scales with the visible body, and the result is exactly zero on the background.

``shade`` reads only ``mask``, ``labels``, ``normals_cam``, ``depth_m`` and the optional
``points_body`` of the render, so any object with those attributes works (duck typing).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch
from jaxtyping import Bool, Float, UInt8
from torch import Tensor

from egopose.camera import FisheyeCamera
from egopose.synthesis.body_model import PART_NAMES

__all__ = [
    "LEGWEAR",
    "MATERIAL_SLOTS",
    "NOMINAL_SURFACE_DISTANCE_M",
    "PATTERNS",
    "SLEEVES",
    "Appearance",
    "Material",
    "RenderLike",
    "ShadingConfig",
    "sample_appearance",
    "sample_light_dirs",
    "sample_material",
    "sample_skin_rgb",
    "shade",
]

PATTERNS: tuple[str, ...] = ("solid", "stripes", "checks", "noise")
MATERIAL_SLOTS: tuple[str, ...] = ("skin", "top", "bottom", "shoes")
SLEEVES: tuple[str, ...] = ("sleeveless", "short", "long")
LEGWEAR: tuple[str, ...] = ("shorts", "trousers")

# Texture coordinates without depth information: a pixel is taken to be this far away.
NOMINAL_SURFACE_DISTANCE_M = 0.5

# Skin tones (sRGB in [0, 1]) from light to dark; a person's skin is a random blend of two
# neighbours plus a small jitter.
_SKIN_TONES_RGB = np.array(
    [
        [0.96, 0.80, 0.69],
        [0.92, 0.73, 0.60],
        [0.83, 0.62, 0.49],
        [0.70, 0.50, 0.37],
        [0.55, 0.37, 0.26],
        [0.40, 0.26, 0.18],
        [0.27, 0.17, 0.12],
    ]
)
_SLEEVE_PROBS = (0.1, 0.45, 0.45)
_LEGWEAR_PROBS = (0.3, 0.7)
_BAREFOOT_PROB = 0.1
# A stripe/check edge spans about 1/_PATTERN_SHARPNESS of a half period.
_PATTERN_SHARPNESS = 4.0
# The noise pattern's three wavelengths, relative to ``period_m``.
_NOISE_WAVELENGTHS = (1.0, 0.61, 0.37)


class RenderLike(Protocol):
    """What :func:`shade` reads from a render (``egopose.synthesis.render.RenderOutput``)."""

    mask: Bool[Tensor, "b h w"]
    depth_m: Float[Tensor, "b h w"]
    labels: UInt8[Tensor, "b h w"]
    normals_cam: Float[Tensor, "b h w 3"] | None


def _rgb_tuple(name: str, value: Any) -> tuple[float, float, float]:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)) or arr.min() < 0 or arr.max() > 1:
        raise ValueError(f"{name} must be 3 finite values in [0, 1], got {value!r}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def _unit_tuple(name: str, value: Any) -> tuple[float, float, float]:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    norm = float(np.linalg.norm(arr)) if arr.shape == (3,) else 0.0
    if not (math.isfinite(norm) and norm > 0):
        raise ValueError(f"{name} must be a non-zero finite 3-vector, got {value!r}")
    arr = arr / norm
    return (float(arr[0]), float(arr[1]), float(arr[2]))


@dataclass(frozen=True)
class Material:
    """A two-colour procedural pattern in 3D texture space (metres).

    Attributes:
        pattern: one of :data:`PATTERNS`.
        rgb: base colour (sRGB albedo in ``[0, 1]``).
        alt_rgb: second colour of the pattern (unused by ``solid``).
        period_m: stripe/check period, or the longest noise wavelength (m).
        axis: unit direction across the stripes (the first check axis, the first noise wave).
        axis2: second check axis / noise wave (made orthogonal to ``axis``).
        phase: pattern offset in periods, ``[0, 1)``.
    """

    pattern: str
    rgb: tuple[float, float, float]
    alt_rgb: tuple[float, float, float] = (0.0, 0.0, 0.0)
    period_m: float = 0.05
    axis: tuple[float, float, float] = (0.0, 1.0, 0.0)
    axis2: tuple[float, float, float] = (1.0, 0.0, 0.0)
    phase: float = 0.0

    def __post_init__(self) -> None:
        set_ = functools.partial(object.__setattr__, self)
        if self.pattern not in PATTERNS:
            raise ValueError(f"pattern must be one of {PATTERNS}, got {self.pattern!r}")
        set_("rgb", _rgb_tuple("rgb", self.rgb))
        set_("alt_rgb", _rgb_tuple("alt_rgb", self.alt_rgb))
        period = float(self.period_m)
        if not (math.isfinite(period) and period > 0):
            raise ValueError(f"period_m must be > 0 (metres), got {self.period_m!r}")
        set_("period_m", period)
        a = np.array(_unit_tuple("axis", self.axis))
        b = np.array(_unit_tuple("axis2", self.axis2))
        b = b - a * float(a @ b)
        if np.linalg.norm(b) < 1e-6:
            raise ValueError(f"axis2 must not be parallel to axis, got {self.axis2!r}")
        set_("axis", tuple(float(v) for v in a))
        set_("axis2", _unit_tuple("axis2", b))
        phase = float(self.phase)
        if not math.isfinite(phase):
            raise ValueError(f"phase must be finite, got {self.phase!r}")
        set_("phase", phase % 1.0)

    def wave_matrix(self) -> np.ndarray:
        """``(3, 3)`` rows ``axis_k / wavelength_k``: a texture point ``p`` has phases ``W p``."""
        a, b = np.array(self.axis), np.array(self.axis2)
        axes = np.stack([a, b, np.cross(a, b)])
        wavelengths = self.period_m * np.array(
            _NOISE_WAVELENGTHS if self.pattern == "noise" else (1, 1, 1)
        )
        return axes / wavelengths[:, None]


@dataclass(frozen=True)
class Appearance:
    """One dressed person: four materials and the garment cut.

    Attributes:
        skin: material of uncovered parts.
        top: shirt / jacket (torso, and the arms the sleeves cover).
        bottom: trousers / shorts (pelvis, thighs, and the shins for trousers).
        shoes: feet, unless ``barefoot``.
        sleeves: one of :data:`SLEEVES`: ``sleeveless`` bares the arms, ``short`` covers the
            upper arms, ``long`` the forearms too.
        legwear: one of :data:`LEGWEAR`: ``shorts`` bare the shins.
        barefoot: feet in skin instead of ``shoes``.
    """

    skin: Material
    top: Material
    bottom: Material
    shoes: Material
    sleeves: str = "short"
    legwear: str = "trousers"
    barefoot: bool = False

    def __post_init__(self) -> None:
        for slot in MATERIAL_SLOTS:
            if not isinstance(getattr(self, slot), Material):
                raise TypeError(f"{slot} must be a Material, got {type(getattr(self, slot))}")
        if self.sleeves not in SLEEVES:
            raise ValueError(f"sleeves must be one of {SLEEVES}, got {self.sleeves!r}")
        if self.legwear not in LEGWEAR:
            raise ValueError(f"legwear must be one of {LEGWEAR}, got {self.legwear!r}")
        object.__setattr__(self, "barefoot", bool(self.barefoot))

    @property
    def materials(self) -> tuple[Material, ...]:
        """The four materials in :data:`MATERIAL_SLOTS` order."""
        return (self.skin, self.top, self.bottom, self.shoes)

    def part_material_ids(self) -> tuple[int, ...]:
        """Material slot (index into :data:`MATERIAL_SLOTS`) per label of ``PART_NAMES``.

        The background label gets ``-1``.
        """
        skin, top, bottom, shoes = range(4)
        arm_upper = skin if self.sleeves == "sleeveless" else top
        arm_lower = top if self.sleeves == "long" else skin
        shin = bottom if self.legwear == "trousers" else skin
        by_part = {
            "background": -1,
            "head": skin,
            "neck": skin,
            "torso": top,
            "pelvis": bottom,
            "hand": skin,
            "upper_arm": arm_upper,
            "forearm": arm_lower,
            "thigh": bottom,
            "shin": shin,
            "foot": skin if self.barefoot else shoes,
        }
        out = []
        for name in PART_NAMES:
            key = name.removeprefix("left_").removeprefix("right_")
            if key not in by_part:
                raise KeyError(f"no material rule for body part {name!r}")
            out.append(by_part[key])
        return tuple(out)


@dataclass(frozen=True)
class ShadingConfig:
    """Lighting ranges for :func:`shade` (each drawn per frame, uniformly).

    Attributes:
        ambient: ``(lo, hi)`` ambient fraction in ``[0, 1]``.
        intensity: ``(lo, hi)`` diffuse light intensity (``≥ 0``); a surface facing the light
            receives ``ambient + (1 - ambient) · intensity``.
        up_bias: how strongly the light direction leans towards image-up (``-y_cam``): the
            direction is ``normalize(up_bias · (0, -1, 0) + g)`` with ``g`` a standard normal
            3-vector.
        tint: max deviation of the light's per-channel colour from white, ``[0, 0.5]``.
    """

    ambient: tuple[float, float] = (0.25, 0.55)
    intensity: tuple[float, float] = (0.7, 1.1)
    up_bias: float = 1.0
    tint: float = 0.08

    def __post_init__(self) -> None:
        _check_range("ambient", self.ambient, 0.0, 1.0)
        _check_range("intensity", self.intensity, 0.0, math.inf)
        if not (math.isfinite(self.up_bias) and self.up_bias >= 0):
            raise ValueError(f"up_bias must be finite and >= 0, got {self.up_bias!r}")
        if not 0.0 <= self.tint <= 0.5:
            raise ValueError(f"tint must be in [0, 0.5], got {self.tint!r}")


def _check_range(name: str, value: Any, lo: float, hi: float) -> None:
    ok = isinstance(value, tuple) and len(value) == 2
    if ok:
        a, b = (float(v) for v in value)
        ok = math.isfinite(a) and not math.isnan(b) and lo <= a <= b <= hi
    if not ok:
        raise ValueError(
            f"{name} must be a tuple (lo, hi) with {lo} <= lo <= hi <= {hi}, got {value!r}"
        )


# --------------------------------------------------------------------------------------------
# sampling
# --------------------------------------------------------------------------------------------


def sample_skin_rgb(rng: np.random.Generator) -> tuple[float, float, float]:
    """A skin colour: a blend of two neighbouring tones of a light-to-dark palette, jittered."""
    i = int(rng.integers(len(_SKIN_TONES_RGB) - 1))
    w = rng.uniform()
    rgb = (1 - w) * _SKIN_TONES_RGB[i] + w * _SKIN_TONES_RGB[i + 1]
    rgb = rgb * rng.uniform(0.92, 1.05) + rng.normal(0.0, 0.015, size=3)
    return tuple(float(v) for v in np.clip(rgb, 0.0, 1.0))


def _hsv_to_rgb(h: float, s: float, v: float) -> np.ndarray:
    k = (np.array([5.0, 3.0, 1.0]) + h * 6.0) % 6.0
    return v - v * s * np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0)


def _garment_rgb(rng: np.random.Generator) -> np.ndarray:
    # Clothes are often dark or desaturated (black, grey, navy, denim), sometimes vivid.
    kind = rng.uniform()
    if kind < 0.3:
        return _hsv_to_rgb(rng.uniform(), rng.uniform(0.0, 0.15), rng.uniform(0.05, 0.9))
    if kind < 0.45:  # denim / navy
        return _hsv_to_rgb(rng.uniform(0.55, 0.65), rng.uniform(0.3, 0.7), rng.uniform(0.15, 0.6))
    return _hsv_to_rgb(rng.uniform(), rng.uniform(0.2, 0.9), rng.uniform(0.15, 0.95))


def _random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / max(float(np.linalg.norm(v)), 1e-12)


def sample_material(
    rng: np.random.Generator,
    *,
    pattern_probs: tuple[float, float, float, float] = (0.45, 0.2, 0.15, 0.2),
    period_range_m: tuple[float, float] = (0.015, 0.12),
) -> Material:
    """A clothing material: a random colour pair and pattern (weights over :data:`PATTERNS`)."""
    p = np.asarray(pattern_probs, dtype=np.float64)
    if p.shape != (len(PATTERNS),) or p.min() < 0 or not p.sum() > 0:
        raise ValueError(
            f"pattern_probs must be {len(PATTERNS)} weights >= 0, got {pattern_probs!r}"
        )
    pattern = PATTERNS[int(rng.choice(len(PATTERNS), p=p / p.sum()))]
    rgb = _garment_rgb(rng)
    if rng.uniform() < 0.5:  # a lighter/darker shade of the same colour
        alt = np.clip(rgb * rng.uniform(0.4, 1.6) + rng.normal(0, 0.03, 3), 0, 1)
    else:
        alt = _garment_rgb(rng)
    lo, hi = period_range_m
    period = float(np.exp(rng.uniform(math.log(lo), math.log(hi))))
    axis = _random_unit(rng)
    axis2 = np.cross(axis, _random_unit(rng))
    return Material(
        pattern, tuple(rgb), tuple(alt), period, tuple(axis), tuple(axis2), rng.uniform()
    )


def sample_appearance(rng: np.random.Generator) -> Appearance:
    """A random dressed person: skin tone, top, bottom, shoes and the garment cut."""
    skin_rgb = np.array(sample_skin_rgb(rng))
    # Skin gets a faint mottling (a low-contrast noise pattern, a few cm across).
    skin = Material(
        "noise",
        tuple(skin_rgb),
        tuple(np.clip(skin_rgb * rng.uniform(0.88, 0.95), 0, 1)),
        period_m=float(rng.uniform(0.03, 0.08)),
        axis=tuple(_random_unit(rng)),
        axis2=tuple(np.cross(_random_unit(rng), [0.3, 0.5, 0.8])),
        phase=rng.uniform(),
    )
    top = sample_material(rng)
    bottom = sample_material(rng, pattern_probs=(0.6, 0.1, 0.1, 0.2))
    shoes = sample_material(rng, pattern_probs=(0.85, 0.05, 0.0, 0.1), period_range_m=(0.01, 0.04))
    sleeves = SLEEVES[int(rng.choice(len(SLEEVES), p=_SLEEVE_PROBS))]
    legwear = LEGWEAR[int(rng.choice(len(LEGWEAR), p=_LEGWEAR_PROBS))]
    return Appearance(
        skin, top, bottom, shoes, sleeves, legwear, bool(rng.uniform() < _BAREFOOT_PROB)
    )


# --------------------------------------------------------------------------------------------
# shading
# --------------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=8)
def _camera_rays(camera: FisheyeCamera) -> np.ndarray:
    """Unit pixel rays ``(H·W, 3)`` float32 of a camera (cached: the inverse needs Newton steps)."""
    rays = camera.pixel_rays().reshape(-1, 3).astype(np.float32)
    rays.setflags(write=False)
    return rays


def sample_light_dirs(
    rng: np.random.Generator, n: int, config: ShadingConfig = ShadingConfig()
) -> np.ndarray:
    """``(n, 3)`` unit light directions (towards the light) in the camera frame."""
    g = rng.normal(size=(n, 3))
    g[:, 1] -= config.up_bias
    return g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12)


def _pattern_weight(pattern: str, phases: np.ndarray) -> np.ndarray:
    """Mixing weight in ``[0, 1]`` of ``alt_rgb`` from per-pixel phases ``(N, 3)`` (periods)."""
    waves = np.sin(np.float32(2.0 * math.pi) * phases)
    if pattern == "stripes":
        w = waves[:, 0] * np.float32(_PATTERN_SHARPNESS)
    elif pattern == "checks":
        w = waves[:, 0] * waves[:, 1] * np.float32(2.0 * _PATTERN_SHARPNESS)
    else:  # noise: a sum of three incommensurate waves, unsharpened
        w = waves.sum(axis=1) * np.float32(1.0 / 1.5)
    return np.clip(0.5 + 0.5 * w, 0.0, 1.0)


def _numpy(x: Any) -> np.ndarray:
    return x.detach().cpu().numpy() if isinstance(x, Tensor) else np.asarray(x)


def _texture_points(
    render: RenderLike, fg: np.ndarray, camera: FisheyeCamera | None, b: int, h: int, w: int
) -> np.ndarray:
    """Texture coordinates ``(N, 3)`` float32 (m) of the foreground pixels ``fg`` (flat indices)."""
    points_body = getattr(render, "points_body", None)
    if points_body is not None:
        pts = _numpy(points_body)
        if pts.shape != (b, h, w, 3):
            raise ValueError(f"render.points_body must be ({b}, {h}, {w}, 3), got {pts.shape}")
        return pts.reshape(-1, 3)[fg].astype(np.float32)
    pix = fg % (h * w)
    if camera is not None:
        if (camera.height, camera.width) != (h, w):
            raise ValueError(f"camera is {camera.height}x{camera.width} but the render is {h}x{w}")
        depth = _numpy(render.depth_m).reshape(-1)[fg].astype(np.float32)
        return _camera_rays(camera)[pix] * depth[:, None]
    # No depth: the pixel grid as a plane NOMINAL_SURFACE_DISTANCE_M away, for a 180° lens whose
    # image circle spans the width (f = W / π pixels per radian).
    metres_per_px = np.float32(NOMINAL_SURFACE_DISTANCE_M * math.pi / w)
    u = (pix % w).astype(np.float32) - np.float32((w - 1) / 2.0)
    v = (pix // w).astype(np.float32) - np.float32((h - 1) / 2.0)
    return np.stack([u, v, np.zeros_like(u)], axis=1) * metres_per_px


def shade(
    render: RenderLike,
    appearance: Appearance,
    rng: np.random.Generator,
    *,
    camera: FisheyeCamera | None = None,
    config: ShadingConfig = ShadingConfig(),
    light_dirs_cam: Float[np.ndarray, "b 3"] | None = None,
) -> Float[Tensor, "b h w 3"]:
    """Colour a render: textured albedo under ambient + Lambertian light, one light per frame.

    Args:
        render: a ``RenderOutput`` (or anything with ``mask`` (B,H,W) bool, ``labels`` (B,H,W)
            uint8 ``PART_NAMES`` ids, ``normals_cam`` (B,H,W,3), ``depth_m`` (B,H,W), and an
            optional ``points_body`` (B,H,W,3)); torch tensors or numpy arrays.
        appearance: the person's materials and garment cut.
        rng: draws the per-frame light (direction, ambient, intensity, tint).
        camera: when given (and the render has no ``points_body``), textures live on the 3D
            surface points ``ray · depth`` instead of the pixel grid.
        config: lighting ranges.
        light_dirs_cam: ``(B, 3)`` light directions (towards the light, camera frame) to use
            instead of random ones; ambient/intensity/tint are still drawn.

    Returns:
        ``(B, H, W, 3)`` float32 torch tensor, RGB in ``[0, 1]``, exactly 0 where the mask is
        false, on the device of ``render.mask`` (computed with numpy on the CPU: only the
        foreground pixels are touched).
    """
    mask = _numpy(render.mask)
    if mask.ndim != 3 or mask.dtype != np.bool_:
        raise ValueError(f"render.mask must be (B, H, W) bool, got {mask.shape} {mask.dtype}")
    b, h, w = mask.shape
    labels = _numpy(render.labels)
    if getattr(render, "normals_cam", None) is None:
        raise ValueError("render.normals_cam is None: render with normals to shade")
    normals = _numpy(render.normals_cam)
    if labels.shape != (b, h, w):
        raise ValueError(f"render.labels must be ({b}, {h}, {w}), got {labels.shape}")
    if normals.shape != (b, h, w, 3):
        raise ValueError(f"render.normals_cam must be ({b}, {h}, {w}, 3), got {normals.shape}")

    # Per-frame light, drawn first so the stream of draws does not depend on the image content.
    if light_dirs_cam is None:
        light = sample_light_dirs(rng, b, config)
    else:
        light = np.asarray(light_dirs_cam, dtype=np.float64).reshape(b, 3)
        light = light / np.maximum(np.linalg.norm(light, axis=1, keepdims=True), 1e-12)
    ambient = rng.uniform(*config.ambient, size=b)
    intensity = rng.uniform(*config.intensity, size=b)
    light_rgb = 1.0 + rng.uniform(-config.tint, config.tint, size=(b, 3))

    out = np.zeros((b * h * w, 3), dtype=np.float32)
    fg = np.flatnonzero(mask)
    if fg.size:
        label_fg = labels.reshape(-1)[fg].astype(np.intp)
        if int(label_fg.max()) >= len(PART_NAMES):
            raise ValueError(
                f"render.labels holds id {int(label_fg.max())} >= {len(PART_NAMES)} parts"
            )
        material_fg = np.asarray(appearance.part_material_ids())[label_fg]
        pts = _texture_points(render, fg, camera, b, h, w)
        albedo = np.empty((fg.size, 3), dtype=np.float32)
        albedo[:] = appearance.skin.rgb
        for slot, material in enumerate(appearance.materials):
            sel = np.flatnonzero(material_fg == slot)
            if sel.size == 0:
                continue
            rgb = np.asarray(material.rgb, dtype=np.float32)
            if material.pattern == "solid":
                albedo[sel] = rgb
                continue
            alt = np.asarray(material.alt_rgb, dtype=np.float32)
            phases = pts[sel] @ material.wave_matrix().T.astype(np.float32)
            phases += np.float32(material.phase)
            t = _pattern_weight(material.pattern, phases)
            albedo[sel] = rgb + t[:, None] * (alt - rgb)

        frame = fg // (h * w)
        n_fg = normals.reshape(-1, 3)[fg].astype(np.float32)
        ndotl = np.maximum(np.einsum("ij,ij->i", n_fg, light.astype(np.float32)[frame]), 0.0)
        amb = ambient.astype(np.float32)[frame]
        diffuse = (1.0 - amb) * intensity.astype(np.float32)[frame]
        radiance = (amb + diffuse * ndotl)[:, None] * light_rgb.astype(np.float32)[frame]
        out[fg] = np.clip(albedo * radiance, 0.0, 1.0)
    result = torch.from_numpy(out.reshape(b, h, w, 3))
    device = render.mask.device if isinstance(render.mask, Tensor) else None
    return result if device is None or device.type == "cpu" else result.to(device)
