"""The per-pixel pass of the self-view renderer: closed-form hits of the culled (primitive, tile)
pairs, the nearest hit per pixel, and which primitive it belongs to.

Design. :mod:`egopose.synthesis.render` culls, per frame, which primitives may cover which
``tile × tile`` tiles of rays; this module casts those rays (numpy, float32) and resolves the
depth. The work is arranged for the CPU's caches: the rows (one pair, ``S2`` rays) are cast in
blocks of :data:`_BLOCK_ROWS`, every block's temporaries fit in the L2 cache, and a tile's
rows are grouped so that its depth is a segmented minimum (``np.minimum.reduceat``), not a
scatter.

*Occlusion culling.* A pair whose primitive is farther from the camera than everything already
found in the tile cannot show there: every pixel of a tile (frame ``b``, tile ``t``) has a depth
at most the tile's largest one, ``far[b, t]`` (``inf`` while any pixel is uncovered), and a ray
meets a primitive no nearer than the primitive's distance from the camera, ``near`` (a capsule:
the distance to its segment less its radius; an ellipsoid: its centre's distance less its
largest semi-axis). The rows of a tile are cast nearest primitive first, over
:data:`_RANK_PASSES` passes (the nearest row of every tile, then the next, ...) and then all the
rest, and a row whose ``near`` (less a safety margin far above the float32 round-off of a hit,
:data:`_NEAR_MARGIN`) exceeds ``far`` is dropped. A dropped row's hits are all strictly farther
than the final depth of their pixels, so it can neither be the nearest nor tie with it: the
depth, the labels and the normals are exactly those of casting every row. Seen from the head,
the chest hides most of the limbs behind it, so this drops most of the work.

*Ties.* The primitive that wins a pixel is the one whose hit equals the pixel's depth; among
exact ties the last in the order capsules (by index), then ellipsoids (by index) wins (its
``key``: the capsule's index, or ``C`` + the ellipsoid's index, is the largest).

*Numerics.* Every ray's hit is the same sequence of float32 operations as the closed forms of
:mod:`egopose.synthesis.render` documents (the per-primitive terms are computed there, in
torch, once per frame and primitive), so the result does not depend on the blocks, the passes
or which rows were dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from egopose.synthesis.pixel_rows import put_rows

__all__ = ["CapsuleTerms", "EllipsoidTerms", "RayTilesNP", "cast_chunk", "winner_normals"]

_BLOCK_ROWS = 512
"""Rows cast together: 512 rows × 64 rays × 4 bytes = 128 KiB per temporary."""

_RANK_PASSES = 3
"""Passes that cast the nearest, the second nearest, ... row of every tile before the rest."""

_NEAR_MARGIN = (1e-2, 1e-3)
"""``near`` is lowered by this relative and absolute (m) margin before it is compared: a
float32 hit is good to ~3e-4 relative even at grazing incidence."""

_INF = np.float32(np.inf)


@dataclass(frozen=True)
class RayTilesNP:
    """A camera's tiled rays as numpy views (see ``render._RayTiles``)."""

    rays: np.ndarray  # (3, T, S2) float32 rays of each tile's slots
    quad: np.ndarray  # (6, T, S2) float32 dx², dy², dz², 2dxdy, 2dxdz, 2dydz
    real: np.ndarray  # (T, S2) bool: the slot is a pixel (not padding)


@dataclass(frozen=True)
class CapsuleTerms:
    """Per (frame, capsule) terms of the ray-capsule closed form, ``(nb·C,)`` float32 each,
    and ``near`` (float64, m): no ray meets the capsule nearer than this."""

    a: np.ndarray  # (3, nb·C) first end, camera frame
    ba: np.ndarray  # (3, nb·C) b - a
    baba: np.ndarray
    neg_baba: np.ndarray
    baoa: np.ndarray
    qc: np.ndarray  # cylinder's c: baba·aa - baoa² - rr·baba
    cc_a: np.ndarray  # aa - rr
    cc_b: np.ndarray  # bb - rr
    near: np.ndarray
    per_frame: int  # C


@dataclass(frozen=True)
class EllipsoidTerms:
    """Per (frame, ellipsoid) terms, ``(nb·E,)`` float32 each, and ``near`` (float64, m)."""

    m6: np.ndarray  # (6, nb·E) M00, M11, M22, M01, M02, M12
    m9: np.ndarray  # (3, 3, nb·E) M (as computed, not exactly symmetric)
    c: np.ndarray  # (3, nb·E) centres, camera frame
    mc: np.ndarray  # (3, nb·E) M c
    qc: np.ndarray  # cᵀ M c - 1
    near: np.ndarray
    per_frame: int  # E


def _inf_where_not(t: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """``t`` where ``keep``, else ``inf`` (in place; ``t`` may be NaN where not ``keep``).

    Branch-free: a masked copy (``np.copyto(where=)``, ``np.where``) of a random mask costs
    5-7 ns per element here, against ~1 ns for ``fmax(t, ±inf)``.
    """
    penalty = keep.astype(np.float32)
    np.subtract(np.float32(0.5), penalty, out=penalty)
    penalty *= _INF  # +inf where not kept, -inf where kept
    return np.fmax(t, penalty, out=t)


def _front_root(qb: np.ndarray, qc: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Entry distance of ``a t² + 2 qb t + qc = 0`` (``h = qb² - a qc``), ``inf`` on a miss:
    ``qc / (sqrt(h) - qb)``, a hit exactly when ``h ≥ 0``, ``qb < 0`` and ``qc > 0``. ``h`` is
    overwritten with the result.

    The square root is torch's (MKL's vsSqrt: not always the correctly rounded one that numpy
    computes, and the renderer has always used it). It is slow on zeros and negative numbers,
    so it takes ``|h|``: the same where the ray hits, and a miss's result is replaced anyway.
    """
    hit = h >= 0
    hit &= qb < 0
    hit &= qc > 0
    np.abs(h, out=h)
    root = torch.from_numpy(h)
    torch.sqrt(root, out=root)
    h -= qb
    np.divide(qc, h, out=h)
    return _inf_where_not(h, hit)


def _dot3(x: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``x0·d0 + x1·d1 + x2·d2``, left to right (``x`` ``(3, K, 1)``, ``d`` ``(3, K, S)``)."""
    out = x[0] * d[0]
    out += x[1] * d[1]
    out += x[2] * d[2]
    return out


def _capsule_hits(d: np.ndarray, c: CapsuleTerms, i: np.ndarray) -> np.ndarray:
    """``(K, S)`` entry distances of the rays ``d (3, K, S)`` into the capsules ``i`` (the
    nearest of the finite cylinder's side and the two end spheres; ``inf`` on a miss)."""
    ad = _dot3(c.a[:, i, None], d)
    bard = _dot3(c.ba[:, i, None], d)
    baba, baoa, qc = c.baba[i, None], c.baoa[i, None], c.qc[i, None]
    # Infinite cylinder around a + s·ba: qa t² + 2 qb t + qc = 0.
    qa = np.multiply(bard, bard)
    np.subtract(baba, qa, out=qa)
    qb = c.neg_baba[i, None] * ad
    tmp = baoa * bard
    qb -= tmp
    h = np.multiply(qb, qb)
    np.multiply(qa, qc, out=qa)
    h -= qa
    t = _front_root(qb, qc, h)
    y = np.multiply(t, bard, out=tmp)
    y += baoa
    inside = y > 0
    inside &= y < baba
    _inf_where_not(t, inside)
    # End spheres: |t d - centre|² = r², half-b = -(centre · d).
    bard += ad
    for bh, cc in (
        (np.negative(ad, out=ad), c.cc_a[i, None]),
        (np.negative(bard, out=bard), c.cc_b[i, None]),
    ):
        h = np.multiply(bh, bh, out=qb)
        h -= cc
        np.minimum(t, _front_root(bh, cc, h), out=t)
    return t


def _ellipsoid_hits(
    d: np.ndarray, quad: np.ndarray, e: EllipsoidTerms, i: np.ndarray
) -> np.ndarray:
    """``(K, S)`` entry distances of the rays ``d (3, K, S)`` (their products ``quad (6, K, S)``)
    into the ellipsoids ``i``; ``inf`` on a miss."""
    m6 = e.m6[:, i, None]
    qa = m6[0] * quad[0]
    qa += np.float32(0.0)  # the sum starts at 0, as Python's sum() does
    tmp = np.empty_like(qa)
    for k in range(1, 6):
        qa += np.multiply(m6[k], quad[k], out=tmp)
    qb = _dot3(e.mc[:, i, None], d)
    np.negative(qb, out=qb)
    qc = e.qc[i, None]
    h = np.multiply(qb, qb)
    np.multiply(qa, qc, out=qa)
    h -= qa
    return _front_root(qb, qc, h)


def _cast(
    tiles: RayTilesNP,
    caps: CapsuleTerms,
    ells: EllipsoidTerms,
    capsule: bool,
    prim: np.ndarray,
    tile: np.ndarray,
) -> np.ndarray:
    """``(K, S2)`` hit distances of rows of one kind (``prim``: the flat (frame, primitive)
    index; ``tile``: the tile), in blocks that fit the caches."""
    out = np.empty((prim.size, tiles.rays.shape[2]), np.float32)
    for start in range(0, prim.size, _BLOCK_ROWS):
        sl = slice(start, start + _BLOCK_ROWS)
        d = np.take(tiles.rays, tile[sl], axis=1)
        if capsule:
            out[sl] = _capsule_hits(d, caps, prim[sl])
        else:
            out[sl] = _ellipsoid_hits(d, np.take(tiles.quad, tile[sl], axis=1), ells, prim[sl])
    return out


def _group_starts(groups: np.ndarray) -> np.ndarray:
    """Start of every run of equal values in the sorted ``groups``."""
    if groups.size == 0:
        return np.zeros(0, np.intp)
    return np.flatnonzero(np.concatenate([[True], groups[1:] != groups[:-1]]))


def _group_reduce(
    ufunc: np.ufunc, groups: np.ndarray, values: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(distinct groups, ufunc.reduce of the rows of each)`` for rows sorted by group."""
    starts = _group_starts(groups)
    if starts.size == groups.size:
        return groups, values
    return groups[starts], ufunc.reduceat(values, starts, axis=0)


def cast_chunk(
    tiles: RayTilesNP,
    caps: CapsuleTerms,
    ells: EllipsoidTerms,
    hit_caps: np.ndarray,
    hit_ells: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Cast a chunk of frames: the depth and the winning primitive of every tile slot.

    Args:
        tiles: the camera's tiled rays (``T`` tiles of ``S2`` slots).
        caps, ells: the per (frame, primitive) terms of the chunk's ``nb`` frames.
        hit_caps: ``(nb, C, T)`` bool, the culled pairs that may hit (``render._cull``).
        hit_ells: ``(nb, E, T)`` bool.

    Returns:
        ``depth (nb·T, S2)`` float32 (``inf`` where no primitive is hit, and on padding slots)
        and ``key (nb·T, S2)`` int32, the winner's key (capsule ``i``: ``i``; ellipsoid ``j``:
        ``C + j``; ``-1`` where none).
    """
    nb, C, T = hit_caps.shape
    E = hit_ells.shape[1]
    if (C, E) != (caps.per_frame, ells.per_frame):
        raise ValueError(
            f"culled {C} capsules and {E} ellipsoids, the terms hold {caps.per_frame} and "
            f"{ells.per_frame}"
        )
    S2 = tiles.rays.shape[2]
    cb, cp, ct = np.nonzero(hit_caps)
    eb, ep, et = np.nonzero(hit_ells)
    is_cap = np.concatenate([np.ones(cb.size, bool), np.zeros(eb.size, bool)])
    prim = np.concatenate([cb * C + cp, eb * E + ep])
    tile = np.concatenate([ct, et])
    group = np.concatenate([cb * T + ct, eb * T + et])
    key = np.concatenate([cp, C + ep]).astype(np.int32)
    rel, absolute = _NEAR_MARGIN
    near = np.concatenate([caps.near[prim[: cb.size]], ells.near[prim[cb.size :]]])
    near = near * (1.0 - rel) - absolute
    # Rows by tile, nearest primitive first; rank = place among the tile's rows.
    order = np.lexsort((near, group))
    is_cap, prim, tile, group = is_cap[order], prim[order], tile[order], group[order]
    key, near = key[order], near[order]
    starts = _group_starts(group)
    rank = np.arange(group.size) - np.repeat(starts, np.diff(np.append(starts, group.size)))

    depth = np.full((nb * T, S2), _INF, np.float32)
    far = np.full(nb * T, np.inf)
    cast: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    todo = np.ones(group.size, bool)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for r in range(_RANK_PASSES + 1):
            todo &= near <= far[group]
            if r < _RANK_PASSES:
                rows = np.flatnonzero(todo & (rank == r))
            else:
                rows = np.flatnonzero(todo)
            if rows.size == 0:
                continue
            todo[rows] = False
            touched = []
            for capsule in (True, False):
                sub = rows[is_cap[rows] == capsule]
                if sub.size == 0:
                    continue
                hits = _cast(tiles, caps, ells, capsule, prim[sub], tile[sub])
                g = group[sub]
                ug, mins = _group_reduce(np.minimum, g, hits)
                depth[ug] = np.minimum(depth[ug], mins)
                touched.append(ug)
                cast.append((g, key[sub], hits))
            ug = np.unique(np.concatenate(touched))
            far[ug] = np.where(tiles.real[ug % T], depth[ug], -np.inf).max(axis=1)
        winner = np.full((nb * T, S2), -1, np.int32)
        for g, k, hits in cast:
            won = hits == depth[g]
            won &= hits < _INF
            keyed = won.astype(np.int32)
            keyed *= (k + 1)[:, None]
            keyed -= 1  # the key where won, else -1
            ug, best = _group_reduce(np.maximum, g, keyed)
            winner[ug] = np.maximum(winner[ug], best)
    # Padding slots (the optical axis, cast only to fill the tiles) are nobody's pixels.
    padding = ~tiles.real
    depth.reshape(nb, T, S2)[:, padding] = _INF
    winner.reshape(nb, T, S2)[:, padding] = -1
    return depth, winner


def _normalise(n: np.ndarray) -> np.ndarray:
    """``(3, K)`` vectors over their length, as ``(K, 3)`` rows (torch's norm, clamped at
    1e-12: its float32 sum of squares is fused multiply-adds, not numpy's)."""
    rows = np.ascontiguousarray(n.T)
    length = torch.from_numpy(rows).norm(dim=-1, keepdim=True).clamp_min(1e-12).numpy()
    rows /= length
    return rows


def winner_normals(
    out: np.ndarray,
    slot: np.ndarray,
    pixel: np.ndarray,
    tiles: RayTilesNP,
    depth: np.ndarray,
    key: np.ndarray,
    caps: CapsuleTerms,
    ells: EllipsoidTerms,
) -> None:
    """Write the unit outward normals of the winning primitives into ``out``.

    Args:
        out: ``(nb·H·W, 3)`` float32, the chunk's normals; rows ``pixel`` are written.
        slot: flat ``(frame, tile, slot)`` indices of the won slots (``depth``, ``key``).
        pixel: their flat ``(frame, pixel)`` indices.
        tiles, depth, key: the rays and :func:`cast_chunk`'s results.
        caps, ells: the chunk's terms.

    A capsule's normal points away from its segment, an ellipsoid's is ``M (p - c)``, at the
    hit ``p = ray · depth``; the float32 operations are those of the torch originals
    (``sum(-1)`` left to right from 0, torch's small batched matmul, torch's norm).
    """
    C, E = caps.per_frame, ells.per_frame
    TS = tiles.rays.shape[1] * tiles.rays.shape[2]
    won_key = np.take(key, slot)
    frame = slot // TS
    p_all = np.take(tiles.rays.reshape(3, -1), slot - frame * TS, axis=1)
    p_all *= np.take(depth, slot)
    for capsule in (True, False):
        sel = np.flatnonzero(won_key < C) if capsule else np.flatnonzero(won_key >= C)
        if sel.size == 0:
            continue
        p = np.take(p_all, sel, axis=1) if sel.size < slot.size else p_all
        i = np.take(frame, sel) * (C if capsule else E) + np.take(won_key, sel)
        if capsule:
            pa = p
            pa -= np.take(caps.a, i, axis=1)
            ba = np.take(caps.ba, i, axis=1)
            dot = np.float32(0.0) + pa[0] * ba[0]  # as torch's sum: 0 + Σ, in order
            dot += pa[1] * ba[1]
            dot += pa[2] * ba[2]
            dot /= np.maximum(np.take(caps.baba, i), np.float32(1e-12))
            np.clip(dot, 0.0, 1.0, out=dot)
            ba *= dot
            pa -= ba
            n = pa
        else:
            i -= C
            pc = p
            pc -= np.take(ells.c, i, axis=1)
            m = np.take(ells.m9, i, axis=2)
            n = np.empty_like(pc)
            for row in range(3):
                acc = np.float32(0.0) + m[row, 0] * pc[0]  # as torch's small bmm: 0 + Σ
                acc += m[row, 1] * pc[1]
                acc += m[row, 2] * pc[2]
                n[row] = acc
        put_rows(out, np.take(pixel, sel), _normalise(n))
