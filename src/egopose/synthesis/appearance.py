"""Appearance of the rendered wearer: skin, clothing materials and the garment cut.

The design is described in ``docs/appearance.md``; :mod:`egopose.synthesis.shading` turns an
appearance and a render into RGB.

Design
------
* An :class:`Appearance` is one dressed person, drawn by :func:`sample_appearance`: four
  :class:`Material` slots (``skin``, ``top``, ``bottom``, ``shoes``) and the garment cut (sleeve
  length, shorts or trousers, barefoot or shod), which decides which body part wears which
  material (:meth:`Appearance.part_material_ids`). Everything is plain numbers, frozen and
  validated, so an appearance can be stored with a sample.
* A material is a procedural pattern (``solid``, ``stripes``, ``checks``, ``noise``) mixing two
  colours, evaluated at a 3D *texture coordinate* per pixel (metres);
  :meth:`Material.wave_matrix` maps a texture point to the pattern's phases.
* Skin tones are a blend of two neighbouring tones of a light-to-dark palette, jittered;
  clothes are often dark or desaturated (black, grey, navy, denim), sometimes vivid.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from egopose.synthesis.primitives import PART_NAMES

__all__ = [
    "LEGWEAR",
    "MATERIAL_SLOTS",
    "PATTERNS",
    "SLEEVES",
    "Appearance",
    "Material",
    "sample_appearance",
    "sample_material",
    "sample_skin_rgb",
]

PATTERNS: tuple[str, ...] = ("solid", "stripes", "checks", "noise")
MATERIAL_SLOTS: tuple[str, ...] = ("skin", "top", "bottom", "shoes")
SLEEVES: tuple[str, ...] = ("sleeveless", "short", "long")
LEGWEAR: tuple[str, ...] = ("shorts", "trousers")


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


# The noise pattern's three wavelengths, relative to ``period_m``.
_NOISE_WAVELENGTHS = (1.0, 0.61, 0.37)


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


# --------------------------------------------------------------------------------------------
# sampling
# --------------------------------------------------------------------------------------------


def sample_skin_rgb(rng: np.random.Generator) -> tuple[float, float, float]:
    """A skin colour: a blend of two neighbouring tones of a light-to-dark palette, jittered."""
    i = int(rng.integers(len(_SKIN_TONES_RGB) - 1))
    w = rng.uniform()
    rgb = (1 - w) * _SKIN_TONES_RGB[i] + w * _SKIN_TONES_RGB[i + 1]
    rgb = rgb * rng.uniform(0.92, 1.05) + rng.normal(0.0, 0.015, size=3)
    r, g, b = (float(v) for v in np.clip(rgb, 0.0, 1.0))
    return r, g, b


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
