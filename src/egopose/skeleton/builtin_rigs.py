"""The built-in rigs: CMU MotionBuilder-style, Bandai Namco, Daz/Poser-style, Mixamo, Acclaim.

Each is a :class:`~egopose.skeleton.rig_mapping.RigMapping` whose head axes were checked on the
rig's shared data where there is some (docs/skeleton.md); Mixamo files may carry a
``mixamorig:``-style namespace, which :mod:`egopose.skeleton.rig_detection` adds.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from types import MappingProxyType

from egopose.skeleton.rig_mapping import RigMapping, RigMappingError

__all__ = ["BUILTIN_RIGS", "builtin_rig"]


_LIMBS = ("shoulder", "elbow", "wrist", "hip", "knee", "ankle", "toe")


def _limbs(left_joints: list[str], mirror: Callable[[str], str]) -> dict[str, str]:
    """The limb keypoints: ``left_<limb>`` for ``_LIMBS`` in order, then each ``right_<limb>``
    named by ``mirror(left joint name)``."""
    left = dict(zip([f"left_{p}" for p in _LIMBS], left_joints, strict=True))
    return {**left, **{"right_" + k.removeprefix("left_"): mirror(v) for k, v in left.items()}}


# The MotionBuilder limb names that the CMU conversion and Mixamo share.
_MOTIONBUILDER_LIMBS = _limbs(
    ["LeftArm", "LeftForeArm", "LeftHand", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase"],
    lambda n: "Right" + n.removeprefix("Left"),
)

# CMU MotionBuilder-style (Hahne's 2010 conversion). Neck sits on Spine1: the neck base is Neck1.
# On the zero-rotation pose the Head joint's local +Z is forward and +Y up (verified: walking,
# docs/skeleton.md). The Head End Site is below the head top, so it is not trusted.
_CMU = RigMapping(
    name="cmu",
    keypoints={
        "head": "Head",
        "neck": "Neck1",
        "spine": "Spine1",
        **_MOTIONBUILDER_LIMBS,
    },
    head_joint="Head",
    head_forward_local=(0.0, 0.0, 1.0),
    head_up_local=(0.0, 1.0, 0.0),
    head_top_joint=None,
    left_hand_end="LeftHandIndex1_End",
    right_hand_end="RightHandIndex1_End",
    left_toe_end="LeftToeBase_End",
    right_toe_end="RightToeBase_End",
    leading_frames_to_drop=1,
)

# Bandai Namco Research Motion Dataset: bones along local +X; the head's forward is local +Y and
# up local +X (verified on walking clips, docs/skeleton.md). End Sites have zero offsets, so there
# are no hand/toe ends and no head top.
_BANDAI = RigMapping(
    name="bandai",
    keypoints={
        "head": "Head",
        "neck": "Neck",
        "spine": "Chest",
        **_limbs(
            ["UpperArm_L", "LowerArm_L", "Hand_L", "UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L"],
            lambda n: n.removesuffix("_L") + "_R",
        ),
    },
    head_joint="Head",
    head_forward_local=(0.0, 1.0, 0.0),
    head_up_local=(1.0, 0.0, 0.0),
)

# Daz/Poser-style BVH: rest pose is a T-pose facing +z with +y up and no joint orients, so the
# head's local +Z is forward and +Y up (the BVH rest-pose convention; no shared data to verify).
_DAZ = RigMapping(
    name="daz",
    keypoints={
        "head": "head",
        "neck": "neck",
        "spine": "chest",
        **_limbs(
            ["lShldr", "lForeArm", "lHand", "lThigh", "lShin", "lFoot", "lToe"],
            lambda n: "r" + n.removeprefix("l"),
        ),
    },
    head_joint="head",
    head_forward_local=(0.0, 0.0, 1.0),
    head_up_local=(0.0, 1.0, 0.0),
    left_hand_end="lHand_End",
    right_hand_end="rHand_End",
    left_toe_end="lToe_End",
    right_toe_end="rToe_End",
)

# Mixamo: T-pose rest facing +z, +y up; HeadTop_End is a real head-top point and is trusted.
_MIXAMO = RigMapping(
    name="mixamo",
    keypoints={
        "head": "Head",
        "neck": "Neck",
        "spine": "Spine2",
        **_MOTIONBUILDER_LIMBS,
    },
    head_joint="Head",
    head_forward_local=(0.0, 0.0, 1.0),
    head_up_local=(0.0, 1.0, 0.0),
    head_top_joint="HeadTop_End",
    left_hand_end="LeftHandMiddle4",
    right_hand_end="RightHandMiddle4",
    left_toe_end="LeftToe_End",
    right_toe_end="RightToe_End",
)

# Acclaim ASF/AMC with the CMU/VICON bone names (CMU's native files, HDM05), as read by
# egopose.skeleton.asf_reader: a joint sits at its bone's start, so "lfemur" is the hip,
# "ltibia" the knee, "lfoot" the ankle, "ltoes" the ball of the foot, "lhumerus" the shoulder,
# "lradius" the elbow and "lhand" the wrist (lwrist is the forearm's twist bone); "thorax" is the
# chest, "lowerneck" the neck base. Joint frames are the ASF's global axes at rest (actors face
# +z, +y up), so the head's local +Z is forward and +Y up (checked on HDM05, docs/skeleton.md);
# the head bone has a length, so its end is a real head top.
_ACCLAIM = RigMapping(
    name="acclaim",
    keypoints={
        "head": "head",
        "neck": "lowerneck",
        "spine": "thorax",
        **_limbs(
            ["lhumerus", "lradius", "lhand", "lfemur", "ltibia", "lfoot", "ltoes"],
            lambda n: "r" + n.removeprefix("l"),
        ),
    },
    head_joint="head",
    head_forward_local=(0.0, 0.0, 1.0),
    head_up_local=(0.0, 1.0, 0.0),
    head_top_joint="head_End",
    left_hand_end="lfingers_End",
    right_hand_end="rfingers_End",
    left_toe_end="ltoes_End",
    right_toe_end="rtoes_End",
)

BUILTIN_RIGS: Mapping[str, RigMapping] = MappingProxyType(
    {r.name: r for r in (_CMU, _BANDAI, _DAZ, _MIXAMO, _ACCLAIM)}
)


def builtin_rig(name: str) -> RigMapping:
    """A built-in rig by name (``cmu``, ``bandai``, ``daz``, ``mixamo``, ``acclaim``)."""
    try:
        return BUILTIN_RIGS[name]
    except KeyError:
        raise RigMappingError(
            f"unknown rig {name!r}; built-in rigs: {', '.join(BUILTIN_RIGS)}"
        ) from None
