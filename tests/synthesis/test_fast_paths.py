"""The fast paths of ``egopose synth`` give exactly the bytes of the formulas they replaced.

Each reference here is the straightforward version the fast path replaced (torch closed forms
over every primitive and tile with a scatter depth test; (N, 3) numpy shading; fancy-index
compositing; boolean-mask augmentation; numpy 8-bit rounding), and the fast path must match it
bit for bit: a dataset built after the speed-up holds the same arrays and JPEG bytes as before
(docs/dataset.md, "Speed"). The renderer is compared on a body whose hands, arms and legs cover
and hide each other, so the occlusion culling is exercised.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import torch

from egopose.camera import FisheyeCamera, HeadRigConfig, head_camera
from egopose.motion.procedural import generate_sequence
from egopose.skeleton.body import body_poses
from egopose.synthesis import ray_cast, storage
from egopose.synthesis.appearance import sample_appearance
from egopose.synthesis.augment import (
    AugmentConfig,
    _colour_matrix,
    _noise_field,
    _rho2,
    photometric_augment,
)
from egopose.synthesis.body_model import build_primitives
from egopose.synthesis.body_shape import body_shape_bank
from egopose.synthesis.composite import composite
from egopose.synthesis.image_circle import outside_pixels
from egopose.synthesis.render import _ray_tiles, render_self_view
from egopose.synthesis.sequence import jpeg_frames
from egopose.synthesis.shading import ShadingConfig, _camera_rays, sample_light_dirs, shade
from egopose.synthesis.threads import _blas_threads, single_threaded

CAM = FisheyeCamera.from_fov(64, 64, 180.0)
INF = float("inf")


def scene(frames: int = 8):
    """Primitives of a procedural body and ``frames`` poses of a head camera pitched down, in
    which arms, hands, legs and feet cover and hide one another (and the torso)."""
    body = body_poses(generate_sequence(3, 6.0))
    prims = build_primitives(body, body_shape_bank(2, seed=4)[1])
    Ts = np.asarray(head_camera(body, HeadRigConfig(mount_pitch_deg=45.0)).Ts_world_cam)
    idx = np.linspace(0, body.num_frames - 1, frames).astype(np.int64)
    return prims, Ts[idx], idx


def render(prims, Ts, idx, **kw):
    return render_self_view(prims, Ts, CAM, frames=idx, **kw)


# ---- the renderer: torch closed forms, every primitive against every tile -----------------


def _root(b: torch.Tensor, c: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    return c / (torch.sqrt(h.clamp_min(0.0)) - b), (h >= 0) & (b < 0) & (c > 0)


def _capsule_t(d, a, b, r):
    ba = b - a
    ad = a[:, 0:1] * d[0] + a[:, 1:2] * d[1] + a[:, 2:3] * d[2]
    bard = ba[:, 0:1] * d[0] + ba[:, 1:2] * d[1] + ba[:, 2:3] * d[2]
    baba = (ba * ba).sum(-1, keepdim=True)
    baoa = -(ba * a).sum(-1, keepdim=True)
    aa, bb, rr = (a * a).sum(-1, keepdim=True), (b * b).sum(-1, keepdim=True), (r * r)[:, None]
    qa, qb, qc = baba - bard * bard, -baba * ad - baoa * bard, baba * aa - baoa * baoa - rr * baba
    t_cyl, ok = _root(qb, qc, qb * qb - qa * qc)
    y = baoa + t_cyl * bard
    t = torch.where(ok & (y > 0) & (y < baba), t_cyl, INF)
    for bh, cc in ((-ad, aa - rr), (-(ad + bard), bb - rr)):
        t_s, ok_s = _root(bh, cc, bh * bh - cc)
        t = torch.minimum(t, torch.where(ok_s, t_s, INF))
    return t


def _sym6(M):
    return [M[..., 0, 0], M[..., 1, 1], M[..., 2, 2], M[..., 0, 1], M[..., 0, 2], M[..., 1, 2]]


def _ellipsoid_t(d, quad, c, M):
    qa = sum(mk[:, None] * qk for mk, qk in zip(_sym6(M), quad, strict=True))
    Mc = (M @ c[:, :, None])[:, :, 0]
    qb = -(Mc[:, 0:1] * d[0] + Mc[:, 1:2] * d[1] + Mc[:, 2:3] * d[2])
    qc = (c * Mc).sum(-1, keepdim=True) - 1.0
    t, ok = _root(qb, qc, qb * qb - qa * qc)
    return torch.where(ok, t, INF)


def _normals(kind, p, g0, g1):
    if kind == "capsule":
        ba = g1 - g0
        s = (((p - g0) * ba).sum(-1) / (ba * ba).sum(-1).clamp_min(1e-12)).clamp(0.0, 1.0)
        n = p - g0 - s.unsqueeze(-1) * ba
    else:
        n = (g1 @ (p - g0)[:, :, None])[:, :, 0]
    return n / n.norm(dim=-1, keepdim=True).clamp_min(1e-12)


def reference_render(prims, Ts, idx, camera):
    """Every (frame, primitive, tile): the nearest hit by scatter, labels and normals written in
    the order capsules then ellipsoids (the last of exact ties wins)."""
    tiles = _ray_tiles(camera, "cpu", 8)
    f32 = lambda x: torch.as_tensor(np.ascontiguousarray(x), dtype=torch.float32)  # noqa: E731
    T_cw = np.linalg.inv(Ts)
    R, t0 = T_cw[:, None, :3, :3], T_cw[:, None, :3, 3]
    to_cam = lambda p: f32(np.einsum("bpij,bpj->bpi", R, p) + t0)  # noqa: E731
    B, HW, nt = len(Ts), camera.height * camera.width, tiles.tile_dirs.shape[0]
    a, b = to_cam(prims.capsule_a_world_m[idx]), to_cam(prims.capsule_b_world_m[idx])
    ec = to_cam(prims.ellipsoid_center_world_m[idx])
    eR, es = f32(R @ prims.ellipsoid_Rs_world[idx]), f32(prims.ellipsoid_semi_axes_m[idx])
    eM = (eR / (es * es)[..., None, :]) @ eR.transpose(-1, -2)
    r = f32(prims.capsule_radius_m)
    buf = torch.full((B * HW + 1,), INF)
    cands = []
    for kind, n_prims in (("capsule", prims.num_capsules), ("ellipsoid", prims.num_ellipsoids)):
        fb, fp, ft = torch.nonzero(torch.ones(B, n_prims, nt, dtype=torch.bool), as_tuple=True)
        d = tiles.tile_rays.index_select(1, ft)
        if kind == "capsule":
            t_hit, geom = _capsule_t(d, a[fb, fp], b[fb, fp], r[fp]), (a[fb, fp], b[fb, fp])
        else:
            quad = tiles.tile_quad.index_select(1, ft)
            t_hit, geom = _ellipsoid_t(d, quad, ec[fb, fp], eM[fb, fp]), (ec[fb, fp], eM[fb, fp])
        pix = tiles.tile_pixels.index_select(0, ft)
        flat = torch.where(pix < HW, fb[:, None] * HW + pix, B * HW)
        buf.scatter_reduce_(0, flat.reshape(-1), t_hit.reshape(-1), reduce="amin")
        ids = prims.capsule_part_ids if kind == "capsule" else prims.ellipsoid_part_ids
        cands.append((kind, t_hit, flat, torch.as_tensor(ids, dtype=torch.uint8)[fp], geom))
    lab = torch.zeros(B * HW + 1, dtype=torch.uint8)
    nrm = torch.zeros(B * HW + 1, 3)
    for kind, t_hit, flat, ids, geom in cands:
        k, s = torch.nonzero((t_hit < INF) & (t_hit == buf[flat]), as_tuple=True)
        where = flat[k, s]
        lab[where] = ids[k]
        p = tiles.rays[where % HW] * t_hit[k, s][:, None]
        nrm[where] = _normals(kind, p, geom[0][k], geom[1][k])
    return buf[:-1].reshape(B, HW), lab[:-1].reshape(B, HW), nrm[:-1].reshape(B, HW, 3)


def test_renderer_matches_the_torch_closed_forms_bit_for_bit() -> None:
    prims, Ts, idx = scene()
    depth, labels, normals = reference_render(prims, Ts, idx, CAM)
    assert int(torch.isfinite(depth).sum()) > 5000  # the body is in view
    assert len(torch.unique(labels)) >= 10  # arms, hands, legs, feet, torso
    for chunk in (16, 3):
        out = render(prims, Ts, idx, chunk_frames=chunk)
        assert torch.equal(out.depth_m.reshape(len(Ts), -1), depth)
        assert torch.equal(out.labels.reshape(len(Ts), -1), labels)
        assert torch.equal(out.normals_cam.reshape(len(Ts), -1, 3), normals)


def test_occlusion_culling_drops_work_but_no_pixel(monkeypatch) -> None:
    prims, Ts, idx = scene()
    cast: list[int] = []
    real_cast = ray_cast._cast

    def counting(*args):
        cast.append(args[4].size)
        return real_cast(*args)

    monkeypatch.setattr(ray_cast, "_cast", counting)
    culled = render(prims, Ts, idx)
    rows_culled = sum(cast)
    cast.clear()
    monkeypatch.setattr(ray_cast, "_NEAR_MARGIN", (0.0, math.inf))  # `near` never exceeds `far`
    full = render(prims, Ts, idx)
    assert rows_culled < 0.9 * sum(cast)
    for name in ("depth_m", "labels", "normals_cam"):
        assert torch.equal(getattr(culled, name), getattr(full, name))


# ---- shading, compositing, augmentation, 8-bit rounding ---------------------------------


def reference_shade(render, appearance, rng, camera):
    mask, labels = render.mask.numpy(), render.labels.numpy()
    b, h, w = mask.shape
    light = sample_light_dirs(rng, b, ShadingConfig())
    cfg = ShadingConfig()
    ambient, intensity = rng.uniform(*cfg.ambient, size=b), rng.uniform(*cfg.intensity, size=b)
    light_rgb = 1.0 + rng.uniform(-cfg.tint, cfg.tint, size=(b, 3))
    out = np.zeros((b * h * w, 3), dtype=np.float32)
    fg = np.flatnonzero(mask)
    material_fg = np.asarray(appearance.part_material_ids())[labels.reshape(-1)[fg]]
    depth = render.depth_m.numpy().reshape(-1)[fg].astype(np.float32)
    pts = _camera_rays(camera)[fg % (h * w)] * depth[:, None]
    albedo = np.empty((fg.size, 3), dtype=np.float32)
    albedo[:] = appearance.skin.rgb
    for slot, m in enumerate(appearance.materials):
        sel = np.flatnonzero(material_fg == slot)
        rgb = np.asarray(m.rgb, dtype=np.float32)
        if m.pattern == "solid":
            albedo[sel] = rgb
            continue
        phases = pts[sel] @ m.wave_matrix().T.astype(np.float32) + np.float32(m.phase)
        waves = np.sin(np.float32(2.0 * math.pi) * phases)
        if m.pattern == "stripes":
            wgt = waves[:, 0] * np.float32(4.0)
        elif m.pattern == "checks":
            wgt = waves[:, 0] * waves[:, 1] * np.float32(8.0)
        else:
            wgt = waves.sum(axis=1) * np.float32(1.0 / 1.5)
        t = np.clip(0.5 + 0.5 * wgt, 0.0, 1.0)
        albedo[sel] = rgb + t[:, None] * (np.asarray(m.alt_rgb, dtype=np.float32) - rgb)
    frame = fg // (h * w)
    n_fg = render.normals_cam.numpy().reshape(-1, 3)[fg]
    ndotl = np.maximum(np.einsum("ij,ij->i", n_fg, light.astype(np.float32)[frame]), 0.0)
    amb = ambient.astype(np.float32)[frame]
    diffuse = (1.0 - amb) * intensity.astype(np.float32)[frame]
    radiance = (amb + diffuse * ndotl)[:, None] * light_rgb.astype(np.float32)[frame]
    out[fg] = np.clip(albedo * radiance, 0.0, 1.0)
    return out.reshape(b, h, w, 3)


def test_shading_matches_the_n_by_3_formulas() -> None:
    out = render(*scene())
    patterns = set()
    for seed in range(12):
        app = sample_appearance(np.random.default_rng(seed))
        patterns |= {m.pattern for m in app.materials}
        got = shade(out, app, np.random.default_rng(seed), camera=CAM).numpy()
        want = reference_shade(out, app, np.random.default_rng(seed), CAM)
        assert got.tobytes() == want.tobytes()
    assert {"solid", "stripes", "checks", "noise"} <= patterns


def reference_augment(x, rng, c=AugmentConfig()):
    b, h, w = x.shape[:3]
    blurred = rng.uniform(size=b) < c.blur_prob
    sigma = np.where(blurred, rng.uniform(*c.blur_sigma_px, size=b), 0.0)
    vig, gain = rng.uniform(*c.vignetting, size=b), 2.0 ** rng.uniform(*c.exposure_stops, size=b)
    wb = 1.0 + rng.uniform(-c.white_balance, c.white_balance, size=(b, 3))
    contrast, saturation = rng.uniform(*c.contrast, size=b), rng.uniform(*c.saturation, size=b)
    read, shot = rng.uniform(*c.read_noise_std, size=b), rng.uniform(*c.shot_noise, size=b)
    gamma = rng.uniform(*c.gamma, size=b)
    n_noise = h * w * 3
    n_field = max(1 << 20, 4 * n_noise)
    offsets = rng.integers(0, n_field - n_noise + 1, size=b)
    out = np.empty_like(x)
    for i in range(b):
        img = np.clip(x[i], 0.0, 1.0, dtype=np.float32)
        black = cv2.transform(img, np.ones((1, 3), np.float32)) == 0
        if sigma[i] > 0:
            img = cv2.GaussianBlur(img, (0, 0), float(sigma[i]), borderType=cv2.BORDER_REPLICATE)
        img = cv2.scaleAdd(cv2.multiply(img, _rho2(h, w)), -float(vig[i]), img)
        mean = np.array(cv2.sumElems(img)[:3]) / max(black.size - int(black.sum()), 1)
        img = cv2.transform(img, _colour_matrix(gain[i] * wb[i], contrast[i], saturation[i], mean))
        np.clip(img, 0.0, 1.0, out=img)
        field = _noise_field(n_field)[offsets[i] : offsets[i] + n_noise].reshape(h, w, 3)
        var = cv2.addWeighted(img, float(shot[i] ** 2), img, 0.0, float(read[i] ** 2))
        img = cv2.add(img, cv2.multiply(cv2.sqrt(var), field))
        np.clip(img, np.float32(2.0 ** (-20.0 / gamma[i])), 1.0, out=img)  # x^γ >= 2^-20
        cv2.pow(img, float(gamma[i]), dst=out[i])
        out[i][black] = 0.0
    return out


def test_compositing_augmentation_and_jpeg_match_the_plain_formulas() -> None:
    prims, Ts, idx = scene()
    out = render(prims, Ts, idx)
    app = sample_appearance(np.random.default_rng(1))
    fg = shade(out, app, np.random.default_rng(2), camera=CAM)
    bgs = np.random.default_rng(3).uniform(size=(len(Ts), 64, 64, 3)).astype(np.float32)
    comp = composite(fg.numpy(), out.mask.numpy(), bgs, camera=CAM)
    want = bgs.copy().reshape(-1, 3)
    on = np.flatnonzero(out.mask.numpy())
    want[on] = fg.numpy().reshape(-1, 3)[on]
    want.reshape(len(Ts), -1, 3)[:, outside_pixels(CAM)] = 0.0
    assert comp.tobytes() == want.tobytes()

    comp[:, 30:34] = 0.0  # black inside the circle stays black too
    got = np.asarray(photometric_augment(comp, np.random.default_rng(4)))
    ref = reference_augment(comp, np.random.default_rng(4))
    assert got.tobytes() == ref.tobytes()

    # Out of range, and exactly half-way between two 8-bit levels (rounded half to even).
    edge = [[-0.2, 0.5, 1.3], [254.5 / 255, 0.5 / 255, 1.5 / 255], [1.0, 0.0, 0.25], [0.1] * 3]
    ref[0, 32, 30:34] = np.asarray(edge, np.float32)
    circle = np.asarray(CAM.valid_mask())
    u8 = np.repeat(circle[..., None], 3, axis=-1).astype(np.uint8) * np.uint8(255)
    rgb8 = np.rint(np.clip(ref, 0.0, 1.0) * 255.0).astype(np.uint8) * circle[None, :, :, None]
    assert jpeg_frames(ref, u8, 90) == [storage.encode_jpeg(im, 90) for im in rgb8]


# ---- native thread pools ----------------------------------------------------------------


def test_single_threaded_pools_give_the_same_products_and_are_restored() -> None:
    before = (torch.get_num_threads(), cv2.getNumThreads(), _blas_threads(None))
    x = np.random.default_rng(0).normal(size=(200_000, 3)).astype(np.float32)
    W = np.random.default_rng(1).normal(size=(3, 3)).astype(np.float32)
    _blas_threads(2)
    many = x @ W.T
    with single_threaded():
        assert (torch.get_num_threads(), cv2.getNumThreads()) == (1, 1)
        assert _blas_threads(None) in (1, None)
        one = x @ W.T
    _blas_threads(before[2])
    assert (torch.get_num_threads(), cv2.getNumThreads(), _blas_threads(None)) == before
    assert one.tobytes() == many.tobytes()


def test_sphere_cull_keeps_every_tile_a_ray_of_which_hits_the_sphere() -> None:
    """``render._cull`` (one matrix product per chunk) against the exact ray-sphere test of
    every ray of every tile: conservative (no hit tile dropped), not trivial (most miss tiles
    dropped), a camera inside a sphere keeps every tile, and ``pieces`` is the any() of runs."""
    from egopose.synthesis.render import _cull

    tiles = _ray_tiles(CAM, "cpu", 8)
    rng = np.random.default_rng(3)
    centres = rng.normal(size=(2, 40, 3)) * 0.4 + np.array([0.0, 0.0, 0.3])
    radii = rng.uniform(0.02, 0.15, size=(2, 40))
    centres[0, 0], radii[0, 0] = (0.01, 0.0, 0.02), 0.05  # the camera is inside this one
    c32, r32 = torch.tensor(centres, dtype=torch.float32), torch.tensor(radii, dtype=torch.float32)
    kept = _cull(c32, r32, tiles).numpy()  # (2, 40, T)
    rays = tiles.cast.rays.transpose(1, 2, 0).astype(np.float64)  # (T, S2, 3)
    real = tiles.cast.real
    along = np.einsum("tsi,bqi->bqts", rays, centres)  # distance along each ray to the foot
    miss2 = (centres**2).sum(-1)[..., None, None] - along**2
    hits = ((along > 0) & (miss2 <= radii[..., None, None] ** 2) & real).any(axis=-1)
    hits |= (np.linalg.norm(centres, axis=-1) <= radii)[..., None]
    assert kept[0, 0].all() and hits[0, 0].all()
    assert not (hits & ~kept).any()
    assert hits.sum() > 150
    assert (kept & ~hits).sum() < 0.5 * (~hits).sum()
    runs = _cull(c32, r32, tiles, pieces=4).numpy()
    np.testing.assert_array_equal(runs, kept.reshape(2, 10, 4, -1).any(axis=2))


def test_ellipsoid_cull_keeps_every_tile_a_ray_of_which_enters_the_ellipsoid() -> None:
    """``render._cull_ellipsoids`` (two matrix products per chunk) against the exact ray-quadric
    test of every ray of every tile, for random ellipsoids in front of and beside the camera."""
    from egopose.geometry.transforms import axis_angle_matrix
    from egopose.synthesis.render import _cull_ellipsoids, _ellipsoid_metric

    tiles = _ray_tiles(CAM, "cpu", 8)
    rng = np.random.default_rng(5)
    centres = rng.normal(size=(2, 30, 3)) * 0.35 + np.array([0.0, 0.1, 0.25])
    semi = rng.uniform(0.02, 0.12, size=(2, 30, 3))
    axes = rng.normal(size=(2, 30, 3))
    R = axis_angle_matrix(axes)
    M = _ellipsoid_metric(torch.tensor(R), torch.tensor(semi)).numpy()
    outside = np.einsum("bei,beij,bej->be", centres, M, centres) > 1.0
    kept = _cull_ellipsoids(
        torch.tensor(centres, dtype=torch.float32), torch.tensor(M, dtype=torch.float32), tiles
    ).numpy()
    rays = tiles.cast.rays.transpose(1, 2, 0).astype(np.float64)  # (T, S2, 3)
    dMc = np.einsum("tsi,beij,bej->bets", rays, M, centres)
    dMd = np.einsum("tsi,beij,tsj->bets", rays, M, rays)
    cMc1 = np.einsum("bei,beij,bej->be", centres, M, centres)[..., None, None] - 1.0
    enters = (dMc > 0) & (dMc**2 - dMd * cMc1 >= 0) & tiles.cast.real
    hits = enters.any(axis=-1) & outside[..., None]
    assert not (hits & ~kept).any()
    assert hits.sum() > 100
    assert (kept & ~hits).sum() < 0.5 * (~hits).sum()
