"""Video in and out: decoding a user's video, writing one atomically.

* :func:`iter_video` decodes a video with OpenCV (``opencv-python-headless``, FFmpeg inside):
  RGB frames with their presentation times in seconds; :func:`video_info` reports its size,
  rate and length; :func:`read_frame` gives one frame of a video, or an image file.
* :class:`VideoWriter` writes RGB frames to a temporary file beside the target and renames it
  when closed cleanly, so an interrupted run never leaves a truncated video under the final
  name.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from egopose.atomic import _file_mode

__all__ = ["IMAGE_SUFFIXES", "VideoError", "VideoWriter", "iter_video", "read_frame", "video_info"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
"""Files :func:`read_frame` reads as one image (anything else is decoded as a video)."""


class VideoError(RuntimeError):
    """A video that cannot be opened or written."""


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


def read_frame(path: str | os.PathLike[str], frame_index: int = 0) -> np.ndarray:
    """One RGB frame ``(H, W, 3)`` uint8: the image file ``path`` (:data:`IMAGE_SUFFIXES`; its
    only frame is 0), or frame ``frame_index`` (0-based, in decoding order) of a video.

    Raises:
        VideoError: no such file, not decodable, or no frame ``frame_index`` (the message says
            how many frames there are).
    """
    import cv2

    path = Path(path)
    if not path.is_file():
        raise VideoError(f"{path}: no such file")
    if frame_index < 0:
        raise VideoError(f"{path}: frame {frame_index} does not exist (frames count from 0)")
    if path.suffix.lower() in IMAGE_SUFFIXES:
        if frame_index != 0:
            raise VideoError(f"{path}: an image has one frame, 0; got frame {frame_index}")
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise VideoError(f"{path}: cannot decode as an image (OpenCV)")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    count = 0
    for index, _t, rgb in iter_video(path):
        if index == frame_index:
            return rgb
        count = index + 1
    raise VideoError(
        f"{path}: no frame {frame_index}; the video has {count} frame(s) (0..{count - 1})"
    )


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
        self._writer = cv2.VideoWriter(str(self._tmp), cv2.VideoWriter.fourcc(*codec), fps, size)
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
