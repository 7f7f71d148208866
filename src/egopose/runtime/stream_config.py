"""What the streaming estimator returns per frame (:class:`EgoPose`, :data:`STATUSES`) and how it
treats its input stream (:class:`StreamConfig`). Behaviour: docs/runtime.md; frames:
docs/conventions.md."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from egopose.camera.rig import HeadRigConfig
from egopose.runtime.smoothing import SmoothingConfig
from egopose.skeleton.height import REFERENCE_HEIGHT_M
from egopose.skeleton.keypoints import NUM_KEYPOINTS

__all__ = ["STATUSES", "EgoPose", "StreamConfig", "lost_pose"]

STATUSES: tuple[str, ...] = (
    "ok",
    "warming_up",
    "reset_jump",
    "reset_gap",
    "tracking_lost",
    "trajectory_gap",
    "video_missing",
)
"""Values of :attr:`EgoPose.status`. The first five are the estimator's
(:mod:`egopose.runtime.streaming`); the real-video path (:mod:`egopose.runtime.infer`) adds
``"trajectory_gap"`` (the tick lies inside a hole of the trajectory: no pose) and
``"video_missing"`` (the trajectory goes on but the video has no frame: it ended early or
decoded fewer frames than its header says). Both carry no estimate, like ``"tracking_lost"``."""


@dataclass(frozen=True, eq=False)
class EgoPose:
    """The estimate for one frame (frames: docs/conventions.md).

    Attributes:
        timestamp_s: the frame's timestamp.
        keypoints_body_m: ``(17, 3)`` body keypoints in the body-local frame (``KEYPOINTS``
            order); NaN when tracking is lost.
        f_body: ``(3,)`` facing direction, body-local frame, unit length.
        u_body: ``(3,)`` head up direction, body-local frame, unit, orthogonal to ``f_body``.
        keypoints_world_m: ``(17, 3)`` keypoints in the world after global repositioning.
        T_world_body: ``(4, 4)`` the body-local frame placed in the world (a yaw and a shift).
        in_view: ``(17,)`` whether each world keypoint projects validly into the tracked camera.
        valid: ``status == "ok"``.
        status: one of :data:`STATUSES`.
        window_frames: camera poses in the motion window since the last (re)start.
        mask: ``(n, n)`` bool foreground predicted by the shape net (its input size), or
            ``None`` (no shape net, or tracking lost).
    """

    timestamp_s: float
    keypoints_body_m: np.ndarray
    f_body: np.ndarray
    u_body: np.ndarray
    keypoints_world_m: np.ndarray
    T_world_body: np.ndarray
    in_view: np.ndarray
    valid: bool
    status: str
    window_frames: int
    mask: np.ndarray | None = None


@dataclass(frozen=True)
class StreamConfig:
    """How the estimator treats its input stream (module docstring).

    Attributes:
        fps: the frame rate the motion history image is defined at (the training data's, 30).
        height_m: the wearer's standing height (normalises the displacement rows); the training
            data is height-normalised to 1.70 m.
        standing_cam_height_m: the camera's height above the floor when the wearer stands
            (normalises the height row); ``None``: ``height_m`` minus the default rig's
            ``eye_below_vertex_m`` scaled to ``height_m`` (1.585 m at 1.70 m).
        max_gap_periods: a timestamp step above this many frame periods restarts the window.
        max_speed_m_s: a camera displacement above ``max_speed_m_s · dt`` restarts the window
            (30 m/s is 1 m per frame at 30 fps, far beyond human motion).
        max_angular_speed_deg_s: likewise for the camera rotation (1800°/s = 60° per frame).
        warmup_frames: poses in the window before estimates are ``"ok"``; ``None``: the run's
            ``mhi_window`` (a full window).
        smoothing: the smoother of the estimates (One-Euro and one frame of lookahead,
            :mod:`egopose.runtime.smoothing`), or ``None`` for the networks' raw per-frame
            output (the default here, as the offline evaluation scores it; ``egopose infer``
            turns it on with :class:`SmoothingConfig`'s measured defaults).
    """

    fps: float = 30.0
    height_m: float = REFERENCE_HEIGHT_M
    standing_cam_height_m: float | None = None
    max_gap_periods: float = 2.0
    max_speed_m_s: float = 30.0
    max_angular_speed_deg_s: float = 1800.0
    warmup_frames: int | None = None
    smoothing: SmoothingConfig | None = None

    def __post_init__(self) -> None:
        for name in ("fps", "height_m", "max_gap_periods", "max_speed_m_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"StreamConfig.{name} must be positive, got {value!r}")
        if not (math.isfinite(self.max_angular_speed_deg_s) and self.max_angular_speed_deg_s > 0):
            raise ValueError(
                "StreamConfig.max_angular_speed_deg_s must be positive, got "
                f"{self.max_angular_speed_deg_s!r}"
            )
        s = self.standing_cam_height_m
        if s is not None and not (math.isfinite(s) and 0 < s <= self.height_m):
            raise ValueError(
                f"StreamConfig.standing_cam_height_m must be in (0, height_m], got {s!r}"
            )
        w = self.warmup_frames
        if w is not None and (isinstance(w, bool) or not isinstance(w, int) or w < 1):
            raise ValueError(f"StreamConfig.warmup_frames must be an int >= 1, got {w!r}")
        if self.smoothing is not None and not isinstance(self.smoothing, SmoothingConfig):
            raise ValueError(
                f"StreamConfig.smoothing must be a SmoothingConfig or None, got {self.smoothing!r}"
            )

    @property
    def standing_cam_m(self) -> float:
        """The standing camera height used (see ``standing_cam_height_m``)."""
        if self.standing_cam_height_m is not None:
            return float(self.standing_cam_height_m)
        rig = HeadRigConfig()
        return float(self.height_m - rig.eye_below_vertex_m * self.height_m / REFERENCE_HEIGHT_M)


def lost_pose(t: float, status: str = "tracking_lost") -> EgoPose:
    """The all-NaN estimate of a frame without a usable input (``status``: why, one of
    ``"tracking_lost"``, ``"trajectory_gap"``, ``"video_missing"``)."""
    if status not in STATUSES:
        raise ValueError(f"status must be one of {STATUSES}, got {status!r}")
    nan3 = np.full(3, np.nan)
    nan_kp = np.full((NUM_KEYPOINTS, 3), np.nan)
    return EgoPose(
        timestamp_s=t,
        keypoints_body_m=nan_kp,
        f_body=nan3,
        u_body=nan3.copy(),
        keypoints_world_m=nan_kp.copy(),
        T_world_body=np.full((4, 4), np.nan),
        in_view=np.zeros(NUM_KEYPOINTS, bool),
        valid=False,
        status=status,
        window_frames=0,
        mask=None,
    )
