"""Which keypoints and hand centres a rendered self-view shows: projection and depth test.

Design. A point is *in the field of view* when the fisheye projects it validly, and *visible*
when, in addition, the rendered depth at its pixel does not put a surface in front of it
(:func:`keypoint_visibility`). Joint centres lie inside the limbs, so the skin of a point's own
body parts (:data:`KEYPOINT_PARTS`, :data:`HAND_PARTS`) always lies a limb's radius in front of
it; that surface is allowed a larger slack than any other. :func:`hand_centres_world` puts each
hand centre midway between the wrist and the rig's hand-end joint, else half a hand length
(:data:`HAND_LENGTH_RATIO`) beyond the wrist along the forearm. Depths are distances along the
ray, as the renderer writes them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from egopose.camera import FisheyeCamera
from egopose.skeleton.keypoints import KEYPOINTS
from egopose.skeleton.types import BodyPoses

__all__ = [
    "HAND_LENGTH_RATIO",
    "HAND_PARTS",
    "KEYPOINT_PARTS",
    "hand_centres_world",
    "keypoint_visibility",
    "part_table",
]

HAND_LENGTH_RATIO = 0.108
"""Hand length (wrist crease to the tip of the middle finger), fraction of stature (Drillis &
Contini 1966, via Winter 2009). The hand centre is half of it beyond the wrist when the rig has
no hand-end joint."""

KEYPOINT_PARTS: dict[str, tuple[str, ...]] = {
    "head": ("head", "neck"),
    "neck": ("neck", "head", "torso"),
    "spine": ("torso", "pelvis"),
    **{
        f"{s}_{name}": tuple(f"{s}_{p}" if p not in ("torso", "pelvis") else p for p in parts)
        for s in ("left", "right")
        for name, parts in (
            ("shoulder", ("torso", "upper_arm")),
            ("elbow", ("upper_arm", "forearm")),
            ("wrist", ("forearm", "hand")),
            ("hip", ("pelvis", "thigh")),
            ("knee", ("thigh", "shin")),
            ("ankle", ("shin", "foot")),
            ("toe", ("foot",)),
        )
    },
}
"""The body parts whose surface covers each keypoint (a joint centre lies inside them)."""

HAND_PARTS: tuple[tuple[str, ...], tuple[str, ...]] = (("left_hand",), ("right_hand",))


def part_table(part_names: Sequence[str], parts: Sequence[Sequence[str]]) -> np.ndarray:
    """``(K, L)`` bool: entry ``[k, l]`` says label ``l`` is one of point ``k``'s own parts."""
    table = np.zeros((len(parts), len(part_names)), dtype=bool)
    for k, names in enumerate(parts):
        for name in names:
            if name in part_names:
                table[k, part_names.index(name)] = True
    return table


def keypoint_visibility(
    p_cam: np.ndarray,
    camera: FisheyeCamera,
    depth_m: np.ndarray,
    labels: np.ndarray,
    own_parts: np.ndarray,
    *,
    occlusion_tolerance_m: float = 0.04,
    own_part_depth_m: float = 0.20,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project points and test them against a rendered depth map.

    A point is *in the field of view* when :meth:`FisheyeCamera.project` says it is valid, and
    *visible* when, in addition, the rendered surface at its pixel (nearest pixel centre) is not
    nearer than the point by more than ``occlusion_tolerance_m`` — or is a surface of one of the
    point's own parts at most ``own_part_depth_m`` nearer (a joint centre lies inside its limb,
    so that limb's own skin always hides it by the limb's radius). Depths are distances along
    the ray, as the renderer's ``depth_m``.

    Args:
        p_cam: ``(B, K, 3)`` points in the camera frame.
        camera: the camera.
        depth_m: ``(B, H, W)`` rendered depth along the ray (inf on background).
        labels: ``(B, H, W)`` part labels.
        own_parts: ``(K, L)`` bool table of each point's own labels.
        occlusion_tolerance_m: slack for a foreign surface in front of the point.
        own_part_depth_m: slack for the point's own parts.

    Returns:
        ``uv (B, K, 2)`` float64, ``in_fov (B, K)`` and ``visible (B, K)`` bool.
    """
    p_cam = np.asarray(p_cam, dtype=np.float64)
    B, K, _ = p_cam.shape
    uv, in_fov = camera.project(p_cam)
    uv = np.asarray(uv, dtype=np.float64)
    in_fov = np.asarray(in_fov, dtype=bool)
    H, W = depth_m.shape[1:]
    safe = np.where(np.isfinite(uv), uv, 0.0)
    col = np.clip(np.rint(safe[..., 0]).astype(np.int64), 0, W - 1)
    row = np.clip(np.rint(safe[..., 1]).astype(np.int64), 0, H - 1)
    b = np.broadcast_to(np.arange(B)[:, None], (B, K))
    # Gather the K pixels first, then widen (not the whole map).
    surface_m = np.asarray(depth_m)[b, row, col].astype(np.float64)
    label = np.asarray(labels)[b, row, col].astype(np.int64)
    dist_m = np.linalg.norm(p_cam, axis=-1)
    own = np.asarray(own_parts, dtype=bool)[np.arange(K)[None, :], label]
    unoccluded = surface_m >= dist_m - occlusion_tolerance_m
    own_surface = own & (surface_m >= dist_m - own_part_depth_m)
    visible = in_fov & (unoccluded | own_surface)
    return uv, in_fov, visible


def hand_centres_world(body: BodyPoses) -> np.ndarray:
    """``(N, 2, 3)`` left and right hand centres in the world.

    The midpoint of the wrist and the rig's hand-end joint (a fingertip) when the body carries
    it, else ``HAND_LENGTH_RATIO / 2 · height`` beyond the wrist along the forearm.
    """
    from egopose.skeleton.builtin_rigs import builtin_rig
    from egopose.skeleton.rig_mapping import RigMappingError

    kp = np.asarray(body.keypoints_world_m, dtype=np.float64)
    ends: list[str | None] = [None, None]
    try:
        rig = builtin_rig(str(body.meta.get("rig", "")))
        ends = [rig.left_hand_end, rig.right_hand_end]
    except RigMappingError:
        pass
    out = np.empty((kp.shape[0], 2, 3))
    for s, side in enumerate(("left", "right")):
        wrist = kp[:, KEYPOINTS.index(f"{side}_wrist")]
        elbow = kp[:, KEYPOINTS.index(f"{side}_elbow")]
        end = ends[s]
        match = [i for i, n in enumerate(body.joint_names) if end and n.split(":")[-1] == end]
        if match and body.joints_world_m is not None:
            out[:, s] = 0.5 * (wrist + np.asarray(body.joints_world_m)[:, match[0]])
        else:
            d = wrist - elbow
            d /= np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
            out[:, s] = wrist + 0.5 * HAND_LENGTH_RATIO * body.height_m * d
    return out
