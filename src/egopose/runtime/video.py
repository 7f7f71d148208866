"""Fisheye video in and out: camera calibration files, lens remapping, decoding, writing.

Geometry conventions (OpenCV camera frame, pixel centres at integers): docs/conventions.md.

* :func:`read_camera_json` reads the intrinsics of a real fisheye camera in one of three
  spellings (our :meth:`FisheyeCamera.to_dict`, OpenCV-fisheye ``K``/``D``, or plain
  equidistant) and names the file and the field when one is wrong.
* :class:`LensRemap` resamples an image of one fisheye camera into another: for every pixel of
  the *target* (the camera the run was trained with) the ray through its centre is projected
  into the *source* (the real lens) and sampled bilinearly (``cv2.remap``). Target pixels whose
  ray the source does not see, or that lie outside the target's own image circle, are black, as
  outside the circle in training. A source with more than twice the target's pixel density is
  first area-averaged by the integer factor ``floor(density)`` (with
  :meth:`FisheyeCamera.scaled`, which keeps the pixel-centre rule), so a 1408-px Aria frame does
  not alias into 256 px. The remap is exact in geometry: an image of a scene rendered with the
  source lens and remapped equals the same scene rendered with the target lens, up to
  resampling (tested).
* :func:`iter_video` decodes a video with OpenCV (``opencv-python-headless``, FFmpeg inside):
  RGB frames with their presentation times in seconds.
* :class:`VideoWriter` writes RGB frames to a temporary file beside the target and renames it
  when closed cleanly, so an interrupted run never leaves a truncated video under the final
  name.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from egopose.atomic import _file_mode
from egopose.camera import FisheyeCamera

__all__ = [
    "CameraFileError",
    "LensRemap",
    "VideoError",
    "VideoWriter",
    "iter_video",
    "read_camera_json",
    "video_info",
]


class CameraFileError(ValueError):
    """A camera calibration file that cannot be used; the message names the file and field."""


class VideoError(RuntimeError):
    """A video that cannot be opened or written."""


_MODELS = ("kannala_brandt", "opencv_fisheye", "equidistant")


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
    if not isinstance(data, dict):
        raise CameraFileError(f"{path}: want a JSON object, got {type(data).__name__}")
    model = data.get("model", "kannala_brandt")
    if model not in _MODELS:
        raise CameraFileError(f"{path}: field 'model' is {model!r}; want one of {_MODELS}")
    try:
        if model == "opencv_fisheye":
            _check_fields(data, {"model", "width", "height", "K", "D"}, {"fov_deg"})
            return FisheyeCamera.from_opencv(
                data["K"],
                data["D"],
                int(data["width"]),
                int(data["height"]),
                float(data.get("fov_deg", 180.0)),
            )
        if model == "equidistant":
            _check_fields(data, {"model", "width", "height", "fx", "fy", "cx", "cy"}, {"fov_deg"})
            data = {**data, "model": "kannala_brandt", "k": [0.0, 0.0, 0.0, 0.0]}
        return FisheyeCamera.from_dict(data)
    except (TypeError, ValueError, KeyError) as exc:
        raise CameraFileError(f"{path}: {exc}") from None


def _check_fields(data: dict[str, Any], required: set[str], optional: set[str]) -> None:
    if missing := sorted(required - set(data)):
        raise ValueError(f"missing field(s) {missing}")
    if unknown := sorted(set(data) - required - optional):
        raise ValueError(f"unknown field(s) {unknown}")


@dataclass(frozen=True, eq=False)
class LensRemap:
    """Resample images of ``source`` into ``target`` (module docstring).

    Attributes:
        source: the real camera (the video's lens and size).
        target: the camera the images are wanted in (the run's training camera).
        prescale: the integer factor the source image is area-averaged by first (1: none).
        map_x, map_y: ``(H_t, W_t)`` float32 source pixel of every target pixel (``-1``: none).
        coverage: fraction of the target's image circle the source sees.
    """

    source: FisheyeCamera
    target: FisheyeCamera
    prescale: int
    map_x: np.ndarray
    map_y: np.ndarray
    coverage: float

    @classmethod
    def between(cls, source: FisheyeCamera, target: FisheyeCamera) -> LensRemap:
        """The remap from ``source`` images to ``target`` images (same optical centre and axes)."""
        density = min(source.fx / target.fx, source.fy / target.fy)
        prescale = int(math.floor(density)) if density >= 2.0 else 1
        src = source
        if prescale > 1:
            src = source.scaled(source.width // prescale, source.height // prescale)
        rays = target.pixel_rays()
        inside = target.valid_mask()
        uv, seen = src.project(rays)
        uv = np.asarray(uv, dtype=np.float64)
        ok = np.asarray(seen, bool) & inside
        ok &= (uv[..., 0] >= -0.5) & (uv[..., 0] <= src.width - 0.5)
        ok &= (uv[..., 1] >= -0.5) & (uv[..., 1] <= src.height - 0.5)
        map_x = np.where(ok, uv[..., 0], -1.0).astype(np.float32)
        map_y = np.where(ok, uv[..., 1], -1.0).astype(np.float32)
        coverage = float(ok.sum() / max(int(inside.sum()), 1))
        return cls(source, target, prescale, map_x, map_y, coverage)

    def __call__(self, image: np.ndarray) -> np.ndarray:
        """``(H_s, W_s, C)`` source image → ``(H_t, W_t, C)`` target image (same dtype)."""
        import cv2

        img = np.asarray(image)
        if img.ndim != 3 or img.shape[:2] != (self.source.height, self.source.width):
            raise ValueError(
                f"image has shape {img.shape}; the source camera is "
                f"{self.source.width}x{self.source.height} (W x H) with channels last"
            )
        if self.prescale > 1:
            size = (self.source.width // self.prescale, self.source.height // self.prescale)
            img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
        out = cv2.remap(
            img,
            self.map_x,
            self.map_y,
            interpolation=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        return out.reshape(self.target.height, self.target.width, -1)


def video_info(path: str | os.PathLike[str]) -> dict[str, Any]:
    """``{"width", "height", "fps", "frames"}`` as the container reports them.

    Raises:
        VideoError: the file cannot be opened as a video.
    """
    import cv2

    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise VideoError(f"{path}: cannot open as a video (OpenCV/FFmpeg)")
        return {
            "width": int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
            "height": int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)),
            "fps": float(cap.get(cv2.CAP_PROP_FPS)),
            "frames": int(cap.get(cv2.CAP_PROP_FRAME_COUNT)),
        }
    finally:
        cap.release()


def iter_video(path: str | os.PathLike[str]) -> Iterator[tuple[int, float, np.ndarray]]:
    """``(index, time_s, rgb)`` for every frame: ``rgb`` ``(H, W, 3)`` uint8, ``time_s`` the
    presentation time (from the container; ``index / fps`` when it reports none).

    Raises:
        VideoError: the file cannot be opened, or holds no frame.
    """
    import cv2

    if not Path(path).is_file():
        raise VideoError(f"{path}: no such file")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise VideoError(f"{path}: cannot open as a video (OpenCV/FFmpeg)")
    fps = float(cap.get(cv2.CAP_PROP_FPS)) or 30.0
    index = 0
    last = -math.inf
    try:
        while True:
            ok, bgr = cap.read()
            if not ok:
                break
            t = float(cap.get(cv2.CAP_PROP_POS_MSEC)) / 1000.0
            if not math.isfinite(t) or t <= last or (t == 0.0 and index > 0):
                t = index / fps
            last = t
            yield index, t, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            index += 1
    finally:
        cap.release()
    if index == 0:
        raise VideoError(f"{path}: no frame could be decoded")


class VideoWriter:
    """Write RGB frames to ``path`` (``.mp4``: MPEG-4 part 2, ``.avi``: MJPG, ``.mkv``: FFV1
    lossless); the file appears under its name only when :meth:`close` succeeds."""

    _CODECS = {".mp4": "mp4v", ".avi": "MJPG", ".mkv": "FFV1"}

    def __init__(self, path: str | os.PathLike[str], fps: float, size: tuple[int, int]) -> None:
        import cv2

        self.path = Path(path)
        codec = self._CODECS.get(self.path.suffix.lower())
        if codec is None:
            raise VideoError(f"{path}: want one of {', '.join(self._CODECS)}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(
            prefix=f".{self.path.stem}.", suffix=self.path.suffix, dir=self.path.parent
        )
        os.fchmod(fd, _file_mode())
        os.close(fd)
        self._tmp = Path(tmp)
        self.size = (int(size[0]), int(size[1]))
        self._writer = cv2.VideoWriter(str(self._tmp), cv2.VideoWriter_fourcc(*codec), fps, size)
        if not self._writer.isOpened():
            self._tmp.unlink(missing_ok=True)
            raise VideoError(f"{path}: OpenCV cannot write {codec} video here")
        self.frames = 0

    def write(self, rgb: np.ndarray) -> None:
        import cv2

        rgb = np.asarray(rgb)
        if rgb.shape != (self.size[1], self.size[0], 3) or rgb.dtype != np.uint8:
            raise ValueError(
                f"frame {self.frames}: shape {rgb.shape} {rgb.dtype}, want "
                f"({self.size[1]}, {self.size[0]}, 3) uint8"
            )
        self._writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        self.frames += 1

    def close(self) -> Path:
        self._writer.release()
        os.replace(self._tmp, self.path)
        return self.path

    def abort(self) -> None:
        self._writer.release()
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type: Any, *_: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
