"""Scoring the runs of one video against its truth (``egopose demo``'s table)."""

from __future__ import annotations

import numpy as np
import pytest

from egopose.evaluation.video_score import score_video
from egopose.synthesis.primitives import PART_NAMES

N = 12  # video frames


def _truth() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    visible = np.zeros((N, len(PART_NAMES)), bool)
    visible[:, PART_NAMES.index("torso")] = True
    return {
        "keypoints_body_m": rng.normal(size=(N, 17, 3)),
        "f_body": np.tile([0.0, 0.0, 1.0], (N, 1)),
        "u_body": np.tile([0.0, 1.0, 0.0], (N, 1)),
        "visible": visible,
    }


def _poses(truth: dict[str, np.ndarray], offset_m: float, valid: np.ndarray) -> dict:
    """Ticks one per video frame, every keypoint ``offset_m`` off along x."""
    return {
        "video_frame": np.arange(N),
        "valid": valid,
        "keypoints_body_m": truth["keypoints_body_m"] + [offset_m, 0.0, 0.0],
        "f_body": truth["f_body"],
        "u_body": truth["u_body"],
    }


def test_every_run_is_scored_on_the_ticks_valid_in_all_of_them() -> None:
    truth = _truth()
    early = np.arange(N) >= 2  # e.g. a motion window to fill
    late = np.arange(N) >= 5
    poses = {"FullModel": _poses(truth, 0.01, early), "MotionOnly": _poses(truth, 0.03, late)}
    stand = {"keypoints_m": np.zeros((17, 3)), "f": [0.0, 0.0, 1.0], "u": [0.0, 1.0, 0.0]}
    r = score_video(poses, truth, part_names=PART_NAMES, constants={"AllStand": stand})
    assert list(r["methods"]) == ["FullModel", "MotionOnly", "AllStand"]
    assert r["n_frames"] == N - 5 and r["dataset"]["frames_scored"] == N - 5
    kp = {m: e["keypoints_cm"]["mean"] for m, e in r["methods"].items()}
    assert kp["FullModel"] == pytest.approx(1.0) and kp["MotionOnly"] == pytest.approx(3.0)
    kinds = {m: e["source"]["kind"] for m, e in r["methods"].items()}
    assert kinds == {"FullModel": "video", "MotionOnly": "video", "AllStand": "constant"}


def test_runs_of_other_ticks_no_runs_and_a_name_clash_are_refused() -> None:
    truth = _truth()
    ok = np.ones(N, bool)
    with pytest.raises(ValueError, match="no poses to score"):
        score_video({}, truth, part_names=PART_NAMES)
    other = _poses(truth, 0.0, ok)
    other["video_frame"] = np.arange(N) + 1
    with pytest.raises(ValueError, match="poses of MotionOnly are of other ticks than those of"):
        score_video(
            {"FullModel": _poses(truth, 0.0, ok), "MotionOnly": other}, truth,
            part_names=PART_NAMES,
        )  # fmt: skip
    stand = {"keypoints_m": np.zeros((17, 3)), "f": [0.0, 0.0, 1.0], "u": [0.0, 1.0, 0.0]}
    with pytest.raises(ValueError, match=r"\['AllStand'\] name both a video method and a const"):
        score_video(
            {"AllStand": _poses(truth, 0.0, ok)}, truth, part_names=PART_NAMES,
            constants={"AllStand": stand},
        )  # fmt: skip
    with pytest.raises(ValueError, match="no tick has a pose"):
        score_video(
            {"A": _poses(truth, 0.0, np.arange(N) < 3), "B": _poses(truth, 0.0, np.arange(N) > 3)},
            truth, part_names=PART_NAMES,
        )  # fmt: skip
