"""Keypoints by name, kinematic types, BVH and ASF/AMC reading, BVH writing, rig mapping, height.

Reading a mocap file *at a target frame rate* (and the phase / playback-speed augmentations) is a
layer up, in :mod:`egopose.motion` (``load_motion``, ``load_body_poses``, ``resample_motion``):
this layer returns motions at the file's own rate.
"""

from egopose.skeleton.keypoints import (
    BONES,
    HEAD,
    KEYPOINTS,
    LEFT_HIP,
    NUM_KEYPOINTS,
    RIGHT_HIP,
    SYMMETRIC_BONE_PAIRS,
    keypoint_index,
)
from egopose.skeleton.types import BodyPoses, Motion, Skeleton, forward_kinematics

__all__ = [
    "BONES",
    "HEAD",
    "KEYPOINTS",
    "LEFT_HIP",
    "NUM_KEYPOINTS",
    "RIGHT_HIP",
    "SYMMETRIC_BONE_PAIRS",
    "BodyPoses",
    "Motion",
    "Skeleton",
    "forward_kinematics",
    "keypoint_index",
]

from egopose.skeleton.amc_reader import load_amc  # noqa: E402
from egopose.skeleton.asf_reader import AsfAmcError, read_asf  # noqa: E402
from egopose.skeleton.body import body_poses  # noqa: E402
from egopose.skeleton.bvh_header import BVHError  # noqa: E402
from egopose.skeleton.bvh_reader import load_bvh  # noqa: E402
from egopose.skeleton.bvh_writer import write_bvh  # noqa: E402
from egopose.skeleton.height import REFERENCE_HEIGHT_M, normalize_height  # noqa: E402
from egopose.skeleton.mocap_errors import MocapFileError  # noqa: E402
from egopose.skeleton.rig_detection import detect_rig  # noqa: E402
from egopose.skeleton.rig_mapping import RigMapping, RigMappingError  # noqa: E402

__all__ += [
    "REFERENCE_HEIGHT_M",
    "AsfAmcError",
    "BVHError",
    "MocapFileError",
    "RigMapping",
    "RigMappingError",
    "body_poses",
    "detect_rig",
    "load_amc",
    "load_bvh",
    "normalize_height",
    "read_asf",
    "write_bvh",
]
