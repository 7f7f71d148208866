"""The constant baselines: made from the train side, and AllStand scores 0 on a dataset whose
every frame is that standing pose; the procedural sitting pose; head pose averaging."""

from __future__ import annotations

import numpy as np
import pytest

from egopose.evaluation.constant import (
    ConstantPredictor,
    all_sit,
    all_stand,
    head_pose,
    procedural_sit_pose,
)
from egopose.evaluation.metrics import frame_errors
from egopose.evaluation.prediction import Prediction, Predictor, evenly_spaced
from egopose.evaluation.run_predictor import method_name
from egopose.models import ModelConfig
from egopose.runs import RunConfig
from egopose.skeleton.keypoints import keypoint_index


class _PoseOnlyDataset:
    """The per-frame pose arrays of a dataset side (what the constant baselines read)."""

    def __init__(self, arrays: dict[str, np.ndarray], side: str = "train") -> None:
        self.arrays, self.side = arrays, side

    def __len__(self) -> int:
        return len(self.arrays["g"])

    def array(self, name: str) -> np.ndarray:
        return self.arrays[name]


def _standing(n: int) -> dict[str, np.ndarray]:
    kp = np.random.default_rng(0).normal(scale=0.3, size=(17, 3))
    return {
        "keypoints_body_m": np.tile(kp, (n, 1, 1)).astype(np.float32),
        "f_body": np.tile([0.0, 0.0, 1.0], (n, 1)).astype(np.float32),
        "u_body": np.tile([0.0, 1.0, 0.0], (n, 1)).astype(np.float32),
        "g": np.ones(n, np.float32),
    }


def test_all_stand_scores_zero_on_its_own_pose() -> None:
    arrays = _standing(10)
    ds = _PoseOnlyDataset(arrays)
    stand = all_stand(ds)
    assert isinstance(stand, Predictor) and stand.name == "AllStand"
    pred = stand.predict(ds, np.arange(10))
    e = frame_errors(pred.keypoints, pred.f, pred.u, arrays["keypoints_body_m"],
                     arrays["f_body"], arrays["u_body"])  # fmt: skip
    np.testing.assert_allclose(e.keypoints_cm, 0.0, atol=1e-5)
    np.testing.assert_allclose(e.head_f_deg, 0.0, atol=1e-4)
    np.testing.assert_allclose(e.head_u_deg, 0.0, atol=1e-4)
    assert stand.info["frames"] == 10


def test_all_stand_uses_only_standing_frames_and_the_train_side() -> None:
    arrays = _standing(4)
    arrays["keypoints_body_m"][3] += 1.0
    arrays["g"][3] = 0.5  # a crouched frame is left out
    stand = all_stand(_PoseOnlyDataset(arrays))
    np.testing.assert_allclose(stand.keypoints, arrays["keypoints_body_m"][0], atol=1e-6)
    with pytest.raises(ValueError, match="train side"):
        all_stand(_PoseOnlyDataset(arrays, side="test"))


def test_all_sit_falls_back_to_the_procedural_sit_action() -> None:
    sit = all_sit(_PoseOnlyDataset(_standing(5)))
    assert sit.info["from"] == "procedural sit action" and sit.info["frames"] > 20
    kp, f, u, n = procedural_sit_pose()
    np.testing.assert_allclose(sit.keypoints, kp)
    # Seated: the knees are in front of the hips and about level with them, the head ~0.6 m up.
    knee, hip = kp[keypoint_index("left_knee")], kp[keypoint_index("left_hip")]
    assert knee[2] - hip[2] > 0.25 and abs(knee[1] - hip[1]) < 0.2
    assert 0.4 < kp[keypoint_index("head")][1] < 0.9
    assert f[2] > 0.8 and u[1] > 0.8 and abs(f @ u) < 1e-9


def test_all_sit_from_enough_lowered_train_frames() -> None:
    arrays = _standing(6)
    arrays["g"][:3] = 0.5
    arrays["keypoints_body_m"][:3] = 0.25
    sit = all_sit(_PoseOnlyDataset(arrays), min_frames=3)
    assert sit.info == {"from": "train split", "rule": "g < 0.75", "frames": 3}
    np.testing.assert_allclose(sit.keypoints, 0.25)


def test_head_pose_is_orthonormal_mean() -> None:
    f = np.array([[0.0, 0.0, 1.0], [0.0, 0.2, 1.0]])
    u = np.array([[0.0, 1.0, 0.0], [0.1, 1.0, 0.0]])
    fm, um = head_pose(f, u)
    assert np.linalg.norm(fm) == pytest.approx(1) and np.linalg.norm(um) == pytest.approx(1)
    assert fm @ um == pytest.approx(0, abs=1e-12)
    np.testing.assert_allclose(head_pose(f[:0], u[:0])[0], [0, 0, 1])


def test_prediction_shapes_are_checked_and_constant_tiles() -> None:
    with pytest.raises(ValueError, match="Prediction.f"):
        Prediction(np.zeros((2, 17, 3)), np.zeros((3, 3)), np.zeros((2, 3)))
    c = ConstantPredictor("C", np.ones((17, 3)), np.array([0, 0, 1.0]), np.array([0, 1.0, 0]))
    p = c.predict(_PoseOnlyDataset(_standing(3)), np.array([2, 0]))
    assert len(p) == 2 and p.keypoints.sum() == 2 * 51


def test_method_names_and_frame_choice() -> None:
    def run(stage: str, variant: str, **kw: object) -> RunConfig:
        return RunConfig(stage=stage, model=ModelConfig.preset("cpu", variant=variant), **kw)  # type: ignore[arg-type]

    assert method_name(run("stage2", "full")) == "FullModel"
    assert method_name(run("stage1", "full")) == "Stage1"
    assert method_name(run("stage1", "hand_map")) == "HandMap"
    assert method_name(run("stage1", "no_height", mask_source="gt")) == "NoHeight-gtmask"
    with pytest.raises(ValueError, match="stage 'shape'"):
        method_name(run("shape", "full"))
    np.testing.assert_array_equal(evenly_spaced(10, 4), [0, 3, 6, 9])
    np.testing.assert_array_equal(evenly_spaced(3, 5), [0, 1, 2])
