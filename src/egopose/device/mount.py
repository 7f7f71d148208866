"""How a real camera is mounted relative to the training camera: the rotation ``R_train_cam``.

A real camera may look down from a cap's brim or sit tilted on glasses, while the networks were
trained with a camera that looks along the head's facing direction ``f`` (docs/camera.md, the
head rig). ``R_train_cam`` is the real camera's orientation in the training camera's frame (its
columns are the real camera's axes in that frame; docs/conventions.md, "Mounted cameras"):

* the image: a training-camera ray ``d_train`` is ``R_train_cam.T @ d_train`` in the real camera
  (:class:`egopose.device.LensRemap`);
* the trajectory: the tracked real camera becomes the training camera by
  ``T_world_train = T_world_cam @ T_cam_train`` with ``T_cam_train = [R_train_camᵀ | 0]``
  (:func:`training_camera_trajectory`); the motion history image and global repositioning use it.

Only the rotation is modelled: the few centimetres between the real camera and the rig's
camera point are left out. :func:`tilt_rotation` is the common case, a pitch about the camera's
``x`` axis (positive: the real camera looks *down*).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from jaxtyping import Float
from scipy.spatial.transform import Rotation

from egopose.device.trajectory import Trajectory

__all__ = [
    "rotation_matrix",
    "tilt_deg",
    "tilt_rotation",
    "training_camera_poses",
    "training_camera_trajectory",
]

_ORTHONORMAL_TOL = 1e-6


def tilt_rotation(pitch_deg: float) -> Float[np.ndarray, "3 3"]:
    """``R_train_cam`` of a real camera pitched ``pitch_deg`` below the training camera.

    A rotation about the camera's ``x`` axis (image right) by ``−pitch_deg``: the real optical
    axis is ``(0, sin p, cos p)`` in the training frame (``+y`` is down in the OpenCV frame).
    """
    p = float(pitch_deg)
    if not math.isfinite(p):
        raise ValueError(f"the camera tilt must be finite degrees, got {pitch_deg!r}")
    return Rotation.from_euler("x", -p, degrees=True).as_matrix()


def rotation_matrix(value: Any, name: str = "R_train_cam") -> Float[np.ndarray, "3 3"]:
    """``value`` as a proper 3×3 rotation (re-orthonormalised by SciPy).

    Raises:
        ValueError: not 3×3 numbers, not orthonormal within 1e-6, or a reflection; the message
            names ``name``.
    """
    try:
        R = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 3x3 matrix of numbers, got {value!r}") from None
    if R.shape != (3, 3):
        raise ValueError(f"{name} must be a 3x3 matrix (rows), got shape {R.shape}")
    if not np.all(np.isfinite(R)):
        raise ValueError(f"{name} must be finite, got {R.tolist()}")
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    if err > _ORTHONORMAL_TOL or np.linalg.det(R) < 0:
        raise ValueError(
            f"{name} is not a rotation matrix (|RᵀR − I| = {err:.2g}, det = "
            f"{np.linalg.det(R):.4g}; want orthonormal rows within {_ORTHONORMAL_TOL:g}, det +1)"
        )
    return Rotation.from_matrix(R).as_matrix()


def tilt_deg(R_train_cam: Float[np.ndarray, "3 3"]) -> float:
    """The angle between the real and the training camera's optical axes (degrees)."""
    cos = float(np.clip(np.asarray(R_train_cam, np.float64)[2, 2], -1.0, 1.0))
    return math.degrees(math.acos(cos))


def training_camera_poses(
    Ts_world_cam: Float[np.ndarray, "*n 4 4"], R_train_cam: Float[np.ndarray, "3 3"]
) -> Float[np.ndarray, "*n 4 4"]:
    """``T_world_train = T_world_cam @ T_cam_train`` (the position kept, the axes rotated)."""
    T = np.array(Ts_world_cam, dtype=np.float64)
    T[..., :3, :3] = T[..., :3, :3] @ np.asarray(R_train_cam, np.float64).T
    return T


def training_camera_trajectory(
    trajectory: Trajectory, R_train_cam: Float[np.ndarray, "3 3"]
) -> Trajectory:
    """The trajectory of the training camera rigidly mounted with the tracked one (module
    docstring); interpolating it equals rotating the interpolated real camera (slerp commutes
    with a constant right factor)."""
    if np.array_equal(R_train_cam, np.eye(3)):
        return trajectory
    return dataclasses.replace(
        trajectory,
        Ts_world_cam=training_camera_poses(trajectory.Ts_world_cam, R_train_cam),
        notes=f"{trajectory.notes}; turned into the training camera "
        f"(tilt {tilt_deg(R_train_cam):.3g} deg)",
    )
