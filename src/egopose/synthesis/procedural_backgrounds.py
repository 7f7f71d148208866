"""Procedural backgrounds: random scenes seen through the fisheye, no data needed.

Geometry conventions: ``docs/conventions.md``; the design is described in ``docs/appearance.md``.

Design. Every background is an ``(H, W, 3)`` float32 numpy image in ``[0, 1]`` that is exactly
0 outside the camera's image circle, as a real fisheye frame is.
:func:`procedural_background` draws one of :data:`BACKGROUND_KINDS`:

- ``room``: a box room (floor, ceiling, four walls) with furniture boxes, door/window/picture
  rectangles on the walls, and floor tiles, planks or carpet. It is *ray traced*
  (:mod:`egopose.synthesis.scene_tracing`): each pixel's fisheye ray, rotated into the world by
  a random head orientation, is intersected with the planes, textured in the hit plane's own 2D
  coordinates and lit by an ambient term, a directional light and a ceiling lamp.
- ``outdoor``: a ground plane with a ground texture, box buildings, and a sky gradient with
  clouds, fading to a haze colour with distance.
- ``shapes``: a colour gradient with random filled circles, polygons and lines (image space).
- ``texture``: coloured multi-scale noise with optional stripes (image space).

Textures are tileable noise images (:func:`tileable_noise`, made by low-pass filtering white
noise in the Fourier domain) sampled with ``cv2.remap`` and ``BORDER_WRAP``. The generator is
the only source of randomness: the same state gives the same image.
"""

from __future__ import annotations

import cv2
import numpy as np
from jaxtyping import Float

from egopose.camera import FisheyeCamera
from egopose.synthesis.image_circle import camera_grid
from egopose.synthesis.scene_tracing import (
    BOX,
    CEILING,
    FLOOR,
    SKY,
    Room,
    plane_coords,
    sample_camera_position,
    sample_R_world_cam,
    sample_room,
    scene_ray_hits,
)

__all__ = ["BACKGROUND_KINDS", "procedural_background", "tileable_noise"]

BACKGROUND_KINDS: tuple[str, ...] = ("room", "outdoor", "shapes", "texture")
_KIND_PROBS = (0.45, 0.25, 0.2, 0.1)


_NOISE_SIZE = 64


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
        grain = _sample_tile(
            tileable_noise(rng, cutoff_cycles=12.0), along * 0.1, across, width * 4
        )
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


_ROW = 256
"""Pixels per row of the packed image-circle layout (OpenCV's remap takes maps under 32767)."""


def _inside_circle(camera: FisheyeCamera, image: np.ndarray) -> np.ndarray:
    """The pixels of ``image (H, W, ...)`` inside the camera's image circle, packed in rows of
    :data:`_ROW` (``(R, _ROW, ...)``; the last row padded with copies of the first pixel).

    A scene traced through the fisheye only needs those pixels (the rest is black), and every
    step of the tracing and texturing is per pixel, so it is computed on the packed layout."""
    inside = image[camera_grid(camera)[1]]
    pad = -len(inside) % _ROW
    packed = np.concatenate([inside, np.repeat(inside[:1], pad, axis=0)]) if pad else inside
    return packed.reshape(-1, _ROW, *image.shape[2:])


def _room_image(rng: np.random.Generator, camera: FisheyeCamera) -> np.ndarray:
    rays, _ = camera_grid(camera)
    room = sample_room(rng)
    p_cam = sample_camera_position(rng, room).astype(np.float32)
    rays_world = _inside_circle(camera, rays @ sample_R_world_cam(rng).T.astype(np.float32))
    pid, t, face_axis, box_idx = scene_ray_hits(rays_world, p_cam, room)
    p = p_cam + rays_world * t[..., None]
    a, b, normal_axis = plane_coords(pid, face_axis, p)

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
    box_noise = _sample_tile(tileable_noise(rng, cutoff_cycles=10.0), a, b, 1.0)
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
    rays, _ = camera_grid(camera)
    p_cam = np.array([0.0, rng.uniform(0.9, 1.85), 0.0], dtype=np.float32)
    rays_world = _inside_circle(camera, rays @ sample_R_world_cam(rng).T.astype(np.float32))
    buildings = []
    for _ in range(int(rng.integers(0, 8))):
        ang, dist = rng.uniform(0, 2 * np.pi), rng.uniform(6.0, 30.0)
        cx, cz = dist * np.cos(ang), dist * np.sin(ang)
        w, d, h = rng.uniform(3, 15), rng.uniform(3, 15), rng.uniform(3, 25)
        buildings.append((cx - w / 2, 0.0, cz - d / 2, cx + w / 2, h, cz + d / 2))
    pid, t, face_axis, _ = scene_ray_hits(rays_world, p_cam, None, buildings)
    t_finite = np.where(np.isfinite(t), t, 0.0)
    p = p_cam + rays_world * t_finite[..., None]
    a, b, _ = plane_coords(pid, face_axis, p)

    ground_rgb = _random_rgb(rng, (0.1, 0.6), (0.2, 0.7))
    g_noise = _sample_tile(tileable_noise(rng), a, b, rng.uniform(1.0, 4.0))
    g_fine = _sample_tile(tileable_noise(rng, cutoff_cycles=16.0), a, b, rng.uniform(0.3, 1.0))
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
            tileable_noise(rng, cutoff_cycles=4.0),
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
    c0, c1 = _random_rgb(rng, (0.0, 0.8), (0.1, 0.9)), _random_rgb(rng, (0.0, 0.8), (0.1, 0.9))
    ang = rng.uniform(0, 2 * np.pi)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    s = ((xx - w / 2) * np.cos(ang) + (yy - h / 2) * np.sin(ang)) / max(h, w) + 0.5
    img = np.ascontiguousarray(c0 + (c1 - c0) * np.clip(s, 0, 1)[..., None], dtype=np.float32)
    for _ in range(int(rng.integers(5, 25))):
        color = tuple(float(v) for v in _random_rgb(rng, (0.0, 1.0), (0.0, 1.0)))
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
        img += weight * noise[..., None] * _random_rgb(rng, (0.0, 1.0), (0.2, 1.0))
    img = 0.5 + 0.15 * img
    if rng.uniform() < 0.5:
        ang, period = rng.uniform(0, np.pi), rng.uniform(4, 40)
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        stripes = np.sin(2 * np.pi * (xx * np.cos(ang) + yy * np.sin(ang)) / period) > 0
        img = np.where(stripes[..., None], img * 0.7, img)
    return img


_PACKED = ("room", "outdoor")
"""The generators that return the packed layout of :func:`_inside_circle`."""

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
    _, valid = camera_grid(camera)
    if kind in _PACKED:  # traced on the pixels inside the circle only (_inside_circle)
        out = np.zeros((camera.height, camera.width, 3), dtype=np.float32)
        inside = img.reshape(-1, 3)[: int(np.count_nonzero(valid))]
        out[valid] = np.clip(inside, 0.0, 1.0).astype(np.float32)
        return out
    return np.where(valid[..., None], np.clip(img, 0.0, 1.0), 0.0).astype(np.float32)
