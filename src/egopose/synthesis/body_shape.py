"""Body shapes: one subject's anthropometric sizes and clothing fit, and seeded banks of them.

Design (the ranges and their sources: docs/body_model.md). :class:`BodyShape` holds named
anthropometric sizes for the 1.70 m reference body (scaled by ``body.height_m / 1.70`` when
the body model poses it, :func:`~egopose.synthesis.body_model.build_primitives`), plus clothing
looseness that thickens sleeves, trousers and the top; every field is validated against
:data:`SHAPE_RANGES_M`. :func:`sample_body_shape` draws a plausible adult from a latent girth
(build / BMI-like, shared by all girths), a shoulder-vs-hip factor and per-dimension noise;
:func:`body_shape_bank` draws a seeded bank of clearly different bodies (any two differ by at
least ``min_separation`` of some dimension's range). Builds use a bank of
:attr:`SynthConfig.num_body_shapes <egopose.synthesis.config.SynthConfig>` bodies (190 by
default, the number of person meshes the paper renders).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from types import MappingProxyType

import numpy as np

__all__ = ["SHAPE_RANGES_M", "BodyShape", "body_shape_bank", "sample_body_shape"]

# Anthropometric ranges for the 1.70 m reference body, metres (docs/body_model.md has sources).
SHAPE_RANGES_M: MappingProxyType[str, tuple[float, float]] = MappingProxyType(
    {
        "chest_half_width_m": (0.135, 0.185),
        "chest_half_depth_m": (0.095, 0.145),
        "waist_half_width_m": (0.115, 0.180),
        "waist_half_depth_m": (0.085, 0.135),
        "belly_m": (0.0, 0.08),
        "hip_half_width_m": (0.150, 0.200),
        "hip_half_depth_m": (0.095, 0.135),
        "neck_radius_m": (0.050, 0.068),
        "shoulder_radius_m": (0.045, 0.065),
        "upper_arm_radius_m": (0.038, 0.060),
        "forearm_radius_m": (0.032, 0.047),
        "wrist_radius_m": (0.024, 0.032),
        "thigh_radius_m": (0.072, 0.105),
        "knee_radius_m": (0.045, 0.060),
        "calf_radius_m": (0.050, 0.070),
        "ankle_radius_m": (0.032, 0.042),
        "hand_length_m": (0.165, 0.205),
        "hand_half_width_m": (0.038, 0.050),
        "hand_half_thickness_m": (0.014, 0.022),
        "foot_length_m": (0.245, 0.305),
        "foot_half_width_m": (0.043, 0.058),
        "foot_half_height_m": (0.035, 0.055),
        "head_half_width_m": (0.070, 0.082),
        "head_half_length_m": (0.090, 0.102),
        "head_half_height_m": (0.105, 0.120),
        "sleeve_looseness_m": (0.0, 0.030),
        "trouser_looseness_m": (0.0, 0.035),
        "top_looseness_m": (0.0, 0.040),
    }
)

# How much each dimension follows the latent girth (build) and the shoulder-vs-hip factor
# (positive: larger for broad-shouldered, narrow-hipped bodies).
_GIRTH_LOADING = {
    "chest_half_width_m": 0.6,
    "chest_half_depth_m": 0.8,
    "waist_half_width_m": 0.9,
    "waist_half_depth_m": 0.9,
    "belly_m": 1.0,
    "hip_half_width_m": 0.7,
    "hip_half_depth_m": 0.8,
    "neck_radius_m": 0.6,
    "shoulder_radius_m": 0.6,
    "upper_arm_radius_m": 0.8,
    "forearm_radius_m": 0.7,
    "wrist_radius_m": 0.4,
    "thigh_radius_m": 0.8,
    "knee_radius_m": 0.5,
    "calf_radius_m": 0.6,
    "ankle_radius_m": 0.3,
    "hand_half_thickness_m": 0.3,
    "foot_half_width_m": 0.2,
}
_SHOULDER_LOADING = {
    "chest_half_width_m": 0.7,
    "hip_half_width_m": -0.7,
    "neck_radius_m": 0.5,
    "shoulder_radius_m": 0.5,
    "upper_arm_radius_m": 0.4,
    "forearm_radius_m": 0.4,
    "wrist_radius_m": 0.5,
    "hand_length_m": 0.6,
    "hand_half_width_m": 0.6,
    "foot_length_m": 0.6,
    "foot_half_width_m": 0.5,
    "head_half_width_m": 0.3,
}
_LOOSENESS = ("sleeve_looseness_m", "trouser_looseness_m", "top_looseness_m")


@dataclass(frozen=True)
class BodyShape:
    """One subject's body and clothing sizes for the 1.70 m reference body (metres).

    All fields must lie in :data:`SHAPE_RANGES_M` (docs/body_model.md gives the anthropometric
    sources); lengths are scaled by ``height_m / 1.70`` in :func:`build_primitives`.
    ``*_looseness_m`` is added to the radii (and trunk semi-axes) of the parts the garment
    covers: sleeves (arms), trousers (legs and pelvis), top (chest, abdomen, shoulders).
    """

    chest_half_width_m: float = 0.160
    chest_half_depth_m: float = 0.115
    waist_half_width_m: float = 0.140
    waist_half_depth_m: float = 0.105
    belly_m: float = 0.02
    hip_half_width_m: float = 0.172
    hip_half_depth_m: float = 0.112
    neck_radius_m: float = 0.058
    shoulder_radius_m: float = 0.055
    upper_arm_radius_m: float = 0.047
    forearm_radius_m: float = 0.039
    wrist_radius_m: float = 0.028
    thigh_radius_m: float = 0.086
    knee_radius_m: float = 0.052
    calf_radius_m: float = 0.059
    ankle_radius_m: float = 0.036
    hand_length_m: float = 0.184
    hand_half_width_m: float = 0.043
    hand_half_thickness_m: float = 0.017
    foot_length_m: float = 0.270
    foot_half_width_m: float = 0.049
    foot_half_height_m: float = 0.044
    head_half_width_m: float = 0.076
    head_half_length_m: float = 0.096
    head_half_height_m: float = 0.112
    sleeve_looseness_m: float = 0.005
    trouser_looseness_m: float = 0.008
    top_looseness_m: float = 0.01

    def __post_init__(self) -> None:
        for name, (lo, hi) in SHAPE_RANGES_M.items():
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value)):
                raise ValueError(f"BodyShape.{name} must be a finite number, got {value!r}")
            if not lo - 1e-12 <= value <= hi + 1e-12:
                raise ValueError(f"BodyShape.{name}={value} is outside [{lo}, {hi}] m")

    def as_vector(self) -> np.ndarray:
        """All fields in declaration order, each scaled to ``[0, 1]`` over its range."""
        out = []
        for f in fields(self):
            lo, hi = SHAPE_RANGES_M[f.name]
            out.append((getattr(self, f.name) - lo) / (hi - lo))
        return np.asarray(out)

    def to_dict(self) -> dict[str, float]:
        """JSON-ready ``{field: value}``."""
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}


def sample_body_shape(rng: np.random.Generator) -> BodyShape:
    """Draw one plausible adult body (and its clothing fit) for the 1.70 m reference body.

    Each dimension sits at a fraction ``q`` of its range, ``q = 0.5 + 0.2 (g·girth + s·sex +
    0.7·noise)`` clipped to ``[0, 1]``, with ``girth ~ N(0, 1)`` shared by all girths (so thick
    arms go with a thick trunk), ``sex ~ U(-1, 1)`` the shoulder-vs-hip factor and independent
    per-dimension noise. ``belly_m`` follows the girth above average only. Clothing looseness is
    uniform over its range (tight to loose), independently per garment.

    Args:
        rng: the generator; the same state gives the same body.
    """
    girth = float(np.clip(rng.standard_normal(), -2.5, 2.5))
    sex = float(rng.uniform(-1.0, 1.0))
    values: dict[str, float] = {}
    for name, (lo, hi) in SHAPE_RANGES_M.items():
        if name in _LOOSENESS:
            values[name] = float(rng.uniform(lo, hi))
            continue
        noise = float(rng.standard_normal())
        if name == "belly_m":
            z = 1.4 * max(girth, 0.0) - 1.2 + 0.5 * noise
        else:
            z = _GIRTH_LOADING.get(name, 0.0) * girth + _SHOULDER_LOADING.get(name, 0.0) * sex
            z += 0.7 * noise
        q = float(np.clip(0.5 + 0.2 * z, 0.0, 1.0))
        values[name] = lo + q * (hi - lo)
    return BodyShape(**values)


def body_shape_bank(
    n: int = 190, seed: int = 0, *, min_separation: float = 0.15, max_tries: int = 100_000
) -> list[BodyShape]:
    """``n`` seeded, clearly different bodies (the paper renders 190 person meshes).

    Candidates from :func:`sample_body_shape` are kept when they differ from every kept body by
    at least ``min_separation`` of the range in some dimension (L-inf distance of
    :meth:`BodyShape.as_vector`).

    Args:
        n: number of bodies (>= 1).
        seed: seed of the bank; the same seed gives the same bank.
        min_separation: required normalised L-inf distance between any two bodies, in [0, 1).
        max_tries: candidates drawn before giving up.

    Raises:
        ValueError: bad arguments, or ``n`` bodies could not be separated within ``max_tries``.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    if not 0.0 <= min_separation < 1.0:
        raise ValueError(f"min_separation must be in [0, 1), got {min_separation}")
    rng = np.random.default_rng(seed)
    bank: list[BodyShape] = []
    vectors: list[np.ndarray] = []
    for _ in range(max_tries):
        shape = sample_body_shape(rng)
        v = shape.as_vector()
        if vectors and np.abs(np.stack(vectors) - v).max(axis=1).min() < min_separation:
            continue
        bank.append(shape)
        vectors.append(v)
        if len(bank) == n:
            return bank
    raise ValueError(
        f"could only separate {len(bank)} of n={n} bodies by min_separation={min_separation} "
        f"in {max_tries} tries"
    )
