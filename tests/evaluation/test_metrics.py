"""Metric reference values: a known offset, Procrustes invariance, angles, the visibility split
and the named table's numbers on hand-made batches."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jaxtyping import TypeCheckError
from scipy.spatial.transform import Rotation

from egopose.evaluation.metrics import (
    METRICS,
    angle_deg,
    frame_errors,
    mpjpe_cm,
    pa_mpjpe_cm,
    procrustes_align,
    summarize,
    visibility_classes,
    visibility_counts,
)
from egopose.skeleton.keypoints import KEYPOINTS, LOWER_BODY, UPPER_BODY

PARTS = ["background", "head", "torso", "left_hand", "right_hand", "left_foot"]
# Under the jaxtyping import hook (pytest --jaxtyping-packages) a wrong shape is caught at the call
# (TypeCheckError, naming the parameter) before the metric's own ValueError.
REJECTED = (ValueError, TypeCheckError)


def _poses(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(scale=0.4, size=(n, 17, 3))


def test_known_offset_gives_its_error_exactly() -> None:
    gt = _poses(4)
    pred = gt + np.array([0.03, 0.0, -0.04])  # 5 cm on every keypoint
    np.testing.assert_allclose(mpjpe_cm(pred, gt), 5.0, rtol=1e-12)
    f = np.tile([0.0, 0.0, 1.0], (4, 1))
    u = np.tile([0.0, 1.0, 0.0], (4, 1))
    e = frame_errors(pred, f, u, gt, f, u)
    for name in ("keypoints_cm", "upper_cm", "lower_cm"):
        np.testing.assert_allclose(getattr(e, name), 5.0, rtol=1e-12)
    np.testing.assert_allclose(e.per_keypoint_cm, 5.0, rtol=1e-12)
    np.testing.assert_allclose(e.head_f_deg, 0.0, atol=1e-12)
    # A translation is removed by the alignment.
    np.testing.assert_allclose(e.pa_mpjpe_cm, 0.0, atol=1e-9)


def test_upper_and_lower_body_split() -> None:
    gt = np.zeros((1, 17, 3))
    pred = gt.copy()
    for k in LOWER_BODY:
        pred[0, KEYPOINTS.index(k), 1] = 0.10  # 10 cm on the 8 lower-body keypoints
    f = np.array([[0.0, 0.0, 1.0]])
    e = frame_errors(pred, f, f, gt, f, f)
    assert e.upper_cm[0] == 0.0 and e.lower_cm[0] == pytest.approx(10.0)
    assert e.keypoints_cm[0] == pytest.approx(10.0 * len(LOWER_BODY) / 17)
    assert len(UPPER_BODY) + len(LOWER_BODY) == 17


@settings(max_examples=25, deadline=None)
@given(
    quat=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
        lambda q: np.linalg.norm(q) > 0.1
    ),
    scale=st.floats(0.3, 3.0),
    shift=st.lists(st.floats(-2, 2), min_size=3, max_size=3),
)
def test_pa_mpjpe_of_a_similar_copy_is_zero(quat: list, scale: float, shift: list) -> None:
    gt = _poses(3, seed=1)
    R = Rotation.from_quat(quat).as_matrix()
    pred = scale * gt @ R.T + np.array(shift)
    np.testing.assert_allclose(pa_mpjpe_cm(pred, gt), 0.0, atol=1e-8)
    np.testing.assert_allclose(procrustes_align(pred, gt), gt, atol=1e-10)
    assert mpjpe_cm(pred, gt).min() > 0 or np.allclose(pred, gt)


def test_pa_mpjpe_does_not_reflect() -> None:
    gt = _poses(2, seed=2)
    mirrored = gt * np.array([-1.0, 1.0, 1.0])
    assert (pa_mpjpe_cm(mirrored, gt) > 1.0).all()


def test_angles() -> None:
    a = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 2.0], [1.0, 1.0, 0], [0.0, 0, 0]])
    b = np.array([[0, 3.0, 0], [0, 1.0, 0], [0, 0, -1.0], [1.0, 0, 0], [1.0, 0, 0]])
    np.testing.assert_allclose(angle_deg(a, b), [90.0, 0.0, 180.0, 45.0, 90.0], atol=1e-9)
    with pytest.raises(REJECTED, match=r"a: want shape \(N, 3\)|parameter 'a'"):
        angle_deg(np.zeros((2, 2)), np.zeros((2, 3)))


def test_visibility_classes_on_a_hand_made_batch() -> None:
    vis = np.zeros((6, len(PARTS)), bool)
    vis[:, 0] = True  # background everywhere: ignored
    vis[1, 3] = True  # left hand only
    vis[2, [3, 4]] = True  # both hands
    vis[3, 2] = True  # torso
    vis[4, [4, 5]] = True  # right hand and a foot
    classes = visibility_classes(vis, PARTS)
    np.testing.assert_array_equal(classes, [0, 1, 1, 2, 2, 0])
    assert visibility_counts(classes) == {"none": 2, "hands_only": 2, "more": 2}
    with pytest.raises(ValueError, match="hand parts"):
        visibility_classes(vis[:, :3], PARTS[:3])


def test_summarize_splits_by_visibility() -> None:
    gt = np.zeros((4, 17, 3))
    offsets_m = np.array([0.01, 0.02, 0.03, 0.05])
    pred = gt + offsets_m[:, None, None] * np.array([1.0, 0, 0])
    f = np.tile([0.0, 0.0, 1.0], (4, 1))
    up = np.tile([0.0, 1.0, 0.0], (4, 1))
    e = frame_errors(pred, up, f, gt, f, f)  # f predicted as +y: 90°; u right
    table = summarize(e, np.array([0, 2, 2, 1]))
    assert set(METRICS) <= set(table) and set(table["per_keypoint_cm"]) == set(KEYPOINTS)
    assert table["keypoints_cm"]["mean"] == pytest.approx(2.75)
    assert table["keypoints_cm"]["std"] == pytest.approx(np.std([1, 2, 3, 5]))
    assert table["head_f_deg"] == {"mean": pytest.approx(90.0), "std": pytest.approx(0.0)}
    assert table["head_u_deg"]["mean"] == pytest.approx(0.0)
    by = table["by_visibility"]
    assert [by[c]["n_frames"] for c in ("none", "hands_only", "more")] == [1, 1, 2]
    assert by["none"]["keypoints_cm"]["mean"] == pytest.approx(1.0)
    assert by["hands_only"]["keypoints_cm"]["mean"] == pytest.approx(5.0)
    assert by["more"]["keypoints_cm"] == {"mean": pytest.approx(2.5), "std": pytest.approx(0.5)}
    empty = summarize(e, np.array([2, 2, 2, 2]))["by_visibility"]["none"]
    assert empty["n_frames"] == 0 and empty["keypoints_cm"] == {"mean": None, "std": None}


def test_summarize_by_subject() -> None:
    gt = np.zeros((5, 17, 3))
    offsets_m = np.array([0.01, 0.03, 0.02, 0.04, 0.06])
    pred = gt + offsets_m[:, None, None] * np.array([0, 1.0, 0])
    f = np.tile([0.0, 0.0, 1.0], (5, 1))
    up = np.tile([0.0, 1.0, 0.0], (5, 1))
    e = frame_errors(pred, f, up, gt, f, up)
    subjects = np.array(["cmu:06", "cmu:01", "cmu:06", "cmu:01", "cmu:06"])
    by = summarize(e, np.zeros(5, int), subjects)["by_subject"]
    assert list(by) == ["cmu:01", "cmu:06"]  # sorted
    assert by["cmu:01"]["n_frames"] == 2 and by["cmu:06"]["n_frames"] == 3
    assert by["cmu:01"]["keypoints_cm"]["mean"] == pytest.approx(3.5)
    assert by["cmu:06"]["keypoints_cm"] == {
        "mean": pytest.approx(3.0),
        "std": pytest.approx(np.std([1, 2, 6])),
    }
    assert by["cmu:06"]["head_f_deg"]["mean"] == pytest.approx(0.0, abs=1e-6)
    assert "by_subject" not in summarize(e, np.zeros(5, int))
    with pytest.raises(ValueError, match="subjects has shape"):
        summarize(e, np.zeros(5, int), subjects[:3])
