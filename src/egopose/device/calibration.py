"""Stand-then-squat calibration of a monocular SLAM trajectory (paper 3.2.1).

Design. Monocular SLAM gives camera poses in an arbitrary world: unknown up, unknown scale, no
floor. The wearer stands still, then squats fully and stands up again; from that segment:

1. **Segmentation.** The principal direction of the camera positions (the squat dominates them)
   orders the frames by height; the standing frames are those before the camera first drops by
   20 % of the squat depth.
2. **Up.** Two cues, each biased differently. The mean image-up axis ``-y_cam`` of the
   standing frames (the wearer stands upright, looking ahead) is off by the head's pitch: on the
   procedural squats 0.15 deg on average, std 1.8 deg (plus any mount pitch). The direction from
   the squat's lowest frames to the standing position leans backwards, because the head travels
   forward over the knees by 10-16 % of the drop: 5.5 deg on average (:data:`SQUAT_LEAN_DEG`),
   std 2.2 deg, hardly any sideways error. ``up_method="fused"`` (default) tilts the squat
   direction forward by :data:`SQUAT_LEAN_DEG` and averages it with the camera's up with
   inverse-variance weights (0.4 squat, 0.6 camera); ``"camera"`` and ``"squat"`` use one cue.
   On 38 held-out procedural subjects under a random similarity and per-frame noise (seeds
   200-207, 300-329; docs/trajectories.md): fused median 1.1 deg, 90th percentile 1.8 deg, max
   2.8 deg (92 % within 2 deg); camera alone median 1.2, p90 2.7, max 3.3 deg; squat alone
   median 5.6 deg.
3. **Height (in trajectory units).** The camera's drop along up from standing to the bottom of
   the squat, over the standing camera height, is an anthropometric ratio
   :data:`SQUAT_DROP_RATIO` (measured on the procedural squats, see below). With the standing
   camera height ``STANDING_CAM_HEIGHT_RATIO * height`` (1.585 m of 1.70 m, the head rig),
   ``height = drop / (SQUAT_DROP_RATIO * STANDING_CAM_HEIGHT_RATIO)``.
4. **Scale.** Monocular SLAM has no absolute length, so metres need one: the wearer's height
   when it is known (``height_m``), the trajectory's own scale when it is metric
   (``metric=True``), or else the reference height 1.70 m, the height every training body is
   normalised to (docs/conventions.md); the network's inputs (``g_t``, ``d / height``) do not
   depend on that choice.
5. **Floor.** The standing camera height below the standing camera position along up (the
   procedural wearer's standing camera is ~1 % below the rig's nominal height: ~2 cm).

:class:`Calibration` holds the result and the similarity ``T_ours_slam`` (``p_ours = s R p + t``)
that maps the trajectory into our world: +y up, metres, floor at ``y = 0``, the standing camera
above the origin facing +z. Metric gravity-aligned trajectories (VIO, Aria MPS) only need the
floor: :func:`floor_from_standing`.

The ratio. :data:`SQUAT_DROP_RATIO` = camera drop / standing camera height, measured with this
module's own estimator on the metric ground-truth head-camera trajectories of 150 procedural
subjects (seeds 0-149, ``generate_script([idle 3 s, squat 4 s])``, heights 1.50-1.95 m): mean
0.4019, std 0.0167 (4.2 %), range 0.355-0.443, no correlation with height (r = -0.05). That
spread (how deep people squat) bounds the height from a squat: 1 sigma is 4.2 % and 55 % of
subjects fall within 3 %. Pass ``squat_drop_ratio`` for a wearer whose own ratio is known (one
squat with a known height measures it).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, replace
from typing import Any, Literal

import numpy as np
from jaxtyping import Float

from egopose.atomic import json_dumps
from egopose.camera.rig import HeadRigConfig
from egopose.device.trajectory import Trajectory, TrajectoryError
from egopose.geometry import normalize
from egopose.skeleton.height import REFERENCE_HEIGHT_M

__all__ = [
    "SQUAT_DROP_RATIO",
    "SQUAT_DROP_RATIO_STD",
    "SQUAT_LEAN_DEG",
    "STANDING_CAM_HEIGHT_RATIO",
    "Calibration",
    "CalibrationError",
    "calibrate_squat",
    "floor_from_standing",
]

SQUAT_DROP_RATIO = 0.4019
"""Camera drop in a full squat / standing camera height (procedural squats, module docstring)."""

SQUAT_DROP_RATIO_STD = 0.0167
"""Standard deviation of :data:`SQUAT_DROP_RATIO` across subjects."""

SQUAT_LEAN_DEG = 5.5
"""Mean backward tilt of the stand-to-squat-bottom direction from vertical (procedural squats)."""

_FUSED_SQUAT_WEIGHT = 0.4  # inverse-variance weight of the squat cue (2.2 deg vs 1.8 deg std)

STANDING_CAM_HEIGHT_RATIO = (
    REFERENCE_HEIGHT_M - HeadRigConfig().eye_below_vertex_m
) / REFERENCE_HEIGHT_M
"""Standing camera height / body height of the head rig (1.585 / 1.70)."""

_STANDING_DROP_FRACTION = 0.2
_BOTTOM_FRACTION = 0.05
_MIN_FRAMES = 10
_MIN_DROP_OVER_SWAY = 10.0  # a squat drops ~0.6 m; standing sway and SLAM noise are mm-cm

UpMethod = Literal["fused", "camera", "squat"]


class CalibrationError(ValueError):
    """The segment does not look like a stand-then-squat."""


@dataclass(frozen=True, eq=False)
class Calibration:
    """Where up, the floor and the metre are in a trajectory's world.

    Attributes:
        up_world: ``(3,)`` unit up direction in the input trajectory's world.
        scale: metres per trajectory unit.
        height_m: the wearer's height (metres).
        height_traj: the wearer's height in trajectory units.
        standing_cam_height_m: the camera's height above the floor when standing (metres).
        floor_point_world: ``(3,)`` a floor point (below the standing camera), input world.
        floor_normal_world: ``(3,)`` the floor's normal (= ``up_world``).
        T_ours_slam: ``(4, 4)`` similarity ``[[s R, t], [0, 1]]`` from the input world to ours.
        height_source: ``"squat"`` (metric trajectory, height measured), ``"given"`` (the user's
            height), ``"assumed"`` (reference 1.70 m) or ``"standing"`` (metric, floor only).
        squat_drop_ratio: the ratio used.
        segment_s: ``(start, end)`` of the calibration segment.
    """

    up_world: Float[np.ndarray, " 3"]
    scale: float
    height_m: float
    height_traj: float
    standing_cam_height_m: float
    floor_point_world: Float[np.ndarray, " 3"]
    floor_normal_world: Float[np.ndarray, " 3"]
    T_ours_slam: Float[np.ndarray, "4 4"]
    height_source: str
    squat_drop_ratio: float
    segment_s: tuple[float, float]

    @property
    def R_ours_slam(self) -> Float[np.ndarray, "3 3"]:
        """``(3, 3)`` the rotation part of :attr:`T_ours_slam`."""
        return self.T_ours_slam[:3, :3] / self.scale

    def apply(self, trajectory: Trajectory) -> Trajectory:
        """``trajectory`` in our world: metres, +y up, floor at ``y = 0`` (poses stay rigid)."""
        R = self.R_ours_slam
        Ts = trajectory.Ts_world_cam.copy()
        Ts[:, :3, :3] = R @ trajectory.Ts_world_cam[:, :3, :3]
        Ts[:, :3, 3] = trajectory.p_world_cam @ self.T_ours_slam[:3, :3].T + self.T_ours_slam[:3, 3]
        return replace(
            trajectory,
            Ts_world_cam=Ts,
            metric=True,
            gravity_aligned=True,
            notes=f"{trajectory.notes}; calibrated (scale {self.scale:.6g} m/unit)",
        )

    def to_json(self) -> str:
        """A JSON document (arrays as lists)."""
        d: dict[str, Any] = asdict(self)
        for k, v in d.items():
            if isinstance(v, np.ndarray):
                d[k] = v.tolist()
        d["segment_s"] = list(self.segment_s)
        return json_dumps(d, indent=2)

    @classmethod
    def from_json(cls, text: str) -> Calibration:
        """Inverse of :meth:`to_json`."""
        d = json.loads(text)
        for k in ("up_world", "floor_point_world", "floor_normal_world", "T_ours_slam"):
            d[k] = np.asarray(d[k], dtype=np.float64)
        d["segment_s"] = tuple(float(x) for x in d["segment_s"])
        return cls(**d)


def _similarity(
    up: np.ndarray, forward: np.ndarray, floor_point: np.ndarray, scale: float
) -> np.ndarray:
    """``T_ours_slam`` taking ``up`` to +y, horizontal ``forward`` to +z, the floor point to 0."""
    y = normalize(up)
    z = forward - (forward @ y) * y
    if np.linalg.norm(z) < 1e-6:
        z = np.cross(y, [1.0, 0.0, 0.0]) if abs(y[0]) < 0.9 else np.cross(y, [0.0, 0.0, 1.0])
    z = normalize(z)
    x = np.cross(y, z)
    R = np.stack([x, y, z])  # rows: our axes in the input world
    T = np.eye(4)
    T[:3, :3] = scale * R
    T[:3, 3] = -scale * (R @ floor_point)
    return T


def calibrate_squat(
    trajectory: Trajectory,
    start_s: float,
    end_s: float,
    *,
    height_m: float | None = None,
    metric: bool | None = None,
    up_method: UpMethod = "fused",
    squat_drop_ratio: float = SQUAT_DROP_RATIO,
) -> Calibration:
    """Recover up, scale, height and floor from a stand-then-squat segment (module docstring).

    Args:
        trajectory: camera poses (any world, any scale).
        start_s, end_s: the segment: standing still, then one full squat.
        height_m: the wearer's height if known (sets the scale).
        metric: whether the trajectory is in metres (default: ``trajectory.metric``).
        up_method: ``"fused"``, ``"camera"`` or ``"squat"`` (module docstring).
        squat_drop_ratio: camera drop / standing camera height for this wearer.

    Returns:
        The :class:`Calibration`.

    Raises:
        CalibrationError: too few frames, no clear vertical motion, or no standing start.
    """
    if up_method not in ("fused", "camera", "squat"):
        raise ValueError(f"up_method must be 'fused', 'camera' or 'squat', got {up_method!r}")
    if not 0 < squat_drop_ratio < 1:
        raise ValueError(f"squat_drop_ratio must be in (0, 1), got {squat_drop_ratio}")
    if height_m is not None and not (math.isfinite(height_m) and 0.5 < height_m < 2.5):
        raise ValueError(f"height_m={height_m} is not a human height in metres")
    metric = trajectory.metric if metric is None else metric
    try:
        seg = trajectory.segment(start_s, end_s)
    except TrajectoryError as exc:
        raise CalibrationError(str(exc)) from None
    if seg.num_frames < _MIN_FRAMES:
        raise CalibrationError(
            f"segment [{start_s}, {end_s}] s has {seg.num_frames} frames, need {_MIN_FRAMES}"
        )
    P = seg.p_world_cam
    cam_up = -seg.Ts_world_cam[:, :3, 1]
    evals, evecs = np.linalg.eigh(np.cov((P - P.mean(0)).T))
    if not evals[-1] > 4.0 * evals[-2]:
        raise CalibrationError(
            f"segment [{start_s}, {end_s}] s shows no dominant vertical motion (principal "
            f"variances {evals[::-1].tolist()}); is there a squat in it?"
        )
    u0 = evecs[:, -1]
    if u0 @ cam_up.mean(0) < 0:
        u0 = -u0
    standing, bottom = _standing_and_bottom(seg, P @ u0, start_s, end_s)
    p_stand = P[standing].mean(0)
    up_camera = normalize(cam_up[standing].mean(0))
    up_squat = normalize(p_stand - P[bottom].mean(0))
    if up_method == "camera":
        up = up_camera
    elif up_method == "squat":
        up = up_squat
    else:
        forward = seg.Ts_world_cam[standing, :3, 2].mean(0)
        forward_perp = normalize(forward - (forward @ up_squat) * up_squat)
        up_lean = normalize(up_squat + math.tan(math.radians(SQUAT_LEAN_DEG)) * forward_perp)
        up = normalize(_FUSED_SQUAT_WEIGHT * up_lean + (1 - _FUSED_SQUAT_WEIGHT) * up_camera)
    h = P @ up
    drop_traj = float(np.median(h[standing]) - h[bottom].mean())
    sway_traj = float(np.std(h[standing]))
    if not drop_traj > _MIN_DROP_OVER_SWAY * sway_traj:
        raise CalibrationError(
            f"no squat in [{start_s}, {end_s}] s: the camera drops {drop_traj:.4g} along up, "
            f"under {_MIN_DROP_OVER_SWAY} x its standing sway ({sway_traj:.4g})"
        )
    height_traj = drop_traj / (squat_drop_ratio * STANDING_CAM_HEIGHT_RATIO)
    if height_m is not None:
        scale, source = height_m / height_traj, "given"
    elif metric:
        scale, height_m, source = 1.0, height_traj, "squat"
    else:
        scale, height_m, source = REFERENCE_HEIGHT_M / height_traj, REFERENCE_HEIGHT_M, "assumed"
    standing_cam_traj = STANDING_CAM_HEIGHT_RATIO * height_traj
    floor_point = p_stand - standing_cam_traj * up
    forward = seg.Ts_world_cam[standing, :3, 2].mean(0)
    return Calibration(
        up_world=up,
        scale=float(scale),
        height_m=float(height_m),
        height_traj=float(height_traj),
        standing_cam_height_m=float(STANDING_CAM_HEIGHT_RATIO * height_m),
        floor_point_world=floor_point,
        floor_normal_world=up.copy(),
        T_ours_slam=_similarity(up, forward, floor_point, float(scale)),
        height_source=source,
        squat_drop_ratio=float(squat_drop_ratio),
        segment_s=(float(start_s), float(end_s)),
    )


def _standing_and_bottom(
    seg: Trajectory, h: np.ndarray, start_s: float, end_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Masks of the standing frames (before the first drop) and the squat's lowest frames."""
    n = len(h)
    k_bottom = max(3, int(round(_BOTTOM_FRACTION * n)))
    order = np.argsort(h)
    bottom = np.zeros(n, dtype=bool)
    bottom[order[:k_bottom]] = True
    h_low = float(h[order[:k_bottom]].mean())
    head = max(3, n // 20)
    h_top = float(np.median(h[:head]))
    threshold = h_top - _STANDING_DROP_FRACTION * (h_top - h_low)
    if np.percentile(h, 98) - h_top > _STANDING_DROP_FRACTION * (h_top - h_low):
        raise CalibrationError(
            f"segment [{start_s}, {end_s}] s does not start standing: the camera rises "
            f"{float(np.percentile(h, 98) - h_top):.4g} above its starting height, against a "
            f"drop of {h_top - h_low:.4g}"
        )
    below = np.flatnonzero(h < threshold)
    first_drop = int(below[0]) if below.size else n
    if first_drop < 3:
        raise CalibrationError(
            f"segment [{start_s}, {end_s}] s does not start standing (the camera drops within "
            f"{first_drop} frames)"
        )
    standing = np.zeros(n, dtype=bool)
    standing[:first_drop] = True
    return standing, bottom


def floor_from_standing(
    trajectory: Trajectory,
    start_s: float,
    end_s: float,
    *,
    height_m: float = REFERENCE_HEIGHT_M,
) -> Calibration:
    """The floor of a metric, gravity-aligned trajectory (+y up) from a standing segment.

    The floor is ``STANDING_CAM_HEIGHT_RATIO * height_m`` below the mean standing camera
    position; up and scale stay as they are (``T_ours_slam`` is a vertical shift only).

    Raises:
        CalibrationError: the trajectory is not metric and gravity-aligned, or too short.
    """
    if not (trajectory.metric and trajectory.gravity_aligned):
        raise CalibrationError(
            f"{trajectory.source}: floor_from_standing needs a metric, gravity-aligned "
            f"trajectory (metric={trajectory.metric}, "
            f"gravity_aligned={trajectory.gravity_aligned}); use calibrate_squat"
        )
    if not (math.isfinite(height_m) and 0.5 < height_m < 2.5):
        raise ValueError(f"height_m={height_m} is not a human height in metres")
    try:
        seg = trajectory.segment(start_s, end_s)
    except TrajectoryError as exc:
        raise CalibrationError(str(exc)) from None
    up = np.array([0.0, 1.0, 0.0])
    standing_cam_m = STANDING_CAM_HEIGHT_RATIO * height_m
    p_stand = seg.p_world_cam.mean(0)
    floor_point = np.array([p_stand[0], p_stand[1] - standing_cam_m, p_stand[2]])
    T = np.eye(4)
    T[1, 3] = -floor_point[1]
    return Calibration(
        up_world=up,
        scale=1.0,
        height_m=float(height_m),
        height_traj=float(height_m),
        standing_cam_height_m=float(standing_cam_m),
        floor_point_world=floor_point,
        floor_normal_world=up.copy(),
        T_ours_slam=T,
        height_source="standing",
        squat_drop_ratio=SQUAT_DROP_RATIO,
        segment_s=(float(start_s), float(end_s)),
    )
