"""Ray tracing the scenes behind the wearer: a furnished box room, or open ground with buildings.

Geometry conventions (world +y up, floor ``y = 0``, OpenCV camera frame): ``docs/conventions.md``;
the backgrounds' design: ``docs/appearance.md``.

Design. A :class:`Room` is an axis-aligned box (floor, ceiling, four walls) with furniture
boxes against its walls; an open scene is the ground plane ``y = 0`` with box buildings and the
sky. :func:`scene_ray_hits` intersects every fisheye ray, rotated into the world by a head
orientation (:func:`level_R_world_cam`, :func:`sample_R_world_cam`), with those planes and
boxes (slab test) and returns, per ray, the hit surface's :data:`PLANE_NAMES` id, the ray
parameter and, for boxes, the face's axis and the box's index. A pixel is textured in the 2D
coordinates of the plane it hits (:func:`plane_coords`), so straight room edges bend exactly as
the lens bends them. :func:`room_plane_ids` exposes the per-pixel plane ids.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from jaxtyping import Float, Int

from egopose.camera import FisheyeCamera
from egopose.geometry.transforms import rot_x, rot_y, rot_z
from egopose.synthesis.image_circle import camera_grid

__all__ = [
    "BOX",
    "CEILING",
    "FLOOR",
    "PLANE_NAMES",
    "SKY",
    "Room",
    "level_R_world_cam",
    "plane_coords",
    "room_plane_ids",
    "sample_R_world_cam",
    "sample_camera_position",
    "sample_room",
    "scene_ray_hits",
]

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


# A level head camera (looking along world +z, image up = world up): columns x, y, z of cam.
_R_WORLD_CAM_LEVEL = np.diag([-1.0, -1.0, 1.0])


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


def sample_camera_position(rng: np.random.Generator, room: Room) -> np.ndarray:
    """A random head-camera centre in ``room``: 0.3 m from the walls, 0.9-1.85 m high and not
    within 0.2 m of a box (the room's centre at 1.6 m, lower under a low ceiling, if 100 draws
    find none)."""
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


def _slab(
    box: Sequence[float], o: np.ndarray, inv: Sequence[np.ndarray], k: int
) -> tuple[np.ndarray, np.ndarray]:
    """Entry and exit ray parameters of the slab of ``box`` along axis ``k``."""
    t0 = (box[k] - o[k]) * inv[k]
    t1 = (box[k + 3] - o[k]) * inv[k]
    return np.minimum(t0, t1), np.maximum(t0, t1)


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
            near, far = _slab(box, o, inv, 0)
            axis = np.zeros(t.shape, dtype=np.int8)
            for k in (1, 2):
                lo_k, hi_k = _slab(box, o, inv, k)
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
    p_world_cam: Float[np.ndarray, "xyz=3"] | Sequence[float],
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
    p_world_cam: Float[np.ndarray, "xyz=3"] | Sequence[float],
) -> Int[np.ndarray, "h w"]:
    """Per pixel, the :data:`PLANE_NAMES` id of the room surface seen; ``-1`` off the circle.

    ``p_world_cam`` is the camera centre ``(3,)`` in the world (m), inside the room.
    """
    rays, valid = camera_grid(camera)
    pid, _, _, _ = scene_ray_hits(rays @ np.asarray(R_world_cam).T, p_world_cam, room)
    return np.where(valid, pid, -1).astype(np.int8)


def plane_coords(pid: np.ndarray, face_axis: np.ndarray, p: np.ndarray) -> tuple:
    """2D texture coordinates (m) in each hit's plane, and its unit normal (world)."""
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    # Normal axis per hit: floor/ceiling/sky -> y, walls x -> x, walls z -> z, box -> its face.
    normal_axis = np.select([pid <= CEILING, pid <= 3, pid <= 5], [1, 0, 2], default=1)
    normal_axis = np.where(pid == BOX, face_axis, normal_axis)
    a = np.where(normal_axis == 0, z, x)
    b = np.where(normal_axis == 1, z, y)
    return a.astype(np.float32), b.astype(np.float32), normal_axis
