"""The keypoint set, its bones and symmetric pairs are defined by name and consistent."""

from __future__ import annotations

import pytest

from egopose.skeleton.keypoints import (
    BONES,
    KEYPOINTS,
    LOWER_BODY,
    SYMMETRIC_BONE_PAIRS,
    UPPER_BODY,
    bone_indices,
    keypoint_index,
    symmetric_bone_index_pairs,
)


def test_seventeen_unique_keypoints_split_into_upper_and_lower() -> None:
    assert len(KEYPOINTS) == 17 == len(set(KEYPOINTS))
    assert set(UPPER_BODY) | set(LOWER_BODY) == set(KEYPOINTS)
    assert "hip_centre" not in KEYPOINTS  # the origin of the body-local frame is not a keypoint


def test_bones_connect_every_keypoint() -> None:
    touched = {name for bone in BONES for name in bone}
    assert touched == set(KEYPOINTS)
    assert len(bone_indices()) == len(BONES)


def test_symmetric_pairs_mirror_left_to_right() -> None:
    assert len(SYMMETRIC_BONE_PAIRS) == 7
    for left, right in SYMMETRIC_BONE_PAIRS:
        assert [n.replace("left_", "right_") for n in left] == list(right)
    for i, j in symmetric_bone_index_pairs():
        assert BONES[i] != BONES[j]


def test_unknown_keypoint_error_lists_names() -> None:
    with pytest.raises(KeyError, match="left_wrist"):
        keypoint_index("left_hand")
