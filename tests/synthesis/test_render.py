"""Tests of the fisheye self-view renderer against an independent float64 brute-force ray caster
(no culling, its own closed forms) and against what a head camera must (not) see."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from egopose.camera import FisheyeCamera, HeadRigConfig, head_camera, sample_mount_jitter
from egopose.geometry import make_transform, rot_x, rot_y
from egopose.motion.procedural import generate_sequence
from egopose.skeleton.body import body_poses
from egopose.skeleton.keypoints import KEYPOINTS
from egopose.skeleton.types import BodyPoses
from egopose.synthesis.body_model import build_primitives
from egopose.synthesis.body_shape import BodyShape, body_shape_bank
from egopose.synthesis.primitives import PART_NAMES, Primitives
from egopose.synthesis.render import render_self_view

CAM = FisheyeCamera.from_fov(256, 256, 180.0)
ARM_PARTS = [
    PART_NAMES.index(f"{s}_{p}")
    for s in ("left", "right")
    for p in ("upper_arm", "forearm", "hand")
]
HAND_PARTS = [PART_NAMES.index("left_hand"), PART_NAMES.index("right_hand")]

# ---- synthetic bodies: a hand-made 17-keypoint layout of a 1.70 m adult --------------------

_STANDING = {
    "head": (0.0, 1.496, 0.0),
    "neck": (0.0, 1.411, 0.0),
    "spine": (0.0, 1.275, 0.0),
    "left_shoulder": (0.19, 1.37, 0.0),
    "left_elbow": (0.20, 1.054, 0.0),
    "left_wrist": (0.20, 0.806, 0.0),
    "right_shoulder": (-0.19, 1.37, 0.0),
    "right_elbow": (-0.20, 1.054, 0.0),
    "right_wrist": (-0.20, 0.806, 0.0),
    "left_hip": (0.088, 0.901, 0.0),
    "left_knee": (0.09, 0.485, 0.0),
    "left_ankle": (0.09, 0.066, 0.0),
    "left_toe": (0.10, 0.02, 0.145),
    "right_hip": (-0.088, 0.901, 0.0),
    "right_knee": (-0.09, 0.485, 0.0),
    "right_ankle": (-0.09, 0.066, 0.0),
    "right_toe": (-0.10, 0.02, 0.145),
}


def standing() -> dict[str, np.ndarray]:
    return {k: np.array(v, dtype=np.float64) for k, v in _STANDING.items()}


def reaching() -> dict[str, np.ndarray]:
    pose = standing()
    for side, x in (("left", 1.0), ("right", -1.0)):
        pose[f"{side}_elbow"] = pose[f"{side}_shoulder"] + np.array([0.02 * x, -0.08, 0.30])
        pose[f"{side}_wrist"] = pose[f"{side}_elbow"] + np.array([-0.03 * x, -0.03, 0.245])
    return pose


def hands_at_face() -> dict[str, np.ndarray]:
    pose = standing()
    for side, x in (("left", 1.0), ("right", -1.0)):
        pose[f"{side}_elbow"] = np.array([0.22 * x, 1.20, 0.25])
        pose[f"{side}_wrist"] = np.array([0.06 * x, 1.45, 0.36])
    return pose


def sitting() -> dict[str, np.ndarray]:
    pose = standing()
    legs = {f"{s}_{p}" for s in ("left", "right") for p in ("knee", "ankle", "toe")}
    for k in pose:
        if k not in legs:
            pose[k] = pose[k] - np.array([0.0, 0.451, 0.0])
    for side, x in (("left", 1.0), ("right", -1.0)):
        pose[f"{side}_knee"] = pose[f"{side}_hip"] + np.array([0.01 * x, 0.0, 0.4165])
        pose[f"{side}_ankle"] = np.array([0.10 * x, 0.066, 0.44])
        pose[f"{side}_toe"] = np.array([0.11 * x, 0.02, 0.585])
        pose[f"{side}_elbow"] = pose[f"{side}_shoulder"] + np.array([0.01 * x, -0.30, 0.08])
        pose[f"{side}_wrist"] = pose[f"{side}_elbow"] + np.array([-0.02 * x, -0.05, 0.24])
    return pose


def make_body(poses: list[dict[str, np.ndarray]], pitch_down_deg, yaw_deg=0.0) -> BodyPoses:
    """BodyPoses from layouts, the head pitched down by ``pitch_down_deg`` (negative: up) and the
    whole body turned by ``yaw_deg`` about the vertical."""
    N = len(poses)
    R_yaw = rot_y(np.radians(yaw_deg))
    kps = np.stack([np.stack([p[k] for k in KEYPOINTS]) for p in poses]) @ R_yaw.T
    R_head = R_yaw @ rot_x(np.radians(np.broadcast_to(np.asarray(pitch_down_deg, float), (N,))))
    pivot = kps[:, KEYPOINTS.index("head")]
    hip_c = 0.5 * (kps[:, KEYPOINTS.index("left_hip")] + kps[:, KEYPOINTS.index("right_hip")])
    Ts_body = make_transform(np.broadcast_to(R_yaw, (N, 3, 3)), hip_c)
    return BodyPoses(
        keypoints_world_m=kps,
        Ts_world_body=Ts_body,
        keypoints_body_m=np.einsum("ij,nkj->nki", R_yaw.T, kps - hip_c[:, None]),
        Rs_world_head=R_head,
        p_world_head_m=pivot,
        p_world_head_top_m=pivot + 0.204 * R_head[:, :, 1],
        height_m=1.70,
        fps=30.0,
    )


# ---- independent float64 brute force -------------------------------------------------------


def _np_sphere(d: np.ndarray, c: np.ndarray, r: float) -> np.ndarray:
    dc = d @ c
    disc = dc * dc - (c @ c - r * r)
    t = dc - np.sqrt(np.maximum(disc, 0.0))
    return np.where((disc >= 0) & (t > 0) & (c @ c > r * r), t, np.inf)


def _np_capsule(d: np.ndarray, a: np.ndarray, b: np.ndarray, r: float) -> np.ndarray:
    length = np.linalg.norm(b - a)
    t_best = np.minimum(_np_sphere(d, a, r), _np_sphere(d, b, r))
    if length == 0:
        return t_best
    u = (b - a) / length
    dp = d - np.outer(d @ u, u)
    ap = a - (a @ u) * u
    A, Bh, Cc = (dp * dp).sum(-1), dp @ ap, ap @ ap - r * r
    disc = Bh * Bh - A * Cc
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (Bh - np.sqrt(np.maximum(disc, 0.0))) / A
    along = t * (d @ u) - a @ u
    ok = (disc >= 0) & (A > 0) & (t > 0) & (along >= 0) & (along <= length)
    return np.minimum(t_best, np.where(ok, t, np.inf))


def _np_ellipsoid(d: np.ndarray, c: np.ndarray, R: np.ndarray, s: np.ndarray) -> np.ndarray:
    L = R.T / s[:, None]  # to the unit sphere
    o, dl = L @ (-c), d @ L.T
    A, Bh, Cc = (dl * dl).sum(-1), dl @ o, o @ o - 1.0
    disc = Bh * Bh - A * Cc
    t = (-Bh - np.sqrt(np.maximum(disc, 0.0))) / A
    return np.where((disc >= 0) & (t > 0) & (Cc > 0), t, np.inf)


def brute_force(prims: Primitives, T_world_cam: np.ndarray, camera: FisheyeCamera, frame: int):
    rays = camera.pixel_rays().reshape(-1, 3)
    valid = camera.valid_mask().reshape(-1)
    T = np.linalg.inv(T_world_cam)
    R, t0 = T[:3, :3], T[:3, 3]
    depth = np.full(rays.shape[0], np.inf)
    labels = np.zeros(rays.shape[0], dtype=np.int64)
    for i in range(prims.num_capsules):
        a = R @ prims.capsule_a_world_m[frame, i] + t0
        b = R @ prims.capsule_b_world_m[frame, i] + t0
        t = _np_capsule(rays, a, b, float(prims.capsule_radius_m[i]))
        closer = t < depth
        depth[closer], labels[closer] = t[closer], prims.capsule_part_ids[i]
    for i in range(prims.num_ellipsoids):
        c = R @ prims.ellipsoid_center_world_m[frame, i] + t0
        Re = R @ prims.ellipsoid_Rs_world[frame, i]
        t = _np_ellipsoid(rays, c, Re, prims.ellipsoid_semi_axes_m[frame, i])
        closer = t < depth
        depth[closer], labels[closer] = t[closer], prims.ellipsoid_part_ids[i]
    depth[~valid], labels[~valid] = np.inf, 0
    H, W = camera.height, camera.width
    return depth.reshape(H, W), labels.reshape(H, W)


def render_body(body: BodyPoses, shape: BodyShape | None = None, rig=None, camera=CAM):
    prims = build_primitives(body, BodyShape() if shape is None else shape)
    Ts = head_camera(body, rig).Ts_world_cam
    return prims, Ts, render_self_view(prims, Ts, camera)


# ---- tests ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "camera",
    [CAM, FisheyeCamera.from_fov(160, 128, 190.0, k=(0.02, -0.004, 0.0, 0.0))],
    ids=["equidistant-180", "kannala-brandt-190"],
)
def test_agrees_with_brute_force(camera: FisheyeCamera) -> None:
    shapes = body_shape_bank(4, seed=3)
    body = make_body([standing(), reaching(), hands_at_face(), sitting()], [45, 20, 0, 30], 30.0)
    for k, shape in enumerate(shapes):
        rig = sample_mount_jitter(k)
        prims, Ts, out = render_body(body, shape, rig, camera)
        for f in range(body.num_frames):
            depth_ref, labels_ref = brute_force(prims, Ts[f], camera, f)
            labels = out.labels[f].numpy().astype(np.int64)
            assert (labels == labels_ref).mean() >= 0.995
            assert (out.mask[f].numpy() == np.isfinite(depth_ref)).mean() >= 0.995
            both = np.isfinite(depth_ref) & out.mask[f].numpy()
            assert both.sum() > 500
            err = np.abs(out.depth_m[f].numpy()[both] - depth_ref[both])
            assert np.quantile(err, 0.99) < 1e-4


def test_hands_in_front_of_face_near_image_centre() -> None:
    _, _, out = render_body(make_body([hands_at_face()], [0.0]))
    hands = torch.isin(out.labels[0], torch.tensor(HAND_PARTS, dtype=torch.uint8)).numpy()
    assert hands.sum() > 300
    v, u = np.nonzero(hands)
    radius_px = np.hypot(u - CAM.cx, v - CAM.cy)
    assert np.hypot(u.mean() - CAM.cx, v.mean() - CAM.cy) < 25.0  # centroid θ < 18°
    assert radius_px.max() < 57.0  # every hand pixel within θ < 40°


def test_hanging_arms_only_in_lower_periphery() -> None:
    _, _, out = render_body(make_body([standing(), standing()], [30.0, 45.0]))
    for f in range(2):
        arms = torch.isin(out.labels[f], torch.tensor(ARM_PARTS, dtype=torch.uint8)).numpy()
        assert arms.sum() > 20
        v, u = np.nonzero(arms)
        assert (v > CAM.cy + 40).all()  # well in the lower half
        assert (np.hypot(u - CAM.cx, v - CAM.cy) > 0.6 * CAM.width / 2).all()  # θ > 54°


def test_head_pitched_up_sees_almost_nothing() -> None:
    _, _, out = render_body(make_body([standing()], [-60.0]))
    assert float(out.foreground_fraction[0]) < 0.01


def test_standing_looking_ahead_sees_only_lower_image() -> None:
    body = make_body([standing(), reaching(), sitting()], [0.0, 0.0, 0.0], yaw_deg=-70.0)
    _, _, out = render_body(body)
    for f in range(3):
        assert not out.mask[f, : CAM.height // 2].any()
        assert out.mask[f].any()


def test_head_never_seen_and_never_contains_the_camera() -> None:
    pitches = np.linspace(-60, 70, 14)
    body = make_body([standing()] * pitches.size, pitches)
    for k in range(12):
        rig = HeadRigConfig() if k == 0 else sample_mount_jitter(100 + k)
        prims, Ts, out = render_body(body, body_shape_bank(12, seed=1)[k], rig)
        assert not (out.labels == PART_NAMES.index("head")).any()
        e = prims.names.index("head") - prims.num_capsules
        p_cam = Ts[:, :3, 3]
        local = (
            np.einsum(
                "nji,nj->ni",
                prims.ellipsoid_Rs_world[:, e],
                p_cam - prims.ellipsoid_center_world_m[:, e],
            )
            / prims.ellipsoid_semi_axes_m[:, e]
        )
        assert (np.linalg.norm(local, axis=-1) > 1.05).all()


def _single(kind: str, params) -> Primitives:
    caps = kind == "capsule"
    z3, z33 = np.zeros((1, 0, 3)), np.zeros((1, 0, 3, 3))
    return Primitives(
        capsule_a_world_m=np.array([[params[0]]]) if caps else z3,
        capsule_b_world_m=np.array([[params[1]]]) if caps else z3,
        capsule_radius_m=np.array([params[2]]) if caps else np.zeros(0),
        capsule_part_ids=np.array([3]) if caps else np.zeros(0, dtype=int),
        ellipsoid_center_world_m=z3 if caps else np.array([[params[0]]]),
        ellipsoid_Rs_world=z33 if caps else np.array([[params[1]]]),
        ellipsoid_semi_axes_m=z3 if caps else np.array([[params[2]]]),
        ellipsoid_part_ids=np.zeros(0, dtype=int) if caps else np.array([5]),
    )


@pytest.mark.parametrize(
    ("kind", "params", "expected_m"),
    [
        ("capsule", ((-0.2, 0.0, 0.7), (0.25, 0.0, 0.7), 0.05), 0.65),
        ("capsule", ((0.0, 0.0, 0.9), (0.0, 0.0, 1.5), 0.04), 0.86),  # end-on: the cap
        (
            "capsule",
            ((0.0, -0.3, 0.45), (0.0, 0.3, 0.55), 0.06),
            0.5 - 0.06 * np.sqrt(1.0 + (0.1 / 0.6) ** 2),
        ),
        ("ellipsoid", ((0.0, 0.0, 1.2), np.eye(3), (0.1, 0.2, 0.15)), 1.05),
        ("ellipsoid", ((0.0, 0.0, 0.35), rot_y(np.pi / 2), (0.04, 0.1, 0.2)), 0.31),
    ],
)
def test_centre_ray_depth_is_analytic(kind: str, params, expected_m: float) -> None:
    camera = FisheyeCamera.from_fov(255, 255, 180.0)  # odd size: the centre pixel is the axis
    out = render_self_view(_single(kind, params), np.eye(4)[None], camera)
    c = 127
    assert out.mask[0, c, c]
    assert abs(float(out.depth_m[0, c, c]) - expected_m) < 1e-4
    assert int(out.labels[0, c, c]) == (3 if kind == "capsule" else 5)
    n = out.normals_cam[0, c, c].numpy()
    assert n[2] < -0.9  # faces the camera


def test_outputs_are_consistent() -> None:
    body = make_body([standing(), reaching(), hands_at_face(), sitting()], [45, 20, 0, 30])
    _, _, out = render_body(body)
    assert out.mask.dtype == torch.bool and out.labels.dtype == torch.uint8
    assert out.depth_m.dtype == torch.float32 and out.normals_cam.dtype == torch.float32
    assert torch.equal(out.labels > 0, out.mask)
    assert torch.equal(torch.isfinite(out.depth_m), out.mask)
    assert (out.depth_m[out.mask] > 0.02).all() and (out.depth_m[out.mask] < 2.5).all()
    norms = out.normals_cam.norm(dim=-1)
    assert torch.allclose(norms[out.mask], torch.ones(()), atol=1e-4)
    assert (norms[~out.mask] == 0).all()
    rays = torch.as_tensor(CAM.pixel_rays(), dtype=torch.float32)
    facing = (out.normals_cam * rays).sum(-1)[out.mask]
    assert (facing < 1e-4).all()
    outside = ~torch.as_tensor(CAM.valid_mask())
    assert not out.mask[:, outside].any()
    # A subset of frames renders the same pixels as the full batch.
    prims = build_primitives(body, BodyShape())
    Ts = head_camera(body).Ts_world_cam
    sub = render_self_view(prims, Ts[[3, 1]], CAM, frames=[3, 1], normals=False, chunk_frames=1)
    assert torch.equal(sub.labels, out.labels[[3, 1]])
    assert sub.normals_cam is None
    with pytest.raises(ValueError, match="Ts_world_cam has 4 poses"):
        render_self_view(prims, Ts, CAM, frames=[0, 1])


def test_renders_procedural_motion() -> None:
    body = body_poses(generate_sequence(5, 4.0))
    prims, Ts, out = render_body(body, body_shape_bank(2, seed=2)[1])
    fg = out.foreground_fraction.numpy()
    assert out.mask.shape == (body.num_frames, 256, 256)
    assert 0.0 < fg.mean() < 0.4
    assert not (out.labels == PART_NAMES.index("head")).any()
    for f in (0, body.num_frames // 2, body.num_frames - 1):
        _, labels_ref = brute_force(prims, Ts[f], CAM, f)
        assert (out.labels[f].numpy() == labels_ref).mean() >= 0.995
