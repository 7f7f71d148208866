"""The virtual head camera: a front-facing fisheye rigidly attached between the eyes (paper 3.5).

Design. The camera is a fixed transform ``T_head_cam`` in the head frame of
:class:`~egopose.skeleton.types.BodyPoses` (origin at the head joint, the head's pivot; columns of
``R_world_head`` = wearer's left ``l``, up ``u``, forward ``f``), so that per frame
``T_world_cam = T_world_head @ T_head_cam``. Everything is in our conventions (docs/conventions.md):
+y-up world with the floor at ``y = 0``, metres, column vectors, OpenCV camera frame
``z_cam = f``, ``y_cam = -u``, ``x_cam = f x u`` (the wearer's right).

Where the eyes are. The head frame's origin is the skeleton's head joint, which sits low in the
head (near the atlanto-occipital joint), and mocap rigs differ in how high. The top of the head
(vertex) is the one head landmark that every rig gives us (``p_world_head_top_m``), and the body's
height is normalised to it. So the camera is placed relative to the vertex:

* ``eye_below_vertex_m = 0.115`` along ``-u``: the vertex-to-pupil height of an adult. Adult
  surveys put stature minus standing eye height at roughly 11-12 cm (e.g. Pheasant &
  Haslegrave, *Bodyspace*, British adults: about 1740 - 1630 = 11 cm for men), and the classical
  head canon (pupils at half of the ~23 cm vertex-to-chin head height) gives 11.5 cm. At the
  1.70 m reference height this puts the camera at 1.70 - 0.115 = 1.585 m when standing.
* ``eye_forward_m = 0.085`` along ``f``, measured from the head's vertical axis (the line through
  the head joint along ``u``). The head joint lies roughly under the ear (tragion); adult head
  length (glabella to the back of the skull) is about 19-20 cm with the tragion about 9-10 cm
  behind the glabella, so a camera between the eyes, at the nasal bridge just behind the
  glabella, is 8-9 cm in front of that axis.
* ``eye_lateral_m = 0.0`` along ``l``: centred between the eyes.

The vertex's height above the head joint along ``u`` is measured from the body (the median over
frames of ``u · (p_head_top - p_head)``, which is constant for a rigid head), so the offsets are
independent of where a rig puts its head joint. The offsets are anthropometric numbers for the
1.70 m reference body and are scaled by ``height_m / reference_height_m`` (a no-op on
height-normalised bodies).

Mount angles. ``mount_pitch_deg`` (positive tilts the optical axis down, towards the chest),
``mount_yaw_deg`` (positive turns it to the wearer's left) and ``mount_roll_deg`` (positive turns
the image up vector towards the wearer's right) rotate the camera in the head frame:
``R_head_cam = Ry(yaw) @ Rx(pitch) @ Rz(roll) @ R_head_cam0`` with ``R_head_cam0`` the ideal
mount (columns ``-l, -u, f``). :func:`sample_mount_jitter` draws per-subject mount errors.

Which f and u. The trajectory's ``f_body``/``u_body`` are the **camera's** axes (``f = z_cam``,
``u = -y_cam``), following the paper ("the camera's -z and y axes are aligned with the two head
orientation vectors"). Without jitter they are the head's axes; with jitter they are the tilted
camera's, which is what a model that only sees the camera can observe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from jaxtyping import Float

from egopose.geometry import make_transform, rot_x, rot_y, rot_z
from egopose.skeleton.height import REFERENCE_HEIGHT_M
from egopose.skeleton.types import BodyPoses

__all__ = [
    "CameraTrajectory",
    "HeadRigConfig",
    "head_camera",
    "sample_mount_jitter",
]

# The ideal mount in head axes (l, u, f): x_cam = f x u = -l, y_cam = -u, z_cam = f.
_R_HEAD_CAM0 = np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])

_MAX_MOUNT_ANGLE_DEG = 45.0


@dataclass(frozen=True)
class HeadRigConfig:
    """Where the virtual camera sits on the head and how it is tilted (see the module docstring).

    Attributes:
        eye_below_vertex_m: camera distance below the top of the head along ``-u``.
        eye_forward_m: camera distance in front of the head's vertical axis along ``f``.
        eye_lateral_m: camera offset towards the wearer's left along ``l`` (0 = between the eyes).
        mount_pitch_deg: optical axis tilt, positive = down towards the chest.
        mount_yaw_deg: optical axis turn, positive = to the wearer's left.
        mount_roll_deg: rotation about the optical axis, positive = image up towards the right.
        reference_height_m: body height the offsets are stated for; they scale with
            ``height_m / reference_height_m``.
    """

    eye_below_vertex_m: float = 0.115
    eye_forward_m: float = 0.085
    eye_lateral_m: float = 0.0
    mount_pitch_deg: float = 0.0
    mount_yaw_deg: float = 0.0
    mount_roll_deg: float = 0.0
    reference_height_m: float = REFERENCE_HEIGHT_M

    def __post_init__(self) -> None:
        for name in (
            "eye_below_vertex_m",
            "eye_forward_m",
            "eye_lateral_m",
            "mount_pitch_deg",
            "mount_yaw_deg",
            "mount_roll_deg",
            "reference_height_m",
        ):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"HeadRigConfig.{name} must be finite, got {value}")
        if not 0.02 <= self.eye_below_vertex_m <= 0.25:
            raise ValueError(
                f"HeadRigConfig.eye_below_vertex_m={self.eye_below_vertex_m} is outside "
                "[0.02, 0.25] m (the eyes are on the face)"
            )
        if not 0.0 <= self.eye_forward_m <= 0.2:
            raise ValueError(
                f"HeadRigConfig.eye_forward_m={self.eye_forward_m} is outside [0, 0.2] m"
            )
        if abs(self.eye_lateral_m) > 0.05:
            raise ValueError(
                f"HeadRigConfig.eye_lateral_m={self.eye_lateral_m} is outside [-0.05, 0.05] m"
            )
        for name in ("mount_pitch_deg", "mount_yaw_deg", "mount_roll_deg"):
            value = getattr(self, name)
            if abs(value) > _MAX_MOUNT_ANGLE_DEG:
                raise ValueError(
                    f"HeadRigConfig.{name}={value} exceeds ±{_MAX_MOUNT_ANGLE_DEG} deg "
                    "(a front-facing mount)"
                )
        if not self.reference_height_m > 0:
            raise ValueError(
                f"HeadRigConfig.reference_height_m must be positive, got {self.reference_height_m}"
            )

    @property
    def R_head_cam(self) -> np.ndarray:
        """``(3, 3)`` camera orientation in the head frame (mount angles applied)."""
        R_mount = (
            rot_y(math.radians(self.mount_yaw_deg))
            @ rot_x(math.radians(self.mount_pitch_deg))
            @ rot_z(math.radians(self.mount_roll_deg))
        )
        return R_mount @ _R_HEAD_CAM0


@dataclass(frozen=True, eq=False)
class CameraTrajectory:
    """The head camera's pose per frame.

    Attributes:
        Ts_world_cam: ``(N, 4, 4)`` camera pose in the world (OpenCV camera frame).
        f_body: ``(N, 3)`` the camera's forward axis ``z_cam`` in the body-local frame.
        u_body: ``(N, 3)`` the camera's up axis ``-y_cam`` in the body-local frame.
        cam_height_m: ``(N,)`` camera height above the floor (world ``y``).
        standing_cam_height_m: camera height of this body standing upright in this rig, from the
            body's proportions (``height_m`` and the rig offsets), not from the sequence.
        fps: frame rate.
        T_head_cam: ``(4, 4)`` the rig's fixed camera pose in the head frame.
        config: the rig that produced it.
    """

    Ts_world_cam: Float[np.ndarray, "n 4 4"]
    f_body: Float[np.ndarray, "n 3"]
    u_body: Float[np.ndarray, "n 3"]
    cam_height_m: Float[np.ndarray, " n"]
    standing_cam_height_m: float
    fps: float
    T_head_cam: Float[np.ndarray, "4 4"]
    config: HeadRigConfig

    def __post_init__(self) -> None:
        N = self.Ts_world_cam.shape[0]
        if self.Ts_world_cam.shape != (N, 4, 4):
            raise ValueError(f"Ts_world_cam has shape {self.Ts_world_cam.shape}, want (N, 4, 4)")
        for name in ("f_body", "u_body"):
            if getattr(self, name).shape != (N, 3):
                raise ValueError(f"{name} has shape {getattr(self, name).shape}, want ({N}, 3)")
        if self.cam_height_m.shape != (N,):
            raise ValueError(f"cam_height_m has shape {self.cam_height_m.shape}, want ({N},)")
        if not self.fps > 0:
            raise ValueError(f"fps must be positive, got {self.fps}")

    @property
    def num_frames(self) -> int:
        return int(self.Ts_world_cam.shape[0])

    @property
    def f_world(self) -> np.ndarray:
        """``(N, 3)`` optical axis in the world."""
        return self.Ts_world_cam[:, :3, 2]

    @property
    def u_world(self) -> np.ndarray:
        """``(N, 3)`` image up axis in the world."""
        return -self.Ts_world_cam[:, :3, 1]


def _vertex_above_pivot_m(body: BodyPoses) -> float:
    """Height of the head top above the head joint along ``u`` (rigid, so one number)."""
    d_world = np.asarray(body.p_world_head_top_m) - np.asarray(body.p_world_head_m)
    along_u = np.einsum("ni,ni->n", d_world, body.u_world)
    return float(np.median(along_u))


def head_camera(body: BodyPoses, config: HeadRigConfig | None = None) -> CameraTrajectory:
    """Attach the virtual camera to ``body`` and return its trajectory.

    Args:
        body: the wearer, in our conventions (height-normalised, floor at ``y = 0``).
        config: the rig; defaults to :class:`HeadRigConfig()` (anthropometric mean, no jitter).

    Returns:
        The camera's poses, its ``f``/``u`` (the camera's axes) in the body-local frame, its
        height above the floor and the standing camera height of this body.

    Example:
        For a body standing upright at ``height_m = 1.70`` the camera is at about 1.585 m, with
        ``f_body ≈ (0, 0, 1)`` and ``u_body ≈ (0, 1, 0)``.
    """
    config = HeadRigConfig() if config is None else config
    if body.num_frames < 1:
        raise ValueError("body has no frames")
    scale = body.height_m / config.reference_height_m
    vertex_u_m = _vertex_above_pivot_m(body)
    p_head_cam = np.array(
        [
            config.eye_lateral_m * scale,
            vertex_u_m - config.eye_below_vertex_m * scale,
            config.eye_forward_m * scale,
        ]
    )
    T_head_cam = make_transform(config.R_head_cam, p_head_cam)
    Ts_world_cam = body.Ts_world_head @ T_head_cam

    R_body_world = np.swapaxes(np.asarray(body.Ts_world_body)[:, :3, :3], -1, -2)
    f_body = np.einsum("nij,nj->ni", R_body_world, Ts_world_cam[:, :3, 2])
    u_body = np.einsum("nij,nj->ni", R_body_world, -Ts_world_cam[:, :3, 1])

    # Standing upright, u is world up and the vertex is at height_m, so the camera is the rig's
    # vertical offset below it; the lateral/forward offsets and the mount angles do not change it.
    standing_cam_height_m = float(body.height_m - config.eye_below_vertex_m * scale)
    return CameraTrajectory(
        Ts_world_cam=Ts_world_cam,
        f_body=f_body,
        u_body=u_body,
        cam_height_m=Ts_world_cam[:, 1, 3].copy(),
        standing_cam_height_m=standing_cam_height_m,
        fps=float(body.fps),
        T_head_cam=T_head_cam,
        config=config,
    )


def sample_mount_jitter(
    rng: np.random.Generator | int | None,
    base: HeadRigConfig | None = None,
    *,
    pitch_std_deg: float = 5.0,
    yaw_std_deg: float = 3.0,
    roll_std_deg: float = 2.0,
    offset_std_m: float = 0.005,
    max_sigma: float = 3.0,
) -> HeadRigConfig:
    """A per-subject rig: ``base`` with Gaussian mount errors, truncated at ``max_sigma``.

    Pitch, yaw and roll are perturbed by their standard deviations; the three position offsets
    (below the vertex, forward, lateral) by ``offset_std_m`` each. Defaults model a glasses-like
    frame that sits a few degrees and a few millimetres differently on every face.

    Args:
        rng: a generator, or a seed (int) for a fresh ``np.random.default_rng(seed)``.
        base: the mean rig (default :class:`HeadRigConfig()`).
        pitch_std_deg, yaw_std_deg, roll_std_deg: angular standard deviations (deg, >= 0).
        offset_std_m: standard deviation of each position offset (m, >= 0).
        max_sigma: draws are clipped to ``±max_sigma`` standard deviations (> 0).

    Returns:
        A validated :class:`HeadRigConfig`; the same seed gives the same rig.
    """
    base = HeadRigConfig() if base is None else base
    stds = {
        "pitch_std_deg": pitch_std_deg,
        "yaw_std_deg": yaw_std_deg,
        "roll_std_deg": roll_std_deg,
        "offset_std_m": offset_std_m,
    }
    for name, value in stds.items():
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be finite and >= 0, got {value}")
    if not max_sigma > 0:
        raise ValueError(f"max_sigma must be positive, got {max_sigma}")
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    z = np.clip(gen.standard_normal(6), -max_sigma, max_sigma)
    return replace(
        base,
        mount_pitch_deg=base.mount_pitch_deg + pitch_std_deg * float(z[0]),
        mount_yaw_deg=base.mount_yaw_deg + yaw_std_deg * float(z[1]),
        mount_roll_deg=base.mount_roll_deg + roll_std_deg * float(z[2]),
        eye_below_vertex_m=base.eye_below_vertex_m + offset_std_m * float(z[3]),
        eye_forward_m=base.eye_forward_m + offset_std_m * float(z[4]),
        eye_lateral_m=base.eye_lateral_m + offset_std_m * float(z[5]),
    )
