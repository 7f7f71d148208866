"""BVH file units: which factor turns a file's lengths into metres.

Design: ``units_to_m`` is taken from a known rig when the file's joint names carry its
signature (CMU's MotionBuilder conversion in ASF units, Bandai Namco in cm) and its body comes
out 0.5-3 m tall, else it is the factor (m, CMU ASF units, inch, cm, mm) that makes the median
standing extent of the body closest to :data:`~egopose.skeleton.height.REFERENCE_HEIGHT_M`
(log scale). The rest pose is not used for the size: Bandai's rest pose lies along +x, so only
posed frames give an upright extent.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from egopose.skeleton.bvh_header import BVHError, BVHInfo
from egopose.skeleton.height import REFERENCE_HEIGHT_M
from egopose.skeleton.types import Skeleton, forward_kinematics

__all__ = ["CMU_UNITS_TO_M", "choose_units", "standing_extent"]

CMU_UNITS_TO_M = 0.056444
"""CMU ASF units to metres (ASF ``length 0.45``: one unit is 1/0.45 inch)."""


# name-set signature -> (units_to_m, rig description)
_KNOWN_RIGS: tuple[tuple[frozenset[str], float, str], ...] = (
    (
        frozenset({"Hips", "LHipJoint", "RHipJoint", "LowerBack"}),
        CMU_UNITS_TO_M,
        "CMU MotionBuilder conversion (ASF units)",
    ),
    (
        frozenset({"joint_Root", "Hips", "UpperLeg_L", "Toes_R"}),
        0.01,
        "Bandai Namco motion dataset (cm)",
    ),
)
_UNIT_CANDIDATES: tuple[tuple[float, str], ...] = (
    (1.0, "m"),
    (CMU_UNITS_TO_M, "CMU ASF units"),
    (0.0254, "inch"),
    (0.01, "cm"),
    (0.001, "mm"),
)


def _descendants(parents: Sequence[int], j: int) -> list[int]:
    inside = [False] * len(parents)
    inside[j] = True
    for k in range(j + 1, len(parents)):
        if parents[k] >= 0 and inside[parents[k]]:
            inside[k] = True
    return [k for k, v in enumerate(inside) if v]


def standing_extent(
    info: BVHInfo, rotations: np.ndarray, translations: np.ndarray, traj: int
) -> float:
    """Median over (up to 64) frames of the vertical (y) extent of the body, file units."""
    N = rotations.shape[0]
    frames = np.unique(np.linspace(0, N - 1, min(N, 64)).round().astype(int))
    skel = Skeleton(info.names, info.parents, info.offsets)
    with np.errstate(all="ignore"):
        _, p = forward_kinematics(skel, rotations[frames], translations[frames])
        body = p[:, _descendants(info.parents, traj), 1]
        return float(np.median(body.max(axis=1) - body.min(axis=1)))


def choose_units(info: BVHInfo, extent: float) -> tuple[float, str]:
    names = set(info.names)
    if not (math.isfinite(extent) and extent > 0.0):
        raise BVHError(
            info.source, None, f"cannot infer units (body extent {extent:g}); pass units_to_m"
        )
    for signature, factor, rig in _KNOWN_RIGS:
        if signature <= names and 0.5 <= extent * factor <= 3.0:
            return factor, f"known rig: {rig}; body extent {extent * factor:.2f} m"
    factor, unit = min(
        _UNIT_CANDIDATES, key=lambda c: abs(math.log(extent * c[0] / REFERENCE_HEIGHT_M))
    )
    return factor, (
        f"guessed {unit}: median standing extent {extent:.4g} file units → "
        f"{extent * factor:.2f} m, the closest to {REFERENCE_HEIGHT_M} m"
    )
