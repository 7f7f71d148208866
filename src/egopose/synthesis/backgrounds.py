"""Backgrounds seen through the fisheye, and compositing the rendered wearer over them.

Geometry conventions (world +y up, floor ``y = 0``, OpenCV camera frame, pixel centres at
integers): ``docs/conventions.md``; the design is described in ``docs/appearance.md``.

Design
------
Every background is an ``(H, W, 3)`` float32 numpy image in ``[0, 1]`` that is exactly 0 outside
the camera's image circle, as a real fisheye frame is. There are two sources:

* :func:`procedural_background` (the default, no data needed) draws one of
  :data:`BACKGROUND_KINDS`:

  - ``room``: a box room (floor, ceiling, four walls) with furniture boxes, door/window/picture
    rectangles on the walls, and floor tiles, planks or carpet. It is *ray traced*: each pixel's
    fisheye ray, rotated into the world by a random head orientation, is intersected with the
    planes (:func:`scene_ray_hits`), textured in the hit plane's own 2D coordinates and lit by
    an ambient term, a directional light and a ceiling lamp. Straight room edges therefore bend
    exactly as the lens bends them. :func:`room_plane_ids` exposes the per-pixel plane ids.
  - ``outdoor``: a ground plane with a ground texture, box buildings, and a sky gradient with
    clouds, fading to a haze colour with distance.
  - ``shapes``: a colour gradient with random filled circles, polygons and lines (image space).
  - ``texture``: coloured multi-scale noise with optional stripes (image space).

  Textures are tileable noise images (:func:`tileable_noise`, made by low-pass filtering white
  noise in the Fourier domain) sampled with ``cv2.remap`` and ``BORDER_WRAP``.

* :class:`ImageFolderBackgrounds`: user photos (e.g. ADE20K, as in the paper). A photo is taken
  to be a pinhole view with a random horizontal field of view and orientation relative to the
  fisheye camera; each fisheye ray is projected into it (:func:`photo_to_fisheye_maps`) and the
  photo is resampled with ``cv2.remap``. Rays outside the photo's frustum (up to those behind
  it) are compressed into the photo mirrored at its borders (``BORDER_REFLECT_101``), so the
  whole circle is filled with photo statistics and no stretched smear.

:func:`composite` pastes a foreground over a background by its mask (optionally with a 1 px
soft edge inside the mask) and zeroes everything outside the image circle.
"""

from __future__ import annotations

import functools
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from jaxtyping import Bool, Float, Int
from torch import Tensor

from egopose.camera import FisheyeCamera
from egopose.geometry.transforms import rot_x, rot_y, rot_z

__all__ = [
    "BACKGROUND_KINDS",
    "IMAGE_SUFFIXES",
    "PLANE_NAMES",
    "ImageFolderBackgrounds",
    "Room",
    "composite",
    "level_R_world_cam",
    "photo_to_fisheye_maps",
    "procedural_background",
    "remap_photo_to_fisheye",
    "room_plane_ids",
    "sample_R_world_cam",
    "sample_room",
    "scene_ray_hits",
    "tileable_noise",
]

BACKGROUND_KINDS: tuple[str, ...] = ("room", "outdoor", "shapes", "texture")
_KIND_PROBS = (0.45, 0.25, 0.2, 0.1)
PLANE_NAMES: tuple[str, ...] = (
    "floor",
    "ceiling",
    "wall_x_neg",
    "wall_x_pos",
    "wall_z_neg",
    "wall_z_pos",
    "box",
    "sky",
)
FLOOR, CEILING, BOX, SKY = 0, 1, 6, 7
IMAGE_SUFFIXES: tuple[str, ...] = (".jpg", ".jpeg", ".png")

_NOISE_SIZE = 64
# A level head camera (looking along world +z, image up = world up): columns x, y, z of cam.
_R_WORLD_CAM_LEVEL = np.diag([-1.0, -1.0, 1.0])


# --------------------------------------------------------------------------------------------
# camera helpers
# --------------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=8)
def _camera_grid(camera: FisheyeCamera) -> tuple[np.ndarray, np.ndarray]:
    """Cached ``(rays (H, W, 3) float32, valid (H, W) bool)`` of a camera."""
    rays = camera.pixel_rays().astype(np.float32)
    valid = np.asarray(camera.valid_mask(), dtype=bool)
    rays.setflags(write=False)
    valid.setflags(write=False)
    return rays, valid


def level_R_world_cam(
    yaw_rad: float = 0.0, pitch_down_rad: float = 0.0, roll_rad: float = 0.0
) -> Float[np.ndarray, "3 3"]:
    """``R_world_cam`` of a head camera turned by yaw (about world up), then pitched down, rolled.

    With all angles 0 the camera looks along world +z with its image up along world +y, so
    ``z_cam = +z_world`` and ``y_cam = −y_world`` (docs/conventions.md).
    """
    return rot_y(yaw_rad) @ rot_x(pitch_down_rad) @ rot_z(roll_rad) @ _R_WORLD_CAM_LEVEL


def sample_R_world_cam(
    rng: np.random.Generator,
    pitch_down_deg: tuple[float, float] = (-15.0, 45.0),
    max_roll_deg: float = 10.0,
) -> Float[np.ndarray, "3 3"]:
    """A random head-camera orientation: any yaw, a pitch (down positive) and a small roll."""
    yaw = rng.uniform(-math.pi, math.pi)
    pitch = math.radians(rng.uniform(*pitch_down_deg))
    roll = math.radians(rng.uniform(-max_roll_deg, max_roll_deg))
    return level_R_world_cam(yaw, pitch, roll)


# --------------------------------------------------------------------------------------------
# textures
# --------------------------------------------------------------------------------------------


def tileable_noise(
    rng: np.random.Generator, size: int = _NOISE_SIZE, cutoff_cycles: float = 6.0
) -> Float[np.ndarray, "size size"]:
    """Periodic smooth noise ``(size, size)`` float32, standardised to zero mean and unit std.

    White noise low-pass filtered with a Gaussian of ``cutoff_cycles`` cycles per tile in the
    Fourier domain, so the result tiles seamlessly (sample it with ``BORDER_WRAP``).
    """
    white = rng.normal(size=(size, size))
    f = np.fft.fftfreq(size) * size
    g = np.exp(-(f[:, None] ** 2 + f[None, :] ** 2) / (2.0 * cutoff_cycles**2))
    out = np.real(np.fft.ifft2(np.fft.fft2(white) * g))
    out = (out - out.mean()) / max(float(out.std()), 1e-12)
    return out.astype(np.float32)


def _sample_tile(tex: np.ndarray, a: np.ndarray, b: np.ndarray, tile_m: float) -> np.ndarray:
    """Sample a tileable texture at plane coordinates ``(a, b)`` (m), one tile = ``tile_m``."""
    n = tex.shape[0]
    scale = n / tile_m
    map_x = np.mod(a * scale, n).astype(np.float32)
    map_y = np.mod(b * scale, n).astype(np.float32)
    return cv2.remap(tex, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)


def _hash01(i: np.ndarray, j: np.ndarray, seed: float) -> np.ndarray:
    """A deterministic pseudo-random value in ``[0, 1)`` per integer cell ``(i, j)``."""
    x = np.sin(i * 12.9898 + j * 78.233 + seed * 37.719) * 43758.5453
    return x - np.floor(x)


def _hsv(h: float, s: float, v: float) -> np.ndarray:
    k = (np.array([5.0, 3.0, 1.0]) + h * 6.0) % 6.0
    return (v - v * s * np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0)).astype(np.float32)


def _random_rgb(
    rng: np.random.Generator, sat: tuple[float, float], val: tuple[float, float]
) -> np.ndarray:
    """A colour with uniform hue and saturation/value in the given ranges (float32 RGB)."""
    return _hsv(rng.uniform(), rng.uniform(*sat), rng.uniform(*val))


def _cloud_visibility(rays_world: np.ndarray) -> np.ndarray:
    """Cloud visibility per ray: fades towards the horizon, where the cloud layer would alias."""
    return np.clip(rays_world[..., 1] / 0.15, 0.0, 1.0)


# --------------------------------------------------------------------------------------------
# ray tracing a box room / an outdoor scene
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Room:
    """An axis-aligned box room ``[-half_x_m, half_x_m] × [0, height_m] × [-half_z_m, half_z_m]``.

    Attributes:
        half_x_m: half the room's extent along world x (m).
        half_z_m: half the extent along world z (m).
        height_m: floor-to-ceiling height (m).
        boxes: furniture, axis-aligned boxes ``(x0, y0, z0, x1, y1, z1)`` (m), ``x0 < x1`` etc.
    """

    half_x_m: float
    half_z_m: float
    height_m: float
    boxes: tuple[tuple[float, float, float, float, float, float], ...] = ()

    def __post_init__(self) -> None:
        for name in ("half_x_m", "half_z_m", "height_m"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0 (metres), got {getattr(self, name)!r}")
            object.__setattr__(self, name, v)
        boxes = []
        for i, box in enumerate(self.boxes):
            b = tuple(float(v) for v in box)
            if len(b) != 6 or not all(math.isfinite(v) for v in b):
                raise ValueError(f"boxes[{i}] must be 6 finite numbers, got {box!r}")
            if not (b[0] < b[3] and b[1] < b[4] and b[2] < b[5]):
                raise ValueError(f"boxes[{i}] must have x0 < x1, y0 < y1, z0 < z1, got {box!r}")
            boxes.append(b)
        object.__setattr__(self, "boxes", tuple(boxes))


def sample_room(rng: np.random.Generator) -> Room:
    """A random room, 2.5–8 m wide and deep and 2.3–3.2 m high, with 0–4 furniture boxes."""
    hx, hz = rng.uniform(1.25, 4.0, size=2)
    height = rng.uniform(2.3, 3.2)
    boxes = []
    for _ in range(int(rng.integers(0, 5))):
        w, d = rng.uniform(0.4, 1.6, size=2)
        h = rng.uniform(0.4, 2.0)
        # Against a wall: along x or z, at either end.
        if rng.uniform() < 0.5:
            x0 = rng.choice([-hx, hx - w])
            z0 = rng.uniform(-hz, hz - d)
        else:
            x0 = rng.uniform(-hx, hx - w)
            z0 = rng.choice([-hz, hz - d])
        boxes.append((x0, 0.0, z0, x0 + w, h, z0 + d))
    return Room(float(hx), float(hz), float(height), tuple(boxes))


def _sample_camera_position(rng: np.random.Generator, room: Room) -> np.ndarray:
    for _ in range(100):
        p = np.array(
            [
                rng.uniform(-room.half_x_m + 0.3, room.half_x_m - 0.3),
                rng.uniform(0.9, min(1.85, room.height_m - 0.2)),
                rng.uniform(-room.half_z_m + 0.3, room.half_z_m - 0.3),
            ]
        )
        inside_box = any(
            b[0] - 0.2 < p[0] < b[3] + 0.2 and p[1] < b[4] + 0.2 and b[2] - 0.2 < p[2] < b[5] + 0.2
            for b in room.boxes
        )
        if not inside_box:
            return p
    return np.array([0.0, min(1.6, room.height_m - 0.2), 0.0])


def _boxes_hit(
    d: np.ndarray, o: np.ndarray, boxes: Sequence[Sequence[float]], t: np.ndarray, pid: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest box hits (slab test), written in place into ``t`` and ``pid``.

    Returns the hit face's normal axis and the box index per ray (``-1`` where no box is hit).
    """
    face_axis = np.full(t.shape, -1, dtype=np.int8)
    box_index = np.full(t.shape, -1, dtype=np.int16)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = [1.0 / np.where(d[..., k] == 0, 1e-12, d[..., k]) for k in range(3)]
        for i, box in enumerate(boxes):
            near, far, axis = None, None, None
            for k in range(3):
                t0 = (box[k] - o[k]) * inv[k]
                t1 = (box[k + 3] - o[k]) * inv[k]
                lo_k, hi_k = np.minimum(t0, t1), np.maximum(t0, t1)
                if near is None:
                    near, far, axis = lo_k, hi_k, np.zeros(t.shape, dtype=np.int8)
                else:
                    axis = np.where(lo_k > near, np.int8(k), axis)
                    near, far = np.maximum(near, lo_k), np.minimum(far, hi_k)
            hit = (far >= near) & (near > 1e-6) & (near < t)
            t[hit] = near[hit]
            pid[hit] = BOX
            face_axis[hit] = axis[hit]
            box_index[hit] = i
    return face_axis, box_index


def scene_ray_hits(
    rays_world: Float[np.ndarray, "*b 3"],
    p_world_cam: np.ndarray,
    room: Room | None,
    boxes: Sequence[Sequence[float]] = (),
) -> tuple[
    Int[np.ndarray, "*b"], Float[np.ndarray, "*b"], Int[np.ndarray, "*b"], Int[np.ndarray, "*b"]
]:
    """First surface each ray from ``p_world_cam`` meets.

    Args:
        rays_world: ray directions in the world frame (need not be unit).
        p_world_cam: ray origin (the camera centre) in the world.
        room: a closed box room the origin is inside; ``None`` for an open scene (only the
            ground plane ``y = 0`` and ``boxes``; rays that hit nothing see the sky).
        boxes: extra boxes (buildings) for an open scene; a room uses ``room.boxes``.

    Returns:
        ``(plane_id, t, face_axis, box_index)``: index into :data:`PLANE_NAMES`; the ray
        parameter of the hit (distance for unit rays; ``inf`` for the sky); for box hits the
        axis (0, 1, 2) of the face normal and the box's index, else ``-1``. Computed in float32.
    """
    d = np.asarray(rays_world, dtype=np.float32)
    o = np.asarray(p_world_cam, dtype=np.float32).reshape(3)
    with np.errstate(divide="ignore", invalid="ignore"):
        if room is not None:
            lo = np.array([-room.half_x_m, 0.0, -room.half_z_m], dtype=np.float32)
            hi = np.array([room.half_x_m, room.height_m, room.half_z_m], dtype=np.float32)
            if np.any(o <= lo) or np.any(o >= hi):
                raise ValueError(f"p_world_cam {o.tolist()} must be inside the room {room}")
            positive = d > 0
            t_axes = np.where(positive, hi - o, lo - o) / np.where(d == 0, 1e-12, d)
            t_axes = np.where(d == 0, np.inf, t_axes)
            axis = t_axes.argmin(axis=-1)
            t = np.take_along_axis(t_axes, axis[..., None], axis=-1)[..., 0]
            pos = np.take_along_axis(positive, axis[..., None], axis=-1)[..., 0]
            # axis 0 -> walls x (2, 3), axis 1 -> floor/ceiling (0, 1), axis 2 -> walls z (4, 5)
            base = np.array([2, 0, 4])[axis]
            pid = (base + pos).astype(np.int8)
            box_list: Sequence[Sequence[float]] = room.boxes
        else:
            down = d[..., 1] < 0
            t = np.where(down, -o[1] / np.where(down, d[..., 1], -1.0), np.inf).astype(np.float32)
            pid = np.where(down, FLOOR, SKY).astype(np.int8)
            box_list = boxes
    face_axis, box_index = _boxes_hit(d, o, box_list, t, pid)
    return pid, t, face_axis, box_index


def room_plane_ids(
    camera: FisheyeCamera,
    room: Room,
    R_world_cam: Float[np.ndarray, "3 3"],
    p_world_cam: np.ndarray,
) -> Int[np.ndarray, "h w"]:
    """Per pixel, the :data:`PLANE_NAMES` id of the room surface seen; ``-1`` off the circle.

    ``p_world_cam`` is the camera centre ``(3,)`` in the world (m), inside the room.
    """
    rays, valid = _camera_grid(camera)
    pid, _, _, _ = scene_ray_hits(rays @ np.asarray(R_world_cam).T, p_world_cam, room)
    return np.where(valid, pid, -1).astype(np.int8)


def _plane_coords(pid: np.ndarray, face_axis: np.ndarray, p: np.ndarray) -> tuple:
    """2D texture coordinates (m) in each hit's plane, and its unit normal (world)."""
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    # Normal axis per hit: floor/ceiling/sky -> y, walls x -> x, walls z -> z, box -> its face.
    normal_axis = np.select([pid <= CEILING, pid <= 3, pid <= 5], [1, 0, 2], default=1)
    normal_axis = np.where(pid == BOX, face_axis, normal_axis)
    a = np.where(normal_axis == 0, z, x)
    b = np.where(normal_axis == 1, z, y)
    return a.astype(np.float32), b.astype(np.float32), normal_axis


def _floor_albedo(rng: np.random.Generator, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    style = rng.choice(["tiles", "planks", "carpet"])
    base = _random_rgb(rng, (0.05, 0.45), (0.25, 0.85))
    noise = _sample_tile(tileable_noise(rng), a, b, rng.uniform(0.5, 2.0))
    if style == "tiles":
        size = rng.uniform(0.25, 0.8)
        fa, fb = a / size, b / size
        cell = _hash01(np.floor(fa), np.floor(fb), rng.uniform())
        grout = np.minimum(np.abs(fa - np.round(fa)), np.abs(fb - np.round(fb))) < 0.03
        alt = _random_rgb(rng, (0.0, 0.3), (0.3, 0.95))
        checker = (np.floor(fa) + np.floor(fb)) % 2 if rng.uniform() < 0.4 else 0.0
        shade = 0.92 + 0.16 * cell + 0.04 * noise
        rgb = np.where(np.asarray(checker)[..., None] > 0, alt, base) * shade[..., None]
        return np.where(grout[..., None], 0.6 * base, rgb)
    if style == "planks":
        width = rng.uniform(0.1, 0.25)
        along_a = rng.uniform() < 0.5
        across, along = (b, a) if along_a else (a, b)
        row = np.floor(across / width)
        seam = np.abs(across / width - np.round(across / width)) < 0.04
        plank_len = rng.uniform(0.8, 2.0)
        col = np.floor(along / plank_len + 0.37 * row)
        shade = 0.8 + 0.35 * _hash01(row, col, rng.uniform())
        grain = _sample_tile(tileable_noise(rng, cutoff_cycles=12), along * 0.1, across, width * 4)
        rgb = base[None, None] * (shade + 0.06 * grain)[..., None]
        return np.where(seam[..., None], 0.55 * base, rgb)
    return base[None, None] * (1.0 + 0.12 * noise)[..., None]


def _paint_rects(
    rng: np.random.Generator,
    rgb: np.ndarray,
    pid: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    room: Room,
) -> np.ndarray:
    """Doors, windows and pictures as coloured rectangles on the walls (``rgb`` in place)."""
    extents = {2: room.half_z_m, 3: room.half_z_m, 4: room.half_x_m, 5: room.half_x_m}
    rgb_flat, a_flat, b_flat = rgb.reshape(-1, 3), a.reshape(-1), b.reshape(-1)
    on_wall = {wall: np.flatnonzero(pid.reshape(-1) == wall) for wall in extents}
    for _ in range(int(rng.integers(1, 7))):
        wall = int(rng.integers(2, 6))
        half = extents[wall]
        kind = rng.choice(["door", "window", "picture"])
        if kind == "door":
            w, h, y0 = rng.uniform(0.8, 1.0), rng.uniform(1.9, 2.1), 0.0
            color = _random_rgb(rng, (0.0, 0.5), (0.2, 0.9))
        elif kind == "window":
            w, h, y0 = rng.uniform(0.6, 1.8), rng.uniform(0.8, 1.4), rng.uniform(0.7, 1.1)
            color = np.clip(_random_rgb(rng, (0.1, 0.4), (0.85, 1.0)) * 1.1, 0, 1)
        else:
            w, h, y0 = rng.uniform(0.3, 1.0), rng.uniform(0.3, 0.8), rng.uniform(1.2, 1.6)
            color = _random_rgb(rng, (0.2, 0.9), (0.1, 0.9))
        if w >= 2 * half:
            continue
        a0 = rng.uniform(-half, half - w)
        idx = on_wall[wall]
        aw, bw = a_flat[idx], b_flat[idx]
        inside = (aw >= a0) & (aw <= a0 + w) & (bw >= y0) & (bw <= y0 + h)
        border = (np.minimum(aw - a0, a0 + w - aw) < 0.04) | (
            np.minimum(bw - y0, y0 + h - bw) < 0.04
        )
        rgb_flat[idx[inside & ~border]] = color
        rgb_flat[idx[inside & border]] = 0.5 * color
    return rgb


def _room_image(rng: np.random.Generator, camera: FisheyeCamera) -> np.ndarray:
    rays, _ = _camera_grid(camera)
    room = sample_room(rng)
    p_cam = _sample_camera_position(rng, room).astype(np.float32)
    rays_world = rays @ sample_R_world_cam(rng).T.astype(np.float32)
    pid, t, face_axis, box_idx = scene_ray_hits(rays_world, p_cam, room)
    p = p_cam + rays_world * t[..., None]
    a, b, normal_axis = _plane_coords(pid, face_axis, p)

    wall_rgb = _random_rgb(rng, (0.0, 0.35), (0.45, 0.95))
    wall_noise = _sample_tile(tileable_noise(rng), a, b, rng.uniform(1.0, 3.0))
    rgb = wall_rgb[None, None] * (1.0 + 0.05 * wall_noise)[..., None]
    if rng.uniform() < 0.25:  # wallpaper stripes
        period = rng.uniform(0.05, 0.3)
        stripes = 0.5 + 0.5 * np.sin(2 * np.pi * a / period)
        rgb = rgb * (1.0 - 0.25 * stripes)[..., None]
    for wall in range(2, 6):  # each wall a slightly different shade
        rgb[pid == wall] *= np.float32(rng.uniform(0.9, 1.1))
    rgb = _paint_rects(rng, np.ascontiguousarray(rgb, dtype=np.float32), pid, a, b, room)
    rgb = np.where((pid == FLOOR)[..., None], _floor_albedo(rng, a, b), rgb)
    ceiling_rgb = _random_rgb(rng, (0.0, 0.1), (0.8, 1.0))
    rgb = np.where((pid == CEILING)[..., None], ceiling_rgb, rgb)
    box_colors = np.stack(
        [_random_rgb(rng, (0.1, 0.7), (0.15, 0.8)) for _ in range(max(len(room.boxes), 1))]
    )
    box_noise = _sample_tile(tileable_noise(rng, cutoff_cycles=10), a, b, 1.0)
    box_rgb = box_colors[np.maximum(box_idx, 0)] * (1.0 + 0.08 * box_noise)[..., None]
    rgb = np.where((pid == BOX)[..., None], box_rgb, rgb)

    # Lighting: ambient + a directional light + a ceiling lamp with inverse-square falloff.
    sign = np.where(np.take_along_axis(rays_world, normal_axis[..., None], -1)[..., 0] > 0, -1, 1)
    normal = np.zeros_like(p)
    np.put_along_axis(normal, normal_axis[..., None], sign[..., None].astype(p.dtype), -1)
    sun = np.array([rng.normal(), rng.uniform(0.3, 1.5), rng.normal()])
    sun /= np.linalg.norm(sun)
    lamp = np.array(
        [
            rng.uniform(-0.5, 0.5) * room.half_x_m,
            room.height_m - 0.05,
            rng.uniform(-0.5, 0.5) * room.half_z_m,
        ]
    )
    to_lamp = lamp - p
    dist2 = np.maximum((to_lamp**2).sum(-1), 1e-6)
    lamp_cos = np.clip((normal * to_lamp).sum(-1) / np.sqrt(dist2), 0, 1)
    light = (
        rng.uniform(0.35, 0.6)
        + rng.uniform(0.1, 0.35) * np.clip(normal @ sun, 0, 1)
        + rng.uniform(0.4, 1.2) * lamp_cos / (1.0 + dist2 / 4.0)
    )
    return rgb * light[..., None]


def _outdoor_image(rng: np.random.Generator, camera: FisheyeCamera) -> np.ndarray:
    rays, _ = _camera_grid(camera)
    p_cam = np.array([0.0, rng.uniform(0.9, 1.85), 0.0], dtype=np.float32)
    rays_world = rays @ sample_R_world_cam(rng).T.astype(np.float32)
    buildings = []
    for _ in range(int(rng.integers(0, 8))):
        ang, dist = rng.uniform(0, 2 * np.pi), rng.uniform(6.0, 30.0)
        cx, cz = dist * np.cos(ang), dist * np.sin(ang)
        w, d, h = rng.uniform(3, 15), rng.uniform(3, 15), rng.uniform(3, 25)
        buildings.append((cx - w / 2, 0.0, cz - d / 2, cx + w / 2, h, cz + d / 2))
    pid, t, face_axis, _ = scene_ray_hits(rays_world, p_cam, None, buildings)
    t_finite = np.where(np.isfinite(t), t, 0.0)
    p = p_cam + rays_world * t_finite[..., None]
    a, b, _ = _plane_coords(pid, face_axis, p)

    ground_rgb = _random_rgb(rng, (0.1, 0.6), (0.2, 0.7))
    g_noise = _sample_tile(tileable_noise(rng), a, b, rng.uniform(1.0, 4.0))
    g_fine = _sample_tile(tileable_noise(rng, cutoff_cycles=16), a, b, rng.uniform(0.3, 1.0))
    # Texture fades with distance (it would alias near the horizon).
    detail = np.exp(-t_finite / 12.0)
    ground = ground_rgb[None, None] * (1.0 + (0.15 * g_noise + 0.1 * g_fine) * detail)[..., None]
    build_rgb = _random_rgb(rng, (0.0, 0.4), (0.3, 0.9))
    # Building facades: window grid.
    win = (np.mod(a, 3.0) > 1.0) & (np.mod(b, 3.0) > 1.0) & (np.mod(b, 3.0) < 2.4)
    facade = np.where(
        win[..., None], build_rgb * 0.45, build_rgb * (0.85 + 0.1 * g_noise[..., None])
    )
    elevation = np.clip(rays_world[..., 1], 0.0, 1.0)
    horizon = _random_rgb(rng, (0.0, 0.2), (0.75, 1.0))
    zenith = _hsv(rng.uniform(0.53, 0.65), rng.uniform(0.0, 0.7), rng.uniform(0.55, 0.95))
    sky = horizon + (zenith - horizon) * np.sqrt(elevation)[..., None]
    with np.errstate(divide="ignore", invalid="ignore"):
        cloud_h = 1.0 / np.maximum(rays_world[..., 1], 0.05)
        clouds = _sample_tile(
            tileable_noise(rng, cutoff_cycles=4),
            (rays_world[..., 0] * cloud_h).astype(np.float32),
            (rays_world[..., 2] * cloud_h).astype(np.float32),
            rng.uniform(2.0, 6.0),
        )
    cover = rng.uniform(0.0, 0.8)
    cloud = np.clip(0.6 * (clouds - 1.0 + 2.0 * cover), 0, 1) * 0.8 * _cloud_visibility(rays_world)
    sky = sky + (1.0 - sky) * cloud[..., None]
    rgb = np.where(
        (pid == FLOOR)[..., None], ground, np.where((pid == BOX)[..., None], facade, sky)
    )
    haze = 1.0 - np.exp(-t_finite / rng.uniform(30.0, 120.0))
    rgb = np.where((pid == SKY)[..., None], rgb, rgb + (horizon - rgb) * haze[..., None])
    return rgb * rng.uniform(0.7, 1.1)


def _shapes_image(rng: np.random.Generator, camera: FisheyeCamera) -> np.ndarray:
    h, w = camera.height, camera.width
    c0, c1 = _random_rgb(rng, (0, 0.8), (0.1, 0.9)), _random_rgb(rng, (0, 0.8), (0.1, 0.9))
    ang = rng.uniform(0, 2 * np.pi)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    s = ((xx - w / 2) * np.cos(ang) + (yy - h / 2) * np.sin(ang)) / max(h, w) + 0.5
    img = np.ascontiguousarray(c0 + (c1 - c0) * np.clip(s, 0, 1)[..., None], dtype=np.float32)
    for _ in range(int(rng.integers(5, 25))):
        color = tuple(float(v) for v in _random_rgb(rng, (0, 1), (0, 1)))
        kind = rng.integers(3)
        cx, cy = (int(v) for v in rng.integers(0, [w, h]))
        size = int(rng.integers(max(w // 30, 2), max(w // 3, 3)))
        if kind == 0:
            cv2.circle(img, (cx, cy), size, color, -1, lineType=cv2.LINE_AA)
        elif kind == 1:
            pts = rng.integers(-size, size, size=(int(rng.integers(3, 7)), 2)) + [cx, cy]
            cv2.fillPoly(img, [pts.astype(np.int32)], color, lineType=cv2.LINE_AA)
        else:
            end = (cx + int(rng.integers(-w, w)), cy + int(rng.integers(-h, h)))
            thick = int(rng.integers(1, max(w // 40, 2) + 1))
            cv2.line(img, (cx, cy), end, color, thick, lineType=cv2.LINE_AA)
    noise = cv2.resize(tileable_noise(rng), (w, h), interpolation=cv2.INTER_LINEAR)
    return img * (1.0 + 0.08 * noise)[..., None]


def _texture_image(rng: np.random.Generator, camera: FisheyeCamera) -> np.ndarray:
    h, w = camera.height, camera.width
    img = np.zeros((h, w, 3), dtype=np.float32)
    for cutoff, weight in ((3.0, 1.0), (8.0, 0.5), (20.0, 0.25)):
        noise = cv2.resize(tileable_noise(rng, cutoff_cycles=cutoff), (w, h))
        img += weight * noise[..., None] * _random_rgb(rng, (0, 1), (0.2, 1))
    img = 0.5 + 0.15 * img
    if rng.uniform() < 0.5:
        ang, period = rng.uniform(0, np.pi), rng.uniform(4, 40)
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        stripes = np.sin(2 * np.pi * (xx * np.cos(ang) + yy * np.sin(ang)) / period) > 0
        img = np.where(stripes[..., None], img * 0.7, img)
    return img


_GENERATORS = {
    "room": _room_image,
    "outdoor": _outdoor_image,
    "shapes": _shapes_image,
    "texture": _texture_image,
}


def procedural_background(
    rng: np.random.Generator, camera: FisheyeCamera, *, kind: str | None = None
) -> Float[np.ndarray, "h w 3"]:
    """A random procedural background seen through ``camera``.

    Args:
        rng: the only source of randomness (same state, same image).
        camera: the fisheye camera (its rays and image circle are cached per camera).
        kind: one of :data:`BACKGROUND_KINDS`; ``None`` draws one (room 45 %, outdoor 25 %,
            shapes 20 %, texture 10 %).

    Returns:
        ``(H, W, 3)`` float32 in ``[0, 1]``, exactly 0 outside the image circle.
    """
    if kind is None:
        kind = BACKGROUND_KINDS[int(rng.choice(len(BACKGROUND_KINDS), p=_KIND_PROBS))]
    if kind not in _GENERATORS:
        raise ValueError(f"kind must be one of {BACKGROUND_KINDS} or None, got {kind!r}")
    img = _GENERATORS[kind](rng, camera)
    _, valid = _camera_grid(camera)
    return np.where(valid[..., None], np.clip(img, 0.0, 1.0), 0.0).astype(np.float32)


# --------------------------------------------------------------------------------------------
# user photos
# --------------------------------------------------------------------------------------------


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
    rays, _ = _camera_grid(camera)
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
    photo = np.ascontiguousarray(photo_rgb, dtype=np.float32)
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
    _, valid = _camera_grid(camera)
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


# --------------------------------------------------------------------------------------------
# compositing
# --------------------------------------------------------------------------------------------


def _numpy(x: np.ndarray | Tensor) -> np.ndarray:
    return x.detach().cpu().numpy() if isinstance(x, Tensor) else np.asarray(x)


@functools.lru_cache(maxsize=8)
def _outside_pixels(camera: FisheyeCamera) -> np.ndarray:
    """Flat indices of the pixels outside the image circle."""
    return np.flatnonzero(~_camera_grid(camera)[1])


def composite(
    fg_rgb: Float[Tensor, "b h w 3"] | Float[np.ndarray, "b h w 3"],
    mask: Bool[Tensor, "b h w"] | Bool[np.ndarray, "b h w"],
    backgrounds: Float[Tensor, "b h w 3"] | Float[np.ndarray, "b h w 3"],
    *,
    camera: FisheyeCamera,
    soft_edge: bool = False,
) -> Float[Tensor, "b h w 3"] | Float[np.ndarray, "b h w 3"]:
    """Paste the foreground over the backgrounds by the mask; black outside the image circle.

    Args:
        fg_rgb: foreground colours (only read on the mask).
        mask: foreground pixels.
        backgrounds: one background per frame, or ``(H, W, 3)`` shared by all frames.
        camera: gives the image circle.
        soft_edge: blend the mask's 1 px inner rim: alpha there is the fraction of its 3×3
            neighbourhood inside the mask (so pixels off the mask stay exactly background and
            the interior exactly foreground).

    Returns:
        ``(B, H, W, 3)`` float32: a torch tensor (on ``fg_rgb``'s device) if ``fg_rgb`` is
        one, else numpy. Computed with numpy on the CPU.
    """
    fg = _numpy(fg_rgb)
    m = _numpy(mask).astype(bool, copy=False)
    bg = _numpy(backgrounds)
    if fg.ndim != 4 or fg.shape[-1] != 3:
        raise ValueError(f"fg_rgb must be (B, H, W, 3), got {fg.shape}")
    b, h, w, _ = fg.shape
    if m.shape != (b, h, w):
        raise ValueError(f"mask must be ({b}, {h}, {w}), got {m.shape}")
    if bg.ndim == 3:
        bg = bg[None]
    if bg.shape[1:] != (h, w, 3) or bg.shape[0] not in (1, b):
        raise ValueError(f"backgrounds must be ({b}, {h}, {w}, 3) or ({h}, {w}, 3), got {bg.shape}")
    if (camera.height, camera.width) != (h, w):
        raise ValueError(f"camera is {camera.height}x{camera.width} but the images are {h}x{w}")
    out = np.array(np.broadcast_to(bg, (b, h, w, 3)), dtype=np.float32, order="C")
    out_flat, fg_flat = out.reshape(-1, 3), fg.reshape(-1, 3)
    # The body covers a small part of the frame: index its pixels rather than mask the image.
    on_mask = np.flatnonzero(m)
    if soft_edge:
        m_u8 = m.view(np.uint8)
        counts = np.empty((b, h, w), dtype=np.uint16)
        for i in range(b):
            counts[i] = cv2.boxFilter(
                m_u8[i], cv2.CV_16U, (3, 3), normalize=False, borderType=cv2.BORDER_REPLICATE
            )
        rim = np.flatnonzero(m.reshape(-1) & (counts.reshape(-1) < 9))
        alpha = (counts.reshape(-1)[rim].astype(np.float32) / np.float32(9.0))[:, None]
        bg_rim = out_flat[rim]
        out_flat[on_mask] = fg_flat[on_mask]
        out_flat[rim] = bg_rim + alpha * (fg_flat[rim] - bg_rim)
    else:
        out_flat[on_mask] = fg_flat[on_mask]
    out.reshape(b, h * w, 3)[:, _outside_pixels(camera)] = 0.0
    if isinstance(fg_rgb, Tensor):
        return torch.from_numpy(out).to(fg_rgb.device)
    return out
