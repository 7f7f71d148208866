"""The volumetric primitives of a posed body and the part labels they carry.

Design. A body is two closed-form shapes, both exact under ray casting
(:mod:`egopose.synthesis.render`): *capsules* (a segment swept by a sphere) and *ellipsoids*
(centre, principal axes, semi-axes). :class:`Primitives` holds them per frame in the world
frame (metres), each with the label of its body part; :data:`PART_NAMES` are the labels a
render writes per pixel (the label id is the index, 0 = background). The body model
(:mod:`egopose.synthesis.body_model`) builds them from a skeleton and a body shape.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from jaxtyping import Float, Int

__all__ = ["PART_NAMES", "Primitives", "part_id"]

PART_NAMES: tuple[str, ...] = (
    "background",
    "head",
    "neck",
    "torso",
    "pelvis",
    "left_upper_arm",
    "left_forearm",
    "left_hand",
    "right_upper_arm",
    "right_forearm",
    "right_hand",
    "left_thigh",
    "left_shin",
    "left_foot",
    "right_thigh",
    "right_shin",
    "right_foot",
)
"""Part label of every pixel; the label id is the index (0 = background)."""


def part_id(name: str) -> int:
    """Label id of a part by name (:data:`PART_NAMES`)."""
    try:
        return PART_NAMES.index(name)
    except ValueError:
        raise KeyError(f"unknown part {name!r}; known: {', '.join(PART_NAMES)}") from None


@dataclass(frozen=True, eq=False)
class Primitives:
    """Per-frame volumetric primitives of one body, in the world frame (metres).

    Attributes:
        capsule_a_world_m: ``(N, C, 3)`` first end of every capsule's segment.
        capsule_b_world_m: ``(N, C, 3)`` second end.
        capsule_radius_m: ``(C,)`` capsule radii (constant over frames).
        capsule_part_ids: ``(C,)`` part label (:data:`PART_NAMES` index) of every capsule.
        ellipsoid_center_world_m: ``(N, E, 3)`` ellipsoid centres.
        ellipsoid_Rs_world: ``(N, E, 3, 3)`` principal axes as columns (``R_world_ellipsoid``).
        ellipsoid_semi_axes_m: ``(N, E, 3)`` semi-axis lengths along those columns.
        ellipsoid_part_ids: ``(E,)`` part labels.
        names: ``C + E`` primitive names (capsules first), for inspection.
    """

    capsule_a_world_m: Float[np.ndarray, "n c 3"]
    capsule_b_world_m: Float[np.ndarray, "n c 3"]
    capsule_radius_m: Float[np.ndarray, " c"]
    capsule_part_ids: Int[np.ndarray, " c"]
    ellipsoid_center_world_m: Float[np.ndarray, "n e 3"]
    ellipsoid_Rs_world: Float[np.ndarray, "n e 3 3"]
    ellipsoid_semi_axes_m: Float[np.ndarray, "n e 3"]
    ellipsoid_part_ids: Int[np.ndarray, " e"]
    names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        N, C = self.capsule_a_world_m.shape[:2]
        E = self.ellipsoid_center_world_m.shape[1]
        expect = {
            "capsule_a_world_m": (N, C, 3),
            "capsule_b_world_m": (N, C, 3),
            "capsule_radius_m": (C,),
            "capsule_part_ids": (C,),
            "ellipsoid_center_world_m": (N, E, 3),
            "ellipsoid_Rs_world": (N, E, 3, 3),
            "ellipsoid_semi_axes_m": (N, E, 3),
            "ellipsoid_part_ids": (E,),
        }
        for name, shape in expect.items():
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"{name} has shape {np.shape(getattr(self, name))}, want {shape}")
        if self.names and len(self.names) != C + E:
            raise ValueError(f"names has {len(self.names)} entries, want {C + E}")

    @property
    def num_frames(self) -> int:
        return int(self.capsule_a_world_m.shape[0])

    @property
    def num_capsules(self) -> int:
        return int(self.capsule_a_world_m.shape[1])

    @property
    def num_ellipsoids(self) -> int:
        return int(self.ellipsoid_center_world_m.shape[1])

    @property
    def part_ids(self) -> Int[np.ndarray, " p"]:
        """``(C + E,)`` part labels, capsules first."""
        return np.concatenate([self.capsule_part_ids, self.ellipsoid_part_ids])

    def select(self, frames: np.ndarray | list[int] | slice) -> Primitives:
        """The primitives of a subset of frames (same primitive order)."""
        return Primitives(
            capsule_a_world_m=self.capsule_a_world_m[frames],
            capsule_b_world_m=self.capsule_b_world_m[frames],
            capsule_radius_m=self.capsule_radius_m,
            capsule_part_ids=self.capsule_part_ids,
            ellipsoid_center_world_m=self.ellipsoid_center_world_m[frames],
            ellipsoid_Rs_world=self.ellipsoid_Rs_world[frames],
            ellipsoid_semi_axes_m=self.ellipsoid_semi_axes_m[frames],
            ellipsoid_part_ids=self.ellipsoid_part_ids,
            names=self.names,
        )
