"""Constant baselines: one fixed pose for every frame (AllStand, AllSit), made from the **train**
side of the dataset (never the frames being scored). They read nothing per frame."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from egopose.evaluation.prediction import PoseArrays, Prediction, check_indices
from egopose.skeleton.keypoints import NUM_KEYPOINTS

__all__ = ["ConstantPredictor", "all_sit", "all_stand", "head_pose", "procedural_sit_pose"]


@dataclass(frozen=True)
class ConstantPredictor:
    """The same pose for every frame (AllStand, AllSit).

    Attributes:
        name: the column name.
        keypoints: ``(17, 3)`` body-local keypoints, metres.
        f, u: ``(3,)`` head vectors, body-local frame.
        info: how the pose was made (recorded with the results).
    """

    name: str
    keypoints: np.ndarray
    f: np.ndarray
    u: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)

    def predict(self, dataset: PoseArrays, indices: np.ndarray) -> Prediction:
        n = len(check_indices(dataset, indices))
        return Prediction(
            np.broadcast_to(self.keypoints, (n, NUM_KEYPOINTS, 3)).astype(np.float64),
            np.broadcast_to(self.f, (n, 3)).astype(np.float64),
            np.broadcast_to(self.u, (n, 3)).astype(np.float64),
        )

    def source(self) -> dict[str, Any]:
        return {"kind": "constant", **self.info}


def head_pose(f: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The mean head pose of some frames: the mean ``f`` normalised, and the mean ``u`` made
    orthogonal to it (Gram–Schmidt) and normalised. With no frames: ``f = +z``, ``u = +y``."""
    f = np.asarray(f, np.float64).reshape(-1, 3)
    u = np.asarray(u, np.float64).reshape(-1, 3)
    if len(f) == 0:
        return np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])
    fm = f.mean(0)
    fm /= np.linalg.norm(fm)
    um = u.mean(0)
    um = um - (um @ fm) * fm
    return fm, um / np.linalg.norm(um)


def all_stand(train: PoseArrays, *, g_min: float = 0.95) -> ConstantPredictor:
    """AllStand: the mean body-local keypoints of the train frames with ``g >= g_min``
    (standing: the camera at least ``g_min`` of its standing height), with their mean head pose
    (:func:`head_pose`).

    Raises:
        ValueError: the dataset side is not ``train`` or has no standing frame.
    """
    if train.side != "train":
        raise ValueError(f"AllStand is made from the train side, got side {train.side!r}")
    g = train.array("g")
    keep = g >= g_min
    if not keep.any():
        raise ValueError(f"no train frame has g >= {g_min} (standing); cannot make AllStand")
    kp = train.array("keypoints_body_m")[keep].astype(np.float64).mean(0)
    f, u = head_pose(train.array("f_body")[keep], train.array("u_body")[keep])
    info = {"from": "train split", "rule": f"g >= {g_min}", "frames": int(keep.sum())}
    return ConstantPredictor("AllStand", kp, f, u, info)


def procedural_sit_pose(
    *, seed: int = 0, g_max: float = 0.75
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """A sitting pose from the procedural generator's ``sit`` action.

    The action sits down onto a chair, stays seated and stands up; the frames whose head is below
    ``g_max`` of its highest (standing) height are averaged. Returns ``(keypoints (17, 3), f, u,
    frames used)`` in the body-local frame of the 1.70 m body.
    """
    from egopose.motion import ActionSpec, generate_script
    from egopose.skeleton.body import body_poses

    motion = generate_script([ActionSpec("sit", duration_s=8.0)], seed=seed)
    poses = body_poses(motion)
    head_y = poses.p_world_head_m[:, 1]
    keep = head_y < g_max * head_y.max()
    if not keep.any():
        raise ValueError(f"the procedural sit action never lowers the head below {g_max}")
    R_world_body = poses.Ts_world_body[keep, :3, :3]
    f = np.einsum("nji,nj->ni", R_world_body, poses.f_world[keep])
    u = np.einsum("nji,nj->ni", R_world_body, poses.u_world[keep])
    fm, um = head_pose(f, u)
    return poses.keypoints_body_m[keep].mean(0), fm, um, int(keep.sum())


def all_sit(
    train: PoseArrays, *, g_max: float = 0.75, min_frames: int = 100, seed: int = 0
) -> ConstantPredictor:
    """AllSit: the mean body-local keypoints of the train frames with ``g < g_max`` (lowered:
    sitting, squatting, kneeling) and their mean head pose; when the train side has fewer than
    ``min_frames`` such frames, the seated frames of the procedural ``sit`` action
    (:func:`procedural_sit_pose`)."""
    if train.side != "train":
        raise ValueError(f"AllSit is made from the train side, got side {train.side!r}")
    g = train.array("g")
    keep = g < g_max
    if int(keep.sum()) >= min_frames:
        kp = train.array("keypoints_body_m")[keep].astype(np.float64).mean(0)
        f, u = head_pose(train.array("f_body")[keep], train.array("u_body")[keep])
        info = {"from": "train split", "rule": f"g < {g_max}", "frames": int(keep.sum())}
    else:
        kp, f, u, n = procedural_sit_pose(seed=seed, g_max=g_max)
        info = {
            "from": "procedural sit action",
            "rule": f"head below {g_max} of its standing height",
            "frames": n,
            "train_frames_below": int(keep.sum()),
        }
    return ConstantPredictor("AllSit", kp, f, u, info)
