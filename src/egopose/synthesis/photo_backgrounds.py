"""Backgrounds from user photos (e.g. ADE20K, as in the paper), viewed through the fisheye.

Geometry conventions (OpenCV camera frame, pixel centres at integers): ``docs/conventions.md``;
the design is described in ``docs/appearance.md``.

Design. A photo is taken to be a pinhole view with a random horizontal field of view and
orientation relative to the fisheye camera; each fisheye ray is projected into it
(:func:`photo_to_fisheye_maps`) and the photo is resampled with ``cv2.remap``
(:func:`remap_photo_to_fisheye`). Rays outside the photo's frustum (up to those behind it) are
compressed into the photo mirrored at its borders (``BORDER_REFLECT_101``), so the whole circle
is filled with photo statistics and no stretched smear. The result is ``(H, W, 3)`` float32 in
``[0, 1]``, exactly 0 outside the image circle. :class:`ImageFolderBackgrounds` draws a photo,
a field of view and an orientation per background.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import cv2
import numpy as np
from jaxtyping import Float

from egopose.camera import FisheyeCamera
from egopose.geometry.transforms import rot_x, rot_y, rot_z
from egopose.synthesis.image_circle import camera_grid

__all__ = [
    "IMAGE_SUFFIXES",
    "ImageFolderBackgrounds",
    "photo_to_fisheye_maps",
    "remap_photo_to_fisheye",
]

IMAGE_SUFFIXES: tuple[str, ...] = (".jpg", ".jpeg", ".png")


def photo_to_fisheye_maps(
    camera: FisheyeCamera,
    photo_width: int,
    photo_height: int,
    hfov_deg: float,
    R_cam_photo: Float[np.ndarray, "3 3"] | None = None,
) -> tuple[Float[np.ndarray, "h w"], Float[np.ndarray, "h w"]]:
    """``cv2.remap`` maps that view a pinhole photo through the fisheye.

    The photo is a centred pinhole camera (OpenCV axes, square pixels, principal point at
    ``((w - 1)/2, (h - 1)/2)``) with horizontal field of view ``hfov_deg``, rotated by
    ``R_cam_photo`` (its axes in the fisheye camera frame; identity: both look the same way). A
    fisheye ray ``d_cam`` becomes ``d_photo = R_cam_photoᵀ d_cam`` at angle ``θ_p`` from the
    photo's axis, and lands at radius ``r = f_p tan θ_p`` from the photo centre, exactly the
    pinhole projection, for every ray up to the photo's corners (``θ_p ≤ θ_c``). Beyond them
    (``tan`` would run to infinity at 90°), ``r`` continues smoothly (same value and slope at
    ``θ_c``) and saturates at ``3 r_c``: the rest of the sphere, behind the photo included,
    maps into the photo's first mirrored copy around it.

    Returns:
        ``(map_x, map_y)`` float32 ``(H, W)``: photo column and row per fisheye pixel.
    """
    if not 0.0 < hfov_deg < 180.0:
        raise ValueError(f"hfov_deg must be in (0, 180) degrees, got {hfov_deg!r}")
    R = np.eye(3) if R_cam_photo is None else np.asarray(R_cam_photo, dtype=np.float64)
    if R.shape != (3, 3):
        raise ValueError(f"R_cam_photo must be 3x3, got shape {R.shape}")
    rays, _ = camera_grid(camera)
    d = rays.astype(np.float64) @ R  # row-vector form of R.T @ d
    f_p = (photo_width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    r_corner = math.hypot(photo_width / 2.0, photo_height / 2.0)
    theta_corner = math.atan(r_corner / f_p)
    rho = np.linalg.norm(d[..., :2], axis=-1)
    theta = np.arctan2(rho, d[..., 2])
    beyond = theta > theta_corner
    r_pinhole = f_p * np.tan(np.where(beyond, theta_corner, theta))
    # r_c + A (1 − exp(−(θ − θ_c)/τ)): A = 2 r_c, slope A/τ = f_p / cos²θ_c (C¹ at θ_c).
    extra = 2.0 * r_corner
    tau = extra * math.cos(theta_corner) ** 2 / f_p
    r_beyond = r_corner + extra * -np.expm1(-(theta - theta_corner) / tau)
    r = np.where(beyond, r_beyond, r_pinhole)
    scale = np.where(rho > 0, r / np.where(rho > 0, rho, 1.0), 0.0)
    map_x = d[..., 0] * scale + (photo_width - 1) / 2.0
    map_y = d[..., 1] * scale + (photo_height - 1) / 2.0
    return map_x.astype(np.float32), map_y.astype(np.float32)


def remap_photo_to_fisheye(
    photo_rgb: Float[np.ndarray, "ph pw 3"],
    camera: FisheyeCamera,
    hfov_deg: float,
    R_cam_photo: Float[np.ndarray, "3 3"] | None = None,
) -> Float[np.ndarray, "h w 3"]:
    """View a pinhole photo (float RGB in ``[0, 1]``) through the fisheye, black off its circle.

    A photo much sharper than the fisheye near its centre is first shrunk with ``INTER_AREA``
    (anti-aliasing). Outside the photo the image is mirrored at its borders.
    """
    photo: np.ndarray = np.ascontiguousarray(photo_rgb, dtype=np.float32)
    if photo.ndim != 3 or photo.shape[2] != 3:
        raise ValueError(f"photo_rgb must be (h, w, 3), got shape {photo.shape}")
    ph, pw = photo.shape[:2]
    f_p = (pw / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    shrink = min(camera.fx, camera.fy) / f_p
    if shrink < 0.7:
        size = (max(int(round(pw * shrink)), 2), max(int(round(ph * shrink)), 2))
        photo = cv2.resize(photo, size, interpolation=cv2.INTER_AREA)
        ph, pw = photo.shape[:2]
    map_x, map_y = photo_to_fisheye_maps(camera, pw, ph, hfov_deg, R_cam_photo)
    out = cv2.remap(photo, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
    _, valid = camera_grid(camera)
    return np.where(valid[..., None], np.clip(out, 0.0, 1.0), 0.0).astype(np.float32)


class ImageFolderBackgrounds:
    """Backgrounds from a folder of photos (``.jpg``/``.jpeg``/``.png``, searched recursively).

    Each :meth:`sample` picks a photo, a horizontal field of view from ``hfov_deg`` and an
    orientation (yaw and pitch within ``max_tilt_deg``, roll within ``max_roll_deg``), and
    remaps it into the fisheye circle (:func:`remap_photo_to_fisheye`). Unreadable files are
    skipped with a warning (once each).

    Args:
        folder: the image folder.
        camera: the fisheye camera.
        seed: seeds the generator :meth:`sample` uses when it is not given one.
        hfov_deg: ``(lo, hi)`` range of the photo's horizontal field of view (degrees).
        max_tilt_deg: max yaw/pitch of the photo's axis off the fisheye axis (degrees).
        max_roll_deg: max roll of the photo about its axis (degrees).

    Raises:
        FileNotFoundError: the folder does not exist or holds no image files.
    """

    def __init__(
        self,
        folder: str | Path,
        camera: FisheyeCamera,
        seed: int = 0,
        *,
        hfov_deg: tuple[float, float] = (70.0, 130.0),
        max_tilt_deg: float = 20.0,
        max_roll_deg: float = 10.0,
    ) -> None:
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise FileNotFoundError(f"background image folder {self.folder} does not exist")
        lo, hi = (float(v) for v in hfov_deg)
        if not 0.0 < lo <= hi < 180.0:
            raise ValueError(f"hfov_deg must be (lo, hi) with 0 < lo <= hi < 180, got {hfov_deg!r}")
        for name, value in (("max_tilt_deg", max_tilt_deg), ("max_roll_deg", max_roll_deg)):
            if not 0.0 <= float(value) <= 90.0:
                raise ValueError(f"{name} must be in [0, 90] degrees, got {value!r}")
        self.paths = sorted(
            p for p in self.folder.rglob("*") if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
        )
        if not self.paths:
            raise FileNotFoundError(
                f"background image folder {self.folder} holds no {'/'.join(IMAGE_SUFFIXES)} files"
            )
        self.camera = camera
        self.hfov_deg = (lo, hi)
        self.max_tilt_deg = float(max_tilt_deg)
        self.max_roll_deg = float(max_roll_deg)
        self._rng = np.random.default_rng(seed)
        self._unreadable: set[Path] = set()

    def __len__(self) -> int:
        return len(self.paths)

    def read(self, path: Path) -> Float[np.ndarray, "ph pw 3"] | None:
        """A photo as float32 RGB in ``[0, 1]``, or ``None`` (with a warning) if unreadable."""
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None or bgr.size == 0:
            if path not in self._unreadable:
                warnings.warn(f"skipping unreadable background image {path}", stacklevel=2)
                self._unreadable.add(path)
            return None
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB).astype(np.float32) / 255.0

    def sample(self, rng: np.random.Generator | None = None) -> Float[np.ndarray, "h w 3"]:
        """A random photo viewed through the fisheye, ``(H, W, 3)`` float32, 0 outside the circle.

        Raises:
            RuntimeError: no file in the folder can be read.
        """
        rng = self._rng if rng is None else rng
        for _ in range(len(self.paths)):
            candidates = [p for p in self.paths if p not in self._unreadable]
            if not candidates:
                break
            photo = self.read(candidates[int(rng.integers(len(candidates)))])
            if photo is None:
                continue
            hfov = rng.uniform(*self.hfov_deg)
            tilt = np.radians(rng.uniform(-self.max_tilt_deg, self.max_tilt_deg, size=2))
            roll = math.radians(rng.uniform(-self.max_roll_deg, self.max_roll_deg))
            R_cam_photo = rot_y(tilt[0]) @ rot_x(tilt[1]) @ rot_z(roll)
            return remap_photo_to_fisheye(photo, self.camera, hfov, R_cam_photo)
        raise RuntimeError(f"no readable background image in {self.folder}")
