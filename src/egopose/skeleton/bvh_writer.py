"""BVH writing: a :class:`~egopose.skeleton.types.Motion` back to a BVH file.

Design: the root is written with 6 channels, other joints with 3 rotation channels (6 when their
translation varies, e.g. Bandai's Hips), ``*_End`` leaves as End Sites, in our axes (+y up); the
target is replaced atomically. :func:`~egopose.skeleton.bvh_reader.load_bvh` reads it back.
"""

from __future__ import annotations

import io
import math
import os
import re
import warnings

import numpy as np
from scipy.spatial.transform import Rotation

from egopose.atomic import atomic_open
from egopose.skeleton.types import Motion

__all__ = ["write_bvh"]


def _check_name(name: str) -> None:
    if not name or any(c in name for c in "{}") or name != " ".join(name.split()):
        raise ValueError(f"joint name {name!r} cannot be written to BVH")


def write_bvh(
    motion: Motion,
    path: str | os.PathLike[str],
    *,
    euler_order: str = "ZYX",
    units_per_m: float = 100.0,
) -> None:
    """Write ``motion`` as a BVH file, replacing ``path`` atomically.

    The root gets 6 channels (``Xposition Yposition Zposition`` + the rotations in
    ``euler_order``), other joints 3 rotation channels, plus position channels when their
    translation varies over frames or differs from their offset. Leaves named ``<parent>_End``
    whose translation is their offset become End Sites (read back under the same name); other
    leaves (Mixamo's ``HeadTop_End``) stay named leaf JOINTs. Joints are written
    depth first, which is the order a reader sees. Axes are ours (+y up).

    Args:
        motion: the motion to write.
        path: the target file; a temporary file in the same folder is renamed onto it.
        euler_order: the rotation channel order, a permutation of ``"XYZ"`` (intrinsic, as read).
        units_per_m: file units per metre (100 writes centimetres).
    """
    order = euler_order.upper()
    if sorted(order) != ["X", "Y", "Z"]:
        raise ValueError(f"euler_order must be a permutation of 'XYZ', got {euler_order!r}")
    if not (math.isfinite(units_per_m) and units_per_m > 0):
        raise ValueError(f"units_per_m must be positive and finite, got {units_per_m}")
    skel = motion.skeleton
    J, N = skel.num_joints, motion.num_frames
    for name in skel.names:
        _check_name(name)
    children: list[list[int]] = [[] for _ in range(J)]
    for j, p in enumerate(skel.parents):
        if p >= 0:
            children[p].append(j)
    T = motion.local_translations_m
    fixed = np.all(np.abs(T - skel.offsets_m[None]) <= 1e-12, axis=(0, 2))
    end_site = [
        j > 0
        and not children[j]
        and re.fullmatch(re.escape(skel.names[skel.parents[j]]) + r"_End(_\d+)?", skel.names[j])
        is not None
        and bool(fixed[j])
        for j in range(J)
    ]
    # Other leaves (e.g. Mixamo's HeadTop_End) stay JOINTs, since BVH cannot name an End Site.
    rot_names = tuple(f"{a}rotation" for a in order)
    pos_names = ("Xposition", "Yposition", "Zposition")

    out = ["HIERARCHY"]
    columns: list[tuple[int, bool]] = []  # (joint, has position channels) in file order
    stack: list[tuple[int, int, bool]] = [(0, 0, False)]  # (joint, depth, closing)
    while stack:
        j, depth, closing = stack.pop()
        ind = "\t" * depth
        if closing:
            out.append(f"{ind}}}")
            continue
        off = " ".join(f"{v:.10g}" for v in skel.offsets_m[j] * units_per_m)
        if end_site[j]:
            out += [f"{ind}End Site", f"{ind}{{", f"{ind}\tOFFSET {off}", f"{ind}}}"]
            continue
        has_pos = j == 0 or not bool(fixed[j])
        chans = (pos_names if has_pos else ()) + rot_names
        out += [
            f"{ind}{'ROOT' if j == 0 else 'JOINT'} {skel.names[j]}",
            f"{ind}{{",
            f"{ind}\tOFFSET {off}",
            f"{ind}\tCHANNELS {len(chans)} {' '.join(chans)}",
        ]
        columns.append((j, has_pos))
        stack.append((j, depth, True))
        stack.extend((c, depth + 1, False) for c in reversed(children[j]))

    joints = [j for j, _ in columns]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # gimbal lock: the matrix is still exact
        eul = Rotation.from_matrix(motion.local_rotations[:, joints].reshape(-1, 3, 3)).as_euler(
            order, degrees=True
        )
    eul = eul.reshape(N, len(joints), 3)
    blocks = []
    for k, (j, has_pos) in enumerate(columns):
        if has_pos:
            blocks.append(T[:, j] * units_per_m)
        blocks.append(eul[:, k])
    data = np.concatenate(blocks, axis=1)
    buf = io.StringIO()
    np.savetxt(buf, data, fmt="%.10g", delimiter=" ")
    out += ["MOTION", f"Frames: {N}", f"Frame Time: {1.0 / motion.fps:.12g}"]
    text = "\n".join(out) + "\n" + buf.getvalue()

    with atomic_open(path, "w") as fh:
        fh.write(text)
