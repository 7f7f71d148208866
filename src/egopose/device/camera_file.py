"""Camera calibration files: the intrinsics of a real fisheye camera, from JSON.

:func:`read_camera_json` reads one of three spellings (our :meth:`FisheyeCamera.to_dict`,
OpenCV-fisheye ``K``/``D``, or plain equidistant) into a :class:`~egopose.camera.FisheyeCamera`
and names the file and the field when one is wrong (:class:`CameraFileError`). Geometry
conventions (OpenCV camera frame, pixel centres at integers): docs/conventions.md.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from egopose.camera import FisheyeCamera

__all__ = ["CameraFileError", "read_camera_json"]


class CameraFileError(ValueError):
    """A camera calibration file that cannot be used; the message names the file and field."""


_MODELS = ("kannala_brandt", "opencv_fisheye", "equidistant")
_MAX_SIDE_PX = 65536


def read_camera_json(path: str | os.PathLike[str]) -> FisheyeCamera:
    """The fisheye camera described by a JSON file.

    Accepted documents (``fov_deg``, the field of view the calibration holds over, defaults to
    180):

    * ``{"model": "kannala_brandt", "width", "height", "fx", "fy", "cx", "cy", "k": [k1..k4]}``
      (what :meth:`FisheyeCamera.to_dict` writes; the model key may be left out);
    * ``{"model": "opencv_fisheye", "width", "height", "K": 3×3, "D": [k1..k4]}``
      (``cv2.fisheye.calibrate`` output);
    * ``{"model": "equidistant", "width", "height", "fx", "fy", "cx", "cy"}`` (``r = f θ``).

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
    try:
        if model == "opencv_fisheye":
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
    return _check_size(path, camera)


def _check_size(path: Path, camera: FisheyeCamera) -> FisheyeCamera:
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
