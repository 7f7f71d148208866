"""Fisheye self-view renderer: analytic ray casting of the body primitives, batched, on the CPU.

Design (geometry conventions: docs/conventions.md; the primitives: egopose.synthesis.primitives,
built by egopose.synthesis.body_model).

* **Rays, not rasterisation.** Every pixel's unit ray comes from ``camera.pixel_rays()`` (any
  :class:`~egopose.camera.FisheyeCamera`, rays past 90° included), cached per camera as
  float32. A ray meets a capsule or an ellipsoid in closed form, so the fisheye's distortion
  costs nothing and the depth is exact: ``depth_m`` is the distance along the ray (metres), not
  the ``z`` coordinate.
* **Culling, coarse to fine.** Pixels are grouped in ``tile × tile`` tiles; each tile's rays lie
  in a cone (axis = its normalised mean ray, half-angle = the largest angle to one of its rays).
  Each primitive is bounded in the camera frame (six spheres along a capsule's segment; an
  ellipsoid by its quadric's cone test and by the sphere of its largest semi-axis); a sphere
  seen from the camera is a cone of half-angle ``asin(radius / distance)``. Only the (frame,
  primitive, tile) triples whose cones overlap are cast. Tiles with no pixel inside the image
  circle are dropped; pixels outside it are never hit. Within a tile, primitives are cast
  nearest first and those behind everything already found are skipped (occlusion culling,
  :mod:`egopose.synthesis.ray_cast`): the chest hides most of the limbs behind it.
* **Nearest hit per pixel** (:mod:`egopose.synthesis.ray_cast`): a tile's candidate rows are
  reduced by a segmented minimum; the primitive whose hit equals the minimum writes the label
  and the normal; of exact ties, the last in the order capsules, then ellipsoids (by index).
* **Numerics.** float32 throughout; the per-primitive terms are torch operations, the per-ray
  ones numpy with torch's square root and norm (they differ from numpy's in the last bit, and
  the datasets were first rendered with them). Every ray's nearer root is written
  ``c / (sqrt(h) - b)`` (no cancellation), so depths are good to ~1e-6 m; only front faces
  are rendered (the nearer root must be in front of the camera): the camera is outside the body
  (the head is built around it). Neither the culling nor the blocks of the work change a bit of
  the output (``tests/synthesis/test_fast_paths.py`` checks it against the torch closed forms
  over every primitive and tile).

Example:
    >>> cam = FisheyeCamera.from_fov(256, 256, 180.0)
    >>> out = render_self_view(prims, head_camera(body).Ts_world_cam, cam)  # doctest: +SKIP
    >>> out.mask.shape, out.labels.dtype  # doctest: +SKIP
    (torch.Size([N, 256, 256]), torch.uint8)
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from jaxtyping import Bool, Float, UInt8
from torch import Tensor

from egopose.camera.fisheye import FisheyeCamera
from egopose.synthesis.primitives import Primitives
from egopose.synthesis.ray_cast import (
    CapsuleTerms,
    EllipsoidTerms,
    RayTilesNP,
    cast_chunk,
    winner_normals,
)

__all__ = ["RenderOutput", "render_self_view"]

_CAPSULE_CULL_SPHERES = 6
_DEFAULT_TILE = 8
_DEFAULT_CHUNK_FRAMES = 16


@dataclass
class RenderOutput:
    """What the camera sees of the body, per frame.

    Attributes:
        mask: ``(B, H, W)`` bool, True where a ray hits the body.
        depth_m: ``(B, H, W)`` float32, distance along the ray to the hit (metres), ``inf`` on
            background (and outside the image circle).
        labels: ``(B, H, W)`` uint8, index into ``PART_NAMES`` (0 = background).
        normals_cam: ``(B, H, W, 3)`` float32 unit outward surface normals in the camera frame
            (they face the camera), zero on background; ``None`` when not requested.
    """

    mask: Bool[Tensor, "b h w"]
    depth_m: Float[Tensor, "b h w"]
    labels: UInt8[Tensor, "b h w"]
    normals_cam: Float[Tensor, "b h w 3"] | None = None

    @property
    def foreground_fraction(self) -> Float[Tensor, " b"]:
        """Fraction of all pixels (of the image rectangle) that are foreground, per frame."""
        return self.mask.flatten(1).float().mean(dim=1)


@dataclass(frozen=True, eq=False)
class _RayTiles:
    """A camera's rays grouped in tiles, component-major for cheap broadcasting."""

    rays: Tensor  # (H*W, 3) every pixel's unit ray
    tile_rays: Tensor  # (3, T, S2) rays of each tile's slots (padding: the optical axis)
    tile_quad: Tensor  # (6, T, S2) dx², dy², dz², 2dxdy, 2dxdz, 2dydz
    tile_pixels: Tensor  # (T, S2) flat pixel index; H*W marks a padding slot
    tile_dirs: Tensor  # (T, 3) unit cone axes
    cull_cone: Tensor  # (5, T) [tile_dirs.T; tile_cos; tile_sin]: the sphere test's columns
    cull_quad: Tensor  # (7, T) [tile_axis_quad; 2 tile_chord]: the ellipsoid quadric bound's
    cull_axis: Tensor  # (4, T) [tile_dirs.T; tile_chord]: the ellipsoid front-side bound's
    cast: RayTilesNP  # the same rays, quadratic products and real slots as numpy
    slot_pixels_all: np.ndarray  # (T*S2,) flat pixel index of every slot; H*W for padding


# Module level, not closures: the jaxtyping test hook would re-decorate a closure per call.
def _f32(x: np.ndarray, device: torch.device) -> Tensor:
    return torch.as_tensor(np.ascontiguousarray(x), dtype=torch.float32, device=device)


def _to_cam(R_cw: np.ndarray, t_cw: np.ndarray, p_world: np.ndarray) -> np.ndarray:
    return np.einsum("bpij,bpj->bpi", R_cw, p_world) + t_cw


@functools.lru_cache(maxsize=16)
def _ray_tiles(camera: FisheyeCamera, device: str, tile: int) -> _RayTiles:
    H, W = camera.height, camera.width
    HW = H * W
    rays64 = np.asarray(camera.pixel_rays(), dtype=np.float64).reshape(HW, 3)
    valid = np.asarray(camera.valid_mask()).reshape(HW)
    th, tw = math.ceil(H / tile), math.ceil(W / tile)
    r = np.arange(th * tile).reshape(th, 1, tile, 1)
    c = np.arange(tw * tile).reshape(1, tw, 1, tile)
    flat = np.where((r < H) & (c < W), r * W + c, HW).reshape(th * tw, tile * tile)
    flat = np.where(valid[np.minimum(flat, HW - 1)] & (flat < HW), flat, HW)
    flat = flat[(flat < HW).any(axis=1)]
    real = flat < HW
    members = np.concatenate([rays64, [[0.0, 0.0, 1.0]]])[flat]  # (T, S2, 3)
    mean = (members * real[..., None]).sum(axis=1)
    dirs = mean / np.linalg.norm(mean, axis=-1, keepdims=True)
    cosines = np.where(real, np.einsum("tsi,ti->ts", members, dirs), 1.0)
    # A margin so rays on a cone's rim are not culled by float32 round-off.
    half = np.arccos(np.clip(cosines.min(axis=1), -1.0, 1.0)) + 1e-4
    dx, dy, dz = np.moveaxis(members, -1, 0)
    quad = np.stack([dx * dx, dy * dy, dz * dz, 2 * dx * dy, 2 * dx * dz, 2 * dy * dz])
    ax, ay, az = dirs.T
    axis_quad = np.stack([ax * ax, ay * ay, az * az, 2 * ax * ay, 2 * ax * az, 2 * ay * az])
    chord = 2.0 * np.sin(half / 2.0)
    dev = torch.device(device)
    f32 = functools.partial(_f32, device=dev)
    tile_rays, tile_quad = f32(np.moveaxis(members, -1, 0)), f32(quad)
    return _RayTiles(
        rays=f32(rays64),
        tile_rays=tile_rays,
        tile_quad=tile_quad,
        tile_pixels=torch.as_tensor(flat, dtype=torch.long, device=dev),
        tile_dirs=f32(dirs),
        cull_cone=f32(np.concatenate([dirs.T, np.cos(half)[None], np.sin(half)[None]])),
        cull_quad=f32(np.concatenate([axis_quad, 2.0 * chord[None]])),
        cull_axis=f32(np.concatenate([dirs.T, chord[None]])),
        cast=RayTilesNP(rays=tile_rays.cpu().numpy(), quad=tile_quad.cpu().numpy(), real=real),
        slot_pixels_all=flat.reshape(-1),
    )


def _ellipsoid_metric(R: Tensor, semi: Tensor) -> Tensor:
    """``M = R diag(1/s²) Rᵀ``: ``(p - c)ᵀ M (p - c) = 1`` on the surface; ``(..., 3, 3)``."""
    return (R / (semi * semi)[..., None, :]) @ R.transpose(-1, -2)


def _sym6(M: Tensor) -> list[Tensor]:
    """The 6 distinct entries of symmetric ``(..., 3, 3)`` matrices, in ``tile_quad`` order."""
    return [M[..., 0, 0], M[..., 1, 1], M[..., 2, 2], M[..., 0, 1], M[..., 0, 2], M[..., 1, 2]]


def _cull_ellipsoids(c: Tensor, M: Tensor, tiles: _RayTiles) -> Tensor:
    """``(B, E, T)`` bool: may a ray of each tile enter each ellipsoid (conservative).

    From the camera (outside: ``C = cᵀMc - 1 > 0``) a ray ``d`` enters the ellipsoid iff
    ``d · w > 0`` and ``g(d) = dᵀ Q d ≥ 0`` with ``w = M c``, ``Q = w wᵀ - C M``. Over a tile,
    ``|d - axis| ≤ ε`` (its chord), so ``g(d) ≤ g(axis) + 2 ε ‖Q‖_F`` and
    ``d · w ≤ axis · w + ε ‖w‖``. This is far tighter than a bounding sphere for an ellipsoid
    next to the camera (the head).
    """
    w = (M @ c[..., None])[..., 0]  # (B, E, 3)
    C = (c * w).sum(-1) - 1.0
    Q = w[..., :, None] * w[..., None, :] - C[..., None, None] * M
    # Both bounds are one product each with the per-tile columns of ``_RayTiles.cull_quad`` and
    # ``cull_axis``: [sym6(Q), ‖Q‖_F] · [axis quad; 2ε] and [w, ‖w‖] · [axis; ε].
    q_rows = torch.stack([*_sym6(Q), Q.flatten(-2).norm(dim=-1)], dim=-1)  # (B, E, 7)
    w_rows = torch.cat([w, w.norm(dim=-1, keepdim=True)], dim=-1)  # (B, E, 4)
    return (q_rows @ tiles.cull_quad >= 0) & (w_rows @ tiles.cull_axis > 0) & (C > 0)[..., None]


def _cull(centres: Tensor, radii: Tensor, tiles: _RayTiles, pieces: int = 1) -> Tensor:
    """``(B, Q / pieces, T)`` bool: does each bounding sphere's cone overlap each tile's cone
    (with ``pieces > 1``: any of each run of ``pieces`` consecutive spheres, a capsule's).

    The sphere (centre at distance ``ρ``, radius ``r``) subtends ``h = asin(r/ρ)``; the cones
    overlap when the angle between the axes is at most ``h + α``, i.e.
    ``c · d ≥ ρ cos(h + α) = ρ cos h cos α - r sin α``. A camera inside the sphere sees it
    everywhere.
    """
    dist = centres.norm(dim=-1)  # (B, Q)
    dist_cos_h = torch.sqrt((dist * dist - radii * radii).clamp_min(0.0))
    # ``c · d - ρ cos h cos α + r sin α`` is one product [c, -ρ cos h, r] · [d; cos α; sin α]
    # (``_RayTiles.cull_cone``); a camera inside a sphere gets the row [0, 0, 0, 0, 1], whose
    # product ``sin α`` is positive on every tile.
    rows = torch.cat([centres, -dist_cos_h[..., None], radii[..., None]], dim=-1)  # (B, Q, 5)
    inside = dist <= radii
    if bool(inside.any()):
        rows = torch.where(inside[..., None], rows.new_tensor([0.0, 0.0, 0.0, 0.0, 1.0]), rows)
    gap = rows @ tiles.cull_cone  # (B, Q, T)
    if pieces > 1:
        gap = gap.unflatten(1, (-1, pieces)).amax(dim=2)
    return gap >= 0


def _capsule_terms(a: Tensor, b: Tensor, r: Tensor, per_frame: int) -> CapsuleTerms:
    """The per-capsule terms of the ray-capsule closed form (``a``, ``b`` ``(K, 3)`` segment
    ends, ``r`` ``(K,)`` radii, camera frame), in the float32 operations of the design notes."""
    ba = b - a
    baba = (ba * ba).sum(-1)
    baoa = -(ba * a).sum(-1)
    aa = (a * a).sum(-1)
    bb = (b * b).sum(-1)
    rr = r * r
    qc = baba * aa - baoa * baoa - rr * baba
    a64, ba64 = a.double().numpy(), ba.double().numpy()
    s = -(a64 * ba64).sum(-1) / np.maximum((ba64 * ba64).sum(-1), 1e-300)
    closest = a64 + np.clip(s, 0.0, 1.0)[:, None] * ba64
    return CapsuleTerms(
        a=np.ascontiguousarray(a.numpy().T),
        ba=np.ascontiguousarray(ba.numpy().T),
        baba=baba.numpy(),
        neg_baba=(-baba).numpy(),
        baoa=baoa.numpy(),
        qc=qc.numpy(),
        cc_a=(aa - rr).numpy(),
        cc_b=(bb - rr).numpy(),
        near=np.linalg.norm(closest, axis=-1) - r.double().numpy(),
        per_frame=per_frame,
    )


def _ellipsoid_terms(c: Tensor, M: Tensor, semi: Tensor, per_frame: int) -> EllipsoidTerms:
    """The per-ellipsoid terms (``c`` ``(K, 3)`` centres, ``M`` ``(K, 3, 3)`` metrics,
    ``semi`` ``(K, 3)`` semi-axes)."""
    Mc = (M @ c[:, :, None])[:, :, 0]
    qc = (c * Mc).sum(-1) - 1.0
    near = np.linalg.norm(c.double().numpy(), axis=-1) - semi.double().numpy().max(axis=-1)
    return EllipsoidTerms(
        m6=torch.stack(_sym6(M)).numpy(),
        m9=np.ascontiguousarray(M.numpy().transpose(1, 2, 0)),
        c=np.ascontiguousarray(c.numpy().T),
        mc=np.ascontiguousarray(Mc.numpy().T),
        qc=qc.numpy(),
        near=near,
        per_frame=per_frame,
    )


def _as_transforms(Ts_world_cam: np.ndarray | Tensor) -> np.ndarray:
    T = Ts_world_cam.detach().cpu().numpy() if isinstance(Ts_world_cam, Tensor) else Ts_world_cam
    T = np.asarray(T, dtype=np.float64)
    if T.ndim == 2:
        T = T[None]
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"Ts_world_cam must have shape (B, 4, 4), got {T.shape}")
    return T


def render_self_view(
    prims: Primitives,
    Ts_world_cam: Float[np.ndarray, "b 4 4"] | Float[Tensor, "b 4 4"],
    camera: FisheyeCamera,
    *,
    frames: Sequence[int] | np.ndarray | None = None,
    device: str | torch.device = "cpu",
    normals: bool = True,
    tile: int = _DEFAULT_TILE,
    chunk_frames: int = _DEFAULT_CHUNK_FRAMES,
) -> RenderOutput:
    """Render what the head camera sees of the wearer's body.

    Args:
        prims: the body's primitives (world frame), ``N`` frames.
        Ts_world_cam: ``(B, 4, 4)`` camera poses, row ``i`` for ``frames[i]`` (all ``N`` frames
            when ``frames`` is None, so ``B == N``).
        camera: the fisheye camera (any size, FOV, distortion).
        frames: indices into ``prims``' frame axis, ``B`` of them; default all.
        device: torch device of the outputs (the work runs on the CPU).
        normals: also compute ``normals_cam`` (what :func:`~egopose.synthesis.shading.shade` reads).
        tile: culling tile size in pixels.
        chunk_frames: frames cast together (bounds the memory of the per-pixel pass).

    Returns:
        :class:`RenderOutput` with ``B`` frames.
    """
    T = _as_transforms(Ts_world_cam)
    idx = np.arange(prims.num_frames) if frames is None else np.asarray(frames, dtype=np.int64)
    if idx.ndim != 1:
        raise ValueError(f"frames must be a 1-D sequence of indices, got shape {idx.shape}")
    if idx.size and (idx.min() < -prims.num_frames or idx.max() >= prims.num_frames):
        raise ValueError(
            f"frames out of range for {prims.num_frames} frames: {idx.min()}..{idx.max()}"
        )
    if T.shape[0] != idx.size:
        raise ValueError(
            f"Ts_world_cam has {T.shape[0]} poses but {idx.size} frames are rendered "
            "(pass Ts_world_cam[frames] with frames=...)"
        )
    if tile < 1 or chunk_frames < 1:
        raise ValueError(f"tile and chunk_frames must be >= 1, got {tile}, {chunk_frames}")
    dev = torch.device(device)
    tiles = _ray_tiles(camera, "cpu", int(tile))
    H, W = camera.height, camera.width
    HW, B = H * W, idx.size
    depth = np.full((B, HW), np.inf, np.float32)
    labels = np.zeros((B, HW), np.uint8)
    normals_out = np.zeros((B, HW, 3), np.float32) if normals else None

    # Primitives in each camera frame (float64 on the host, then float32).
    Ts_cam_world = np.linalg.inv(T)
    R_cw, t_cw = Ts_cam_world[:, None, :3, :3], Ts_cam_world[:, None, :3, 3]

    to_cam = functools.partial(_to_cam, R_cw, t_cw)
    f32 = functools.partial(_f32, device=torch.device("cpu"))
    cap_a = f32(to_cam(prims.capsule_a_world_m[idx]))
    cap_b = f32(to_cam(prims.capsule_b_world_m[idx]))
    ell_c = f32(to_cam(prims.ellipsoid_center_world_m[idx]))
    ell_R = f32(R_cw @ prims.ellipsoid_Rs_world[idx])
    ell_s = f32(prims.ellipsoid_semi_axes_m[idx])
    cap_r = f32(prims.capsule_radius_m)
    C, S = prims.num_capsules, _CAPSULE_CULL_SPHERES
    piece = (torch.arange(S, dtype=torch.float32) + 0.5) / S

    # Label of a winner key (capsules, then ellipsoids; the last entry, key -1, is background).
    part_lut = np.concatenate([prims.capsule_part_ids, prims.ellipsoid_part_ids, [0]]).astype(
        np.uint8
    )

    with torch.no_grad():
        for start in range(0, B, chunk_frames):
            sl = slice(start, min(start + chunk_frames, B))
            nb = sl.stop - sl.start
            a, b, ec = cap_a[sl], cap_b[sl], ell_c[sl]
            eM = _ellipsoid_metric(ell_R[sl], ell_s[sl])
            # Bounding spheres: S equal pieces of each capsule, one sphere per ellipsoid.
            centres = a[:, :, None] + piece[None, None, :, None] * (b - a)[:, :, None]
            radii = (b - a).norm(dim=-1)[:, :, None] / (2 * S) + cap_r[None, :, None]
            T_ = tiles.tile_dirs.shape[0]
            hit_caps = _cull(
                centres.reshape(nb, C * S, 3),
                radii.expand(nb, C, S).reshape(nb, C * S),
                tiles,
                pieces=S,
            )
            # The cone test of the quadric is loose for small ellipsoids far from the camera (the
            # hands, the feet), their bounding sphere (the largest semi-axis) is tight there.
            hit_ells = _cull_ellipsoids(ec, eM, tiles) & _cull(ec, ell_s[sl].amax(dim=-1), tiles)
            E = ec.shape[1]
            caps = _capsule_terms(a.reshape(nb * C, 3), b.reshape(nb * C, 3), cap_r.repeat(nb), C)
            ells = _ellipsoid_terms(
                ec.reshape(nb * E, 3), eM.reshape(nb * E, 3, 3), ell_s[sl].reshape(nb * E, 3), E
            )
            slot_depth, slot_key = cast_chunk(
                tiles.cast, caps, ells, hit_caps.numpy(), hit_ells.numpy()
            )
            # The won tile slots -> their pixels (every other pixel stays background).
            TS = T_ * tiles.cast.rays.shape[2]
            won = np.flatnonzero(slot_key.reshape(-1) >= 0)
            pixel = (won // TS) * HW + np.take(tiles.slot_pixels_all, won % TS)
            np.put(depth[sl], pixel, np.take(slot_depth, won))
            np.put(labels[sl], pixel, np.take(part_lut, np.take(slot_key, won)))
            if normals_out is not None:
                winner_normals(
                    normals_out[sl].reshape(-1, 3),
                    won,
                    pixel,
                    tiles.cast,
                    slot_depth,
                    slot_key,
                    caps,
                    ells,
                )

    depth_img = torch.from_numpy(depth.reshape(B, H, W)).to(dev)
    return RenderOutput(
        mask=depth_img < float("inf"),
        depth_m=depth_img,
        labels=torch.from_numpy(labels.reshape(B, H, W)).to(dev),
        normals_cam=(
            torch.from_numpy(normals_out.reshape(B, H, W, 3)).to(dev)
            if normals_out is not None
            else None
        ),
    )
