"""Camera calibration files: the intrinsics of a real camera and its mounting, from JSON.

:func:`read_camera_file` reads one of four spellings (our :meth:`FisheyeCamera.to_dict`,
OpenCV-fisheye ``K``/``D``, plain equidistant, or an OCamCalib omnidirectional lens) into a
:data:`~egopose.camera.CameraModel`, with the optional mounting rotation ``R_train_cam``
(:mod:`egopose.device.mount`), and names the file and the field when one is wrong
(:class:`CameraFileError`); :func:`read_camera_json` is its lens alone. Geometry conventions
(OpenCV camera frame, pixel centres at integers, ``R_train_cam``): docs/conventions.md; the
fields of each model: docs/camera.md.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from jaxtyping import Float

from egopose.camera import CameraModel, FisheyeCamera, OCamCamera
from egopose.device.mount import rotation_matrix

__all__ = ["CameraFile", "CameraFileError", "read_camera_file", "read_camera_json"]


class CameraFileError(ValueError):
    """A camera calibration file that cannot be used; the message names the file and field."""


_MODELS = ("kannala_brandt", "opencv_fisheye", "equidistant", "ocamcalib")
_MAX_SIDE_PX = 65536
_MOUNT_FIELD = "R_train_cam"


@dataclass(frozen=True, eq=False)
class CameraFile:
    """What a camera file says.

    Attributes:
        path: the file.
        lens: the real camera's lens and image size.
        R_train_cam: ``(3, 3)`` the real camera's orientation in the training camera's frame
            (identity when the file gives none; :mod:`egopose.device.mount`).
    """

    path: Path
    lens: CameraModel
    R_train_cam: Float[np.ndarray, "3 3"]

    @property
    def mounted(self) -> bool:
        """Whether the file gives a mounting rotation other than the identity."""
        return not np.array_equal(self.R_train_cam, np.eye(3))


def read_camera_json(path: str | os.PathLike[str]) -> CameraModel:
    """The lens of a camera file (:func:`read_camera_file`; its ``R_train_cam`` left out)."""
    return read_camera_file(path).lens


def read_camera_file(path: str | os.PathLike[str]) -> CameraFile:
    """The camera described by a JSON file.

    Accepted documents (``fov_deg``, the field of view the calibration holds over, defaults to
    180; every model may also give ``"R_train_cam"``, a 3×3 rotation as a list of rows):

    * ``{"model": "kannala_brandt", "width", "height", "fx", "fy", "cx", "cy", "k": [k1..k4]}``
      (what :meth:`FisheyeCamera.to_dict` writes; the model key may be left out);
    * ``{"model": "opencv_fisheye", "width", "height", "K": 3×3, "D": [k1..k4]}``
      (``cv2.fisheye.calibrate`` output);
    * ``{"model": "equidistant", "width", "height", "fx", "fy", "cx", "cy"}`` (``r = f θ``);
    * ``{"model": "ocamcalib", "width", "height", "cx", "cy", "poly": [a0, a1, ...]}`` with
      optional ``"invpol"`` and the affine ``"c", "d", "e"`` (:class:`OCamCamera`; ``cx`` is the
      column, OCamCalib's ``yc``, and ``cy`` the row, its ``xc``).

    Raises:
        CameraFileError: unreadable JSON, an unknown model, a missing/unknown/bad field.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise CameraFileError(f"{path}: cannot read ({exc})") from None
    except json.JSONDecodeError as exc:
        raise CameraFileError(f"{path}:{exc.lineno}: not JSON ({exc.msg})") from None
    except RecursionError:
        raise CameraFileError(f"{path}: not JSON (nested too deeply)") from None
    if not isinstance(data, dict):
        raise CameraFileError(f"{path}: want a JSON object, got {type(data).__name__}")
    model = data.get("model", "kannala_brandt")
    if model not in _MODELS:
        raise CameraFileError(f"{path}: field 'model' is {model!r}; want one of {_MODELS}")
    R_train_cam = np.eye(3)
    if _MOUNT_FIELD in data:
        data = dict(data)
        try:
            R_train_cam = rotation_matrix(data.pop(_MOUNT_FIELD), _MOUNT_FIELD)
        except ValueError as exc:
            raise CameraFileError(f"{path}: field {_MOUNT_FIELD!r}: {exc}") from None
    camera: CameraModel
    try:
        if model == "ocamcalib":
            camera = OCamCamera.from_dict(data)
        elif model == "opencv_fisheye":
            _check_fields(data, {"model", "width", "height", "K", "D"}, {"fov_deg"})
            camera = FisheyeCamera.from_opencv(
                data["K"],
                data["D"],
                int(data["width"]),
                int(data["height"]),
                float(data.get("fov_deg", 180.0)),
            )
        else:
            if model == "equidistant":
                required = {"model", "width", "height", "fx", "fy", "cx", "cy"}
                _check_fields(data, required, {"fov_deg"})
                data = {**data, "model": "kannala_brandt", "k": [0.0, 0.0, 0.0, 0.0]}
            camera = FisheyeCamera.from_dict(data)
    except (TypeError, ValueError, KeyError, OverflowError) as exc:
        raise CameraFileError(f"{path}: {exc}") from None
    return CameraFile(path, _check_size(path, camera), R_train_cam)


def _check_size(path: Path, camera: CameraModel) -> CameraModel:
    """Refuse an image size no real camera has (a damaged number would allocate it later)."""
    for name in ("width", "height"):
        if not getattr(camera, name) <= _MAX_SIDE_PX:
            raise CameraFileError(
                f"{path}: field {name!r} is {getattr(camera, name)} px; want at most {_MAX_SIDE_PX}"
            )
    return camera


def _check_fields(data: dict[str, Any], required: set[str], optional: set[str]) -> None:
    if missing := sorted(required - set(data)):
        raise ValueError(f"missing field(s) {missing}")
    if unknown := sorted(set(data) - required - optional):
        raise ValueError(f"unknown field(s) {unknown}")
