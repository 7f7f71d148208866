"""The user's camera on the command line: ``--camera CAM.json`` and ``--camera-tilt-deg``, read
alike by ``egopose infer``, ``egopose calibrate`` and ``egopose show mask``.

The mounting rotation comes from one place: the camera file's ``R_train_cam`` or
``--camera-tilt-deg`` (:func:`egopose.device.tilt_rotation`), never both (docs/camera.md,
"Mounted cameras").
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from egopose.commands.errors import BadArgument
from egopose.device import CameraFile, read_camera_file, tilt_rotation

__all__ = ["read_user_camera", "user_mount"]


def read_user_camera(camera: Path, tilt_deg: float | None) -> CameraFile:
    """The camera file with the mounting rotation of the command line.

    Raises:
        BadArgument: ``camera`` is not a file, or both the file and ``--camera-tilt-deg`` give a
            rotation.
        CameraFileError: the file cannot be used (bad data).
    """
    if not camera.is_file():
        raise BadArgument(f"--camera {camera}: no such file")
    cam = read_camera_file(camera)
    if tilt_deg is None:
        return cam
    if cam.mounted:
        raise BadArgument(
            f"--camera-tilt-deg {tilt_deg:g}: {camera} already gives R_train_cam; give the "
            "rotation in one place"
        )
    return dataclasses.replace(cam, R_train_cam=_tilt(tilt_deg))


def user_mount(camera: Path | None, tilt_deg: float | None) -> np.ndarray:
    """``R_train_cam`` from an optional camera file and ``--camera-tilt-deg`` (identity: none);
    the errors of :func:`read_user_camera`."""
    if camera is not None:
        return read_user_camera(camera, tilt_deg).R_train_cam
    return np.eye(3) if tilt_deg is None else _tilt(tilt_deg)


def _tilt(tilt_deg: float) -> np.ndarray:
    try:
        return tilt_rotation(tilt_deg)
    except ValueError as exc:
        raise BadArgument(f"--camera-tilt-deg: {exc}") from exc
