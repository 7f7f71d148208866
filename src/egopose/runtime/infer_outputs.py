"""What ``egopose infer`` writes per tick: the ``poses.jsonl`` rows, the ``poses.npz`` arrays
and the preview frames (:mod:`egopose.runtime.infer`, step 5)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from egopose.atomic import atomic_open
from egopose.runtime.stream_config import EgoPose

__all__ = ["keep_preview", "pose_arrays", "pose_row"]


def pose_row(
    tick: int,
    t: float,
    index: int,
    t_frame: float,
    pose: EgoPose,
    T: np.ndarray,
    latency_ms: float,
) -> dict[str, Any]:
    """One line of ``poses.jsonl``."""
    return {
        "tick": tick,
        "timestamp_s": t,
        "video_frame": index,
        "video_time_s": t_frame,
        "status": pose.status,
        "valid": pose.valid,
        "keypoints_body_m": pose.keypoints_body_m,
        "f_body": pose.f_body,
        "u_body": pose.u_body,
        "keypoints_world_m": pose.keypoints_world_m,
        "T_world_body": pose.T_world_body,
        "T_world_cam": T,
        "in_view": pose.in_view,
        "latency_ms": latency_ms,
    }


def keep_preview(
    rows: list[dict[str, Any]],
    frame: np.ndarray,
    folder: Path,
    preview_frames: int,
    max_frames: int | None,
    total: int | None,
    fps: float,
    info: dict[str, Any],
) -> None:
    """Save the overlay of evenly spaced ticks (spacing from the expected tick count)."""
    import cv2

    if preview_frames <= 0:
        return
    expected = max_frames or (int(total * fps / info["fps"]) if total and info["fps"] > 0 else 300)
    step = max(1, expected // preview_frames)
    k = len(rows) - 1
    if k % step == step // 2 and k // step < preview_frames:
        folder.mkdir(parents=True, exist_ok=True)
        ok, png = cv2.imencode(".png", cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
        if ok:
            with atomic_open(folder / f"overlay_{k:05d}.png", "wb") as fh:
                fh.write(png.tobytes())


def pose_arrays(
    poses: list[EgoPose], ticks: list[tuple[float, int, float]], Ts: list[np.ndarray]
) -> dict[str, np.ndarray]:
    n = len(poses)

    def stack(name: str, shape: tuple[int, ...]) -> np.ndarray:
        if n == 0:
            return np.zeros((0, *shape))
        return np.stack([np.asarray(getattr(p, name), np.float64) for p in poses])

    return {
        "timestamps_s": np.array([t[0] for t in ticks], np.float64),
        "video_frame": np.array([t[1] for t in ticks], np.int64),
        "video_time_s": np.array([t[2] for t in ticks], np.float64),
        "status": np.array([p.status for p in poses], dtype="<U16"),
        "valid": np.array([p.valid for p in poses], bool),
        "keypoints_body_m": stack("keypoints_body_m", (17, 3)),
        "f_body": stack("f_body", (3,)),
        "u_body": stack("u_body", (3,)),
        "keypoints_world_m": stack("keypoints_world_m", (17, 3)),
        "T_world_body": stack("T_world_body", (4, 4)),
        "in_view": np.array([p.in_view for p in poses], bool).reshape(n, -1),
        "T_world_cam": np.stack(Ts) if Ts else np.zeros((0, 4, 4)),
    }
