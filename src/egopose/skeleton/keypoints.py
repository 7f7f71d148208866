"""The 17 body keypoints, bones and symmetric bone pairs, all by name.

The body-local frame (hip centre at the origin, y up, body faces +z, +x is the wearer's left) is
defined in docs/conventions.md. The hip centre is the frame's origin and is not a keypoint.
"""

from __future__ import annotations

__all__ = [
    "BONES",
    "HEAD",
    "KEYPOINTS",
    "LEFT_HIP",
    "LOWER_BODY",
    "NUM_KEYPOINTS",
    "RIGHT_HIP",
    "SYMMETRIC_BONE_PAIRS",
    "UPPER_BODY",
    "bone_indices",
    "keypoint_index",
    "symmetric_bone_index_pairs",
]

KEYPOINTS: tuple[str, ...] = (
    "head",
    "neck",
    "spine",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
    "left_hip",
    "left_knee",
    "left_ankle",
    "left_toe",
    "right_hip",
    "right_knee",
    "right_ankle",
    "right_toe",
)
NUM_KEYPOINTS = len(KEYPOINTS)

UPPER_BODY: tuple[str, ...] = KEYPOINTS[:9]
LOWER_BODY: tuple[str, ...] = KEYPOINTS[9:]

BONES: tuple[tuple[str, str], ...] = (
    ("neck", "head"),
    ("spine", "neck"),
    ("neck", "left_shoulder"),
    ("left_shoulder", "left_elbow"),
    ("left_elbow", "left_wrist"),
    ("neck", "right_shoulder"),
    ("right_shoulder", "right_elbow"),
    ("right_elbow", "right_wrist"),
    ("spine", "left_hip"),
    ("left_hip", "left_knee"),
    ("left_knee", "left_ankle"),
    ("left_ankle", "left_toe"),
    ("spine", "right_hip"),
    ("right_hip", "right_knee"),
    ("right_knee", "right_ankle"),
    ("right_ankle", "right_toe"),
    ("left_hip", "right_hip"),
)


def _mirror(name: str) -> str:
    if name.startswith("left_"):
        return "right_" + name[5:]
    if name.startswith("right_"):
        return "left_" + name[6:]
    return name


SYMMETRIC_BONE_PAIRS: tuple[tuple[tuple[str, str], tuple[str, str]], ...] = tuple(
    (bone, (_mirror(bone[0]), _mirror(bone[1])))
    for bone in BONES
    if "left_" in bone[0] + bone[1] and "right_" not in bone[0] + bone[1]
)


def keypoint_index(name: str) -> int:
    """Index of a keypoint by name, with an error that lists the valid names."""
    try:
        return KEYPOINTS.index(name)
    except ValueError:
        raise KeyError(f"unknown keypoint {name!r}; known: {', '.join(KEYPOINTS)}") from None


HEAD = keypoint_index("head")
"""Index of the head keypoint (the head joint, the head's pivot) in ``KEYPOINTS``."""
LEFT_HIP = keypoint_index("left_hip")
"""Index of the left hip keypoint in ``KEYPOINTS``."""
RIGHT_HIP = keypoint_index("right_hip")
"""Index of the right hip keypoint in ``KEYPOINTS`` (the hips define the body-local frame)."""


def bone_indices() -> list[tuple[int, int]]:
    """``BONES`` as index pairs into ``KEYPOINTS``."""
    return [(keypoint_index(a), keypoint_index(b)) for a, b in BONES]


def symmetric_bone_index_pairs() -> list[tuple[int, int]]:
    """``SYMMETRIC_BONE_PAIRS`` as index pairs into ``BONES``."""
    return [(BONES.index(left), BONES.index(right)) for left, right in SYMMETRIC_BONE_PAIRS]
