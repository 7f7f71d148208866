"""Rigid-body geometry: rotations and transforms as pure numpy functions.

Conventions (column vectors, ``T_a_b`` naming, scalar-last quaternions): docs/conventions.md.
"""

from egopose.geometry.transforms import (
    axis_angle_matrix,
    invert_transform,
    make_transform,
    normalize,
    relative_transforms,
    rot_x,
    rot_y,
    rot_z,
    slerp_matrices,
    transform_points,
    yaw_matrix,
)

__all__ = [
    "axis_angle_matrix",
    "invert_transform",
    "make_transform",
    "normalize",
    "relative_transforms",
    "rot_x",
    "rot_y",
    "rot_z",
    "slerp_matrices",
    "transform_points",
    "yaw_matrix",
]
