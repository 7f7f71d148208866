"""Kinematic data types shared by the BVH reader, the procedural motion source and the rig.

A :class:`Motion` is a joint tree with per-frame local rotations and translations, already in our
conventions (metres, +y up, column vectors; docs/conventions.md). End Sites are joints too (named
``<parent>_End``, no channels), so every point of the file is addressable by name.

:class:`BodyPoses` is what the rest of the system consumes: the 17 keypoints in the world and in
the body-local frame, the body-local frame itself and the head frame, per frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from jaxtyping import Float

from egopose.geometry import make_transform

__all__ = ["BodyPoses", "Motion", "Skeleton", "forward_kinematics"]


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A joint tree. Joints are in topological order: ``parents[i] < i``, the root has -1.

    ``offsets_m[i]`` is the rest translation of joint i in its parent's frame (metres, our axes).
    """

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets_m: Float[np.ndarray, "j 3"]

    def __post_init__(self) -> None:
        J = len(self.names)
        if len(self.parents) != J or np.shape(self.offsets_m) != (J, 3):
            raise ValueError(
                f"skeleton arrays disagree: {J} names, {len(self.parents)} parents, "
                f"offsets {np.shape(self.offsets_m)}"
            )
        if len(set(self.names)) != J:
            dup = sorted({n for n in self.names if self.names.count(n) > 1})
            raise ValueError(f"duplicate joint names: {dup}")
        for i, p in enumerate(self.parents):
            if not (-1 <= p < i) or (p == -1) != (i == 0):
                raise ValueError(
                    f"joint {self.names[i]!r}: parent index {p} breaks topological order"
                )

    @property
    def num_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no joint named {name!r} in skeleton") from None

    def children(self, i: int) -> list[int]:
        return [j for j, p in enumerate(self.parents) if p == i]


@dataclass(frozen=True, eq=False)
class Motion:
    """Per-frame kinematics of a :class:`Skeleton`.

    Attributes:
        local_rotations: ``(N, J, 3, 3)``, ``R_parent_joint`` per frame (root: ``R_world_root``).
        local_translations_m: ``(N, J, 3)``, each joint's origin in its parent's frame (root: in the
            world), metres. Equal to the skeleton offsets for joints without position channels.
        fps: frame rate.
        source: where it came from (a file path, ``procedural:...``).
        meta: free-form provenance (original height, dropped frames, scale applied, ...).
    """

    skeleton: Skeleton
    local_rotations: Float[np.ndarray, "n j 3 3"]
    local_translations_m: Float[np.ndarray, "n j 3"]
    fps: float
    source: str = ""
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        J = self.skeleton.num_joints
        N = self.local_rotations.shape[0]
        if self.local_rotations.shape != (N, J, 3, 3):
            raise ValueError(
                f"local_rotations has shape {self.local_rotations.shape}, want (N, {J}, 3, 3)"
            )
        if self.local_translations_m.shape != (N, J, 3):
            raise ValueError(
                f"local_translations_m has shape {self.local_translations_m.shape}, "
                f"want ({N}, {J}, 3)"
            )
        if not self.fps > 0:
            raise ValueError(f"fps must be positive, got {self.fps}")

    @property
    def num_frames(self) -> int:
        return int(self.local_rotations.shape[0])

    @property
    def duration_s(self) -> float:
        return self.num_frames / self.fps

    def forward_kinematics(
        self,
    ) -> tuple[Float[np.ndarray, "n j 3 3"], Float[np.ndarray, "n j 3"]]:
        """World rotations ``(N, J, 3, 3)`` and positions ``(N, J, 3)`` of every joint."""
        return forward_kinematics(self.skeleton, self.local_rotations, self.local_translations_m)


def forward_kinematics(
    skeleton: Skeleton,
    local_rotations: Float[np.ndarray, "n j 3 3"],
    local_translations_m: Float[np.ndarray, "n j 3"],
) -> tuple[Float[np.ndarray, "n j 3 3"], Float[np.ndarray, "n j 3"]]:
    """Vectorised over frames: ``R_world_j = R_world_parent @ R_parent_j`` and
    ``p_world_j = p_world_parent + R_world_parent @ t_parent_j``.
    """
    N, J = local_rotations.shape[:2]
    Rs = np.empty((N, J, 3, 3))
    ps = np.empty((N, J, 3))
    for j, p in enumerate(skeleton.parents):
        if p < 0:
            Rs[:, j] = local_rotations[:, j]
            ps[:, j] = local_translations_m[:, j]
        else:
            Rs[:, j] = Rs[:, p] @ local_rotations[:, j]
            ps[:, j] = ps[:, p] + np.einsum("nij,nj->ni", Rs[:, p], local_translations_m[:, j])
    return Rs, ps


@dataclass(frozen=True, eq=False)
class BodyPoses:
    """The wearer's body per frame, in our conventions (docs/conventions.md).

    Attributes:
        keypoints_world_m: ``(N, 17, 3)`` keypoints (order ``KEYPOINTS``) in the world.
        Ts_world_body: ``(N, 4, 4)`` body-local frame (hip centre, yaw only) in the world.
        keypoints_body_m: ``(N, 17, 3)`` keypoints in the body-local frame.
        Rs_world_head: ``(N, 3, 3)`` head frame: column 0 the wearer's left, column 1 up (u),
            column 2 forward (f), in the world.
        p_world_head_m: ``(N, 3)`` the rig's head joint (the head's pivot) in the world.
        p_world_head_top_m: ``(N, 3)`` the estimated top of the head in the world.
        height_m: standing height of this (normalised) body.
        fps: frame rate.
        joints_world_m: ``(N, J, 3)`` every joint of the source skeleton (for the body model).
        joint_names: the names of those joints.
        meta: provenance (source, original height, rig name, ...).
    """

    keypoints_world_m: Float[np.ndarray, "n 17 3"]
    Ts_world_body: Float[np.ndarray, "n 4 4"]
    keypoints_body_m: Float[np.ndarray, "n 17 3"]
    Rs_world_head: Float[np.ndarray, "n 3 3"]
    p_world_head_m: Float[np.ndarray, "n 3"]
    p_world_head_top_m: Float[np.ndarray, "n 3"]
    height_m: float
    fps: float
    joints_world_m: Float[np.ndarray, "n j 3"] | None = None
    joint_names: tuple[str, ...] = ()
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return int(self.keypoints_world_m.shape[0])

    @property
    def Ts_world_head(self) -> Float[np.ndarray, "n 4 4"]:
        return make_transform(self.Rs_world_head, self.p_world_head_m)

    @property
    def f_world(self) -> Float[np.ndarray, "n 3"]:
        return self.Rs_world_head[..., :, 2]

    @property
    def u_world(self) -> Float[np.ndarray, "n 3"]:
        return self.Rs_world_head[..., :, 1]
