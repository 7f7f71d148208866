"""Keypoints by name, kinematic types, BVH reading and rig mapping."""

from egopose.skeleton.keypoints import (
    BONES,
    KEYPOINTS,
    NUM_KEYPOINTS,
    SYMMETRIC_BONE_PAIRS,
    keypoint_index,
)
from egopose.skeleton.types import BodyPoses, Motion, Skeleton, forward_kinematics

__all__ = [
    "BONES",
    "KEYPOINTS",
    "NUM_KEYPOINTS",
    "SYMMETRIC_BONE_PAIRS",
    "BodyPoses",
    "Motion",
    "Skeleton",
    "forward_kinematics",
    "keypoint_index",
]

from egopose.skeleton.body import body_poses, load_body_poses, normalize_height  # noqa: E402
from egopose.skeleton.bvh import BVHError, load_bvh, write_bvh  # noqa: E402
from egopose.skeleton.rig import RigMapping, RigMappingError, detect_rig  # noqa: E402

__all__ += [
    "BVHError",
    "RigMapping",
    "RigMappingError",
    "body_poses",
    "detect_rig",
    "load_body_poses",
    "load_bvh",
    "normalize_height",
    "write_bvh",
]
