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
