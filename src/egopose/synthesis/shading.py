"""Lambertian shading of the rendered wearer: an appearance and a render become RGB.

The renderer (:mod:`egopose.synthesis.render`) gives, per pixel, a body-part label, a depth and a
camera-frame normal; :func:`shade` turns that into an RGB foreground with the materials of an
:class:`~egopose.synthesis.appearance.Appearance`. Geometry conventions (OpenCV camera frame,
pixel centres at integers): ``docs/conventions.md``; the design is described in
``docs/appearance.md``.

Design
------
* A material's pattern is evaluated at a 3D *texture coordinate* per pixel (metres): the
  render's body-frame surface points when it provides ``points_body``; otherwise the
  camera-frame surface point ``ray · depth`` when a camera is given; otherwise the pixel
  position scaled as if the surface were :data:`NOMINAL_SURFACE_DISTANCE_M` away. Patterns are
  smooth (a sine squashed by a sharpness factor, not a step) so they do not alias at 256 px.
* :func:`shade` applies ``albedo · light_rgb · (a + (1 − a) · k · max(0, n · l))`` (ambient
  ``a``, intensity ``k``) with a light
  direction ``l`` drawn per frame (biased towards image-up, where ceilings and the sky are), then
  clamps to ``[0, 1]``. Only foreground pixels are computed (gathered into a flat list), so the
  cost scales with the visible body, and the result is exactly zero on the background.

``shade`` reads only ``mask``, ``labels``, ``normals_cam``, ``depth_m`` and the optional
``points_body`` of the render, so any object with those attributes works (duck typing).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch
from jaxtyping import Bool, Float, UInt8
from torch import Tensor

from egopose.camera import FisheyeCamera
from egopose.synthesis.appearance import Appearance
from egopose.synthesis.pixel_rows import put_rows, take_rows
from egopose.synthesis.primitives import PART_NAMES

__all__ = [
    "NOMINAL_SURFACE_DISTANCE_M",
    "RenderLike",
    "ShadingConfig",
    "sample_light_dirs",
    "shade",
]

# Texture coordinates without depth information: a pixel is taken to be this far away.
NOMINAL_SURFACE_DISTANCE_M = 0.5


# A stripe/check edge spans about 1/_PATTERN_SHARPNESS of a half period.
_PATTERN_SHARPNESS = 4.0


@runtime_checkable
class RenderLike(Protocol):
    """What :func:`shade` reads from a render (``egopose.synthesis.render.RenderOutput``)."""

    mask: Bool[Tensor, "b h w"]
    depth_m: Float[Tensor, "b h w"]
    labels: UInt8[Tensor, "b h w"]
    normals_cam: Float[Tensor, "b h w 3"] | None


@dataclass(frozen=True)
class ShadingConfig:
    """Lighting ranges for :func:`shade` (each drawn per frame, uniformly).

    Attributes:
        ambient: ``(lo, hi)`` ambient fraction in ``[0, 1]``.
        intensity: ``(lo, hi)`` diffuse light intensity (``≥ 0``); a surface facing the light
            receives ``ambient + (1 - ambient) · intensity``.
        up_bias: how strongly the light direction leans towards image-up (``-y_cam``): the
            direction is ``normalize(up_bias · (0, -1, 0) + g)`` with ``g`` a standard normal
            3-vector.
        tint: max deviation of the light's per-channel colour from white, ``[0, 0.5]``.
    """

    ambient: tuple[float, float] = (0.25, 0.55)
    intensity: tuple[float, float] = (0.7, 1.1)
    up_bias: float = 1.0
    tint: float = 0.08

    def __post_init__(self) -> None:
        _check_range("ambient", self.ambient, 0.0, 1.0)
        _check_range("intensity", self.intensity, 0.0, math.inf)
        if not (math.isfinite(self.up_bias) and self.up_bias >= 0):
            raise ValueError(f"up_bias must be finite and >= 0, got {self.up_bias!r}")
        if not 0.0 <= self.tint <= 0.5:
            raise ValueError(f"tint must be in [0, 0.5], got {self.tint!r}")


def _check_range(name: str, value: Any, lo: float, hi: float) -> None:
    ok = isinstance(value, tuple) and len(value) == 2
    if ok:
        a, b = (float(v) for v in value)
        ok = math.isfinite(a) and not math.isnan(b) and lo <= a <= b <= hi
    if not ok:
        raise ValueError(
            f"{name} must be a tuple (lo, hi) with {lo} <= lo <= hi <= {hi}, got {value!r}"
        )


@functools.lru_cache(maxsize=8)
def _camera_rays(camera: FisheyeCamera) -> np.ndarray:
    """Unit pixel rays ``(H·W, 3)`` float32 of a camera (cached: the inverse needs Newton steps)."""
    rays = camera.pixel_rays().reshape(-1, 3).astype(np.float32)
    rays.setflags(write=False)
    return rays


def sample_light_dirs(
    rng: np.random.Generator, n: int, config: ShadingConfig = ShadingConfig()
) -> np.ndarray:
    """``(n, 3)`` unit light directions (towards the light) in the camera frame."""
    g = rng.normal(size=(n, 3))
    g[:, 1] -= config.up_bias
    return g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12)


def _pattern_weight(pattern: str, phases: np.ndarray) -> np.ndarray:
    """Mixing weight in ``[0, 1]`` of ``alt_rgb`` from per-pixel phases ``(N, 3)`` (periods)."""
    waves = np.sin(np.float32(2.0 * math.pi) * phases)
    if pattern == "stripes":
        w = waves[:, 0] * np.float32(_PATTERN_SHARPNESS)
    elif pattern == "checks":
        w = waves[:, 0] * waves[:, 1] * np.float32(2.0 * _PATTERN_SHARPNESS)
    else:  # noise: a sum of three incommensurate waves (left to right), unsharpened
        w = (waves[:, 0] + waves[:, 1] + waves[:, 2]) * np.float32(1.0 / 1.5)
    return np.clip(0.5 + 0.5 * w, 0.0, 1.0)


def _numpy(x: Any) -> np.ndarray:
    return x.detach().cpu().numpy() if isinstance(x, Tensor) else np.asarray(x)


def _texture_points(
    render: RenderLike, fg: np.ndarray, camera: FisheyeCamera | None, b: int, h: int, w: int
) -> np.ndarray:
    """Texture coordinates ``(N, 3)`` float32 (m) of the foreground pixels ``fg`` (flat indices)."""
    points_body = getattr(render, "points_body", None)
    if points_body is not None:
        pts = _numpy(points_body)
        if pts.shape != (b, h, w, 3):
            raise ValueError(f"render.points_body must be ({b}, {h}, {w}, 3), got {pts.shape}")
        return pts.reshape(-1, 3)[fg].astype(np.float32)
    pix = fg % (h * w)
    if camera is not None:
        if (camera.height, camera.width) != (h, w):
            raise ValueError(f"camera is {camera.height}x{camera.width} but the render is {h}x{w}")
        depth = _numpy(render.depth_m).reshape(-1)[fg].astype(np.float32)
        pts = take_rows(_camera_rays(camera), pix)
        pts *= depth[:, None]
        return pts
    # No depth: the pixel grid as a plane NOMINAL_SURFACE_DISTANCE_M away, for a 180° lens whose
    # image circle spans the width (f = W / π pixels per radian).
    metres_per_px = np.float32(NOMINAL_SURFACE_DISTANCE_M * math.pi / w)
    u = (pix % w).astype(np.float32) - np.float32((w - 1) / 2.0)
    v = (pix // w).astype(np.float32) - np.float32((h - 1) / 2.0)
    return np.stack([u, v, np.zeros_like(u)], axis=1) * metres_per_px


def shade(
    render: RenderLike,
    appearance: Appearance,
    rng: np.random.Generator,
    *,
    camera: FisheyeCamera | None = None,
    config: ShadingConfig = ShadingConfig(),
    light_dirs_cam: Float[np.ndarray, "b 3"] | None = None,
) -> Float[Tensor, "b h w 3"]:
    """Colour a render: textured albedo under ambient + Lambertian light, one light per frame.

    Args:
        render: a ``RenderOutput`` (or anything with ``mask`` (B,H,W) bool, ``labels`` (B,H,W)
            uint8 ``PART_NAMES`` ids, ``normals_cam`` (B,H,W,3), ``depth_m`` (B,H,W), and an
            optional ``points_body`` (B,H,W,3)); torch tensors or numpy arrays.
        appearance: the person's materials and garment cut.
        rng: draws the per-frame light (direction, ambient, intensity, tint).
        camera: when given (and the render has no ``points_body``), textures live on the 3D
            surface points ``ray · depth`` instead of the pixel grid.
        config: lighting ranges.
        light_dirs_cam: ``(B, 3)`` light directions (towards the light, camera frame) to use
            instead of random ones; ambient/intensity/tint are still drawn.

    Returns:
        ``(B, H, W, 3)`` float32 torch tensor, RGB in ``[0, 1]``, exactly 0 where the mask is
        false, on the device of ``render.mask`` (computed with numpy on the CPU: only the
        foreground pixels are touched).
    """
    mask = _numpy(render.mask)
    if mask.ndim != 3 or mask.dtype != np.bool_:
        raise ValueError(f"render.mask must be (B, H, W) bool, got {mask.shape} {mask.dtype}")
    b, h, w = (int(n) for n in mask.shape)
    labels = _numpy(render.labels)
    if getattr(render, "normals_cam", None) is None:
        raise ValueError("render.normals_cam is None: render with normals to shade")
    normals = _numpy(render.normals_cam)
    if labels.shape != (b, h, w):
        raise ValueError(f"render.labels must be ({b}, {h}, {w}), got {labels.shape}")
    if normals.shape != (b, h, w, 3):
        raise ValueError(f"render.normals_cam must be ({b}, {h}, {w}, 3), got {normals.shape}")

    # Per-frame light, drawn first so the stream of draws does not depend on the image content.
    if light_dirs_cam is None:
        light = sample_light_dirs(rng, b, config)
    else:
        light = np.asarray(light_dirs_cam, dtype=np.float64).reshape(b, 3)
        light = light / np.maximum(np.linalg.norm(light, axis=1, keepdims=True), 1e-12)
    ambient = rng.uniform(*config.ambient, size=b)
    intensity = rng.uniform(*config.intensity, size=b)
    light_rgb = 1.0 + rng.uniform(-config.tint, config.tint, size=(b, 3))

    out = np.zeros((b * h * w, 3), dtype=np.float32)
    fg = np.flatnonzero(mask)
    if fg.size:
        # Per pixel, channel by channel (contiguous 1-D operations: numpy's (N, 3) broadcasts
        # cost several times more); the same float32 operations as the (N, 3) formulas.
        label_fg = labels.reshape(-1)[fg].astype(np.intp)
        if int(label_fg.max()) >= len(PART_NAMES):
            raise ValueError(
                f"render.labels holds id {int(label_fg.max())} >= {len(PART_NAMES)} parts"
            )
        material_fg = np.asarray(appearance.part_material_ids())[label_fg]
        pts = _texture_points(render, fg, camera, b, h, w)
        albedo = np.empty((3, fg.size), dtype=np.float32)
        albedo[:] = np.asarray(appearance.skin.rgb, dtype=np.float32)[:, None]
        for slot, material in enumerate(appearance.materials):
            sel = np.flatnonzero(material_fg == slot)
            if sel.size == 0:
                continue
            rgb = np.asarray(material.rgb, dtype=np.float32)
            if material.pattern == "solid":
                albedo[:, sel] = rgb[:, None]
                continue
            alt = np.asarray(material.alt_rgb, dtype=np.float32)
            phases = take_rows(pts, sel) @ material.wave_matrix().T.astype(np.float32)
            phases += np.float32(material.phase)
            t = _pattern_weight(material.pattern, phases)
            step = alt - rgb
            for k in range(3):
                albedo[k, sel] = rgb[k] + t * step[k]

        frame = fg // (h * w)
        n_fg = take_rows(np.ascontiguousarray(normals, dtype=np.float32).reshape(-1, 3), fg)
        light32 = light.astype(np.float32)
        ndotl = n_fg[:, 0] * np.take(light32[:, 0], frame)  # the einsum "ij,ij->i", in order
        ndotl += n_fg[:, 1] * np.take(light32[:, 1], frame)
        ndotl += n_fg[:, 2] * np.take(light32[:, 2], frame)
        np.maximum(ndotl, np.float32(0.0), out=ndotl)
        amb = np.take(ambient.astype(np.float32), frame)
        diffuse = (1.0 - amb) * np.take(intensity.astype(np.float32), frame)
        level = amb + diffuse * ndotl
        light_rgb32 = light_rgb.astype(np.float32)
        shaded = np.empty((fg.size, 3), dtype=np.float32)
        for k in range(3):
            radiance = level * np.take(light_rgb32[:, k], frame)
            np.clip(albedo[k] * radiance, 0.0, 1.0, out=shaded[:, k])
        put_rows(out, fg, shaded)
    result = torch.from_numpy(out.reshape(b, h, w, 3))
    device = render.mask.device if isinstance(render.mask, Tensor) else None
    return result if device is None or device.type == "cpu" else result.to(device)
