"""A tiny, analytic stand-in for the renderer and appearance modules (tests only).

The "body" is one sphere per keypoint (radius 6 cm times the body shape's scale) labelled with
the keypoint's first own part, rendered by exact ray-sphere intersection, so depth, labels and
visibility can be checked independently. Motion is a standing template that walks a circle,
turns and crouches. Module-level functions so a spawn pool can pickle them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from egopose.camera import FisheyeCamera
from egopose.geometry import make_transform, rot_x, rot_y
from egopose.skeleton.keypoints import KEYPOINTS
from egopose.skeleton.types import BodyPoses
from egopose.synthesis.backend import SynthBackend
from egopose.synthesis.primitives import PART_NAMES
from egopose.synthesis.visibility import KEYPOINT_PARTS

SPHERE_RADIUS_M = 0.06

_TEMPLATE = {
    "head": (0.0, 0.62, 0.02),
    "neck": (0.0, 0.50, 0.0),
    "spine": (0.0, 0.20, 0.0),
    "left_shoulder": (0.18, 0.45, 0.0),
    "left_elbow": (0.21, 0.17, 0.05),
    "left_wrist": (0.20, -0.05, 0.20),
    "right_shoulder": (-0.18, 0.45, 0.0),
    "right_elbow": (-0.21, 0.17, 0.05),
    "right_wrist": (-0.15, 0.05, 0.25),
    "left_hip": (0.09, 0.0, 0.0),
    "left_knee": (0.10, -0.45, 0.04),
    "left_ankle": (0.10, -0.86, 0.0),
    "left_toe": (0.10, -0.92, 0.15),
    "right_hip": (-0.09, 0.0, 0.0),
    "right_knee": (-0.10, -0.45, 0.04),
    "right_ankle": (-0.10, -0.86, 0.0),
    "right_toe": (-0.10, -0.92, 0.15),
}


@dataclass(frozen=True, eq=False)
class FakePrims:
    centres_world_m: np.ndarray  # (N, K, 3)
    radii_m: np.ndarray  # (K,)
    labels: np.ndarray  # (K,)


@dataclass(frozen=True, eq=False)
class FakeRender:
    mask: np.ndarray
    depth_m: np.ndarray
    labels: np.ndarray
    normals_cam: np.ndarray


def body_shape_bank(n: int, seed: int) -> list[float]:
    return np.random.default_rng(seed).uniform(0.8, 1.2, n).tolist()


def build_primitives(body: BodyPoses, shape: float) -> FakePrims:
    labels = np.array([PART_NAMES.index(KEYPOINT_PARTS[k][0]) for k in KEYPOINTS], np.uint8)
    radii = np.full(len(KEYPOINTS), SPHERE_RADIUS_M * float(shape))
    return FakePrims(np.asarray(body.keypoints_world_m, float), radii, labels)


def render_self_view(
    prims: FakePrims, Ts_world_cam: np.ndarray, camera: FisheyeCamera, *, frames: np.ndarray
) -> FakeRender:
    rays = camera.pixel_rays().reshape(-1, 3)  # (P, 3) unit
    circle = camera.valid_mask().reshape(-1)
    B = len(frames)
    H, W = camera.height, camera.width
    T = np.asarray(Ts_world_cam, float)
    R_cw = np.swapaxes(T[:, :3, :3], -1, -2)
    c_cam = np.einsum("bij,bkj->bki", R_cw, prims.centres_world_m[frames] - T[:, None, :3, 3])
    dc = np.einsum("pj,bkj->bpk", rays, c_cam)  # (B, P, K)
    disc = dc**2 - (c_cam**2).sum(-1)[:, None, :] + prims.radii_m[None, None, :] ** 2
    t = np.where(disc >= 0, dc - np.sqrt(np.maximum(disc, 0.0)), np.inf)
    t = np.where(t > 0, t, np.inf)
    t[:, ~circle] = np.inf
    k = np.argmin(t, axis=-1)
    depth = np.take_along_axis(t, k[..., None], -1)[..., 0]
    mask = np.isfinite(depth)
    labels = np.where(mask, prims.labels[k], 0).astype(np.uint8)
    hit = rays[None] * np.where(mask, depth, 0.0)[..., None]
    centre = np.take_along_axis(c_cam, k[..., None].repeat(3, -1), 1)
    n = hit - centre
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-9)
    n[~mask] = 0.0
    return FakeRender(
        mask.reshape(B, H, W),
        depth.reshape(B, H, W).astype(np.float32),
        labels.reshape(B, H, W),
        n.reshape(B, H, W, 3).astype(np.float32),
    )


def sample_appearance(rng: np.random.Generator) -> tuple[float, float, float]:
    return tuple(float(v) for v in rng.uniform(0.2, 0.9, 3))


def shade(
    render: FakeRender,
    appearance: tuple[float, ...],
    rng: np.random.Generator,
    camera: FisheyeCamera,
) -> np.ndarray:
    light = 0.5 + 0.5 * np.clip(-render.normals_cam[..., 2:3], 0, 1) * rng.uniform(0.8, 1.0)
    return (np.asarray(appearance)[None, None, None] * light * render.mask[..., None]).astype(
        np.float32
    )


def background(rng: np.random.Generator, camera: FisheyeCamera, folder: str | None) -> np.ndarray:
    colour = rng.uniform(0.0, 1.0, 3)
    noise = rng.uniform(-0.1, 0.1, (camera.height, camera.width, 1))
    return (np.clip(colour + noise, 0, 1) * camera.valid_mask()[..., None]).astype(np.float32)


def composite(
    fg: np.ndarray, mask: np.ndarray, bgs: np.ndarray, *, camera: FisheyeCamera
) -> np.ndarray:
    m = np.asarray(mask)[..., None]
    return np.where(m, fg, bgs) * camera.valid_mask()[None, ..., None]


def photometric_augment(images: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return np.clip(images * rng.uniform(0.9, 1.1), 0, 1)


def generate_motion(seed: int, duration_s: float, fps: float) -> BodyPoses:
    """Walk a circle of radius 1.5 m while turning, crouching and nodding (seeded phases)."""
    rng = np.random.default_rng(seed)
    N = max(1, int(round(duration_s * fps)))
    t = np.arange(N) / fps
    phase = rng.uniform(0, 2 * np.pi, 3)
    yaw = 0.4 * t + phase[0]
    crouch = 0.5 - 0.5 * np.cos(0.9 * t + phase[1])  # 0 standing .. 1 crouched
    pitch = 0.35 + 0.25 * np.sin(1.3 * t + phase[2])  # look down at the body
    hip_y = 0.95 - 0.35 * crouch
    p_hip = np.stack([1.5 * np.cos(0.2 * t), hip_y, 1.5 * np.sin(0.2 * t)], -1)
    R_wb = np.stack([rot_y(a) for a in yaw])
    Ts_world_body = make_transform(R_wb, p_hip)
    kp_body = np.repeat(np.array([_TEMPLATE[k] for k in KEYPOINTS])[None], N, 0)
    legs = [KEYPOINTS.index(k) for k in KEYPOINTS if k.split("_")[-1] in ("knee", "ankle", "toe")]
    kp_body[:, legs, 1] += (
        0.35
        * crouch[:, None]
        * np.where(np.array([KEYPOINTS[j].endswith("knee") for j in legs]), 0.5, 1.0)
    )
    kp_body[:, [KEYPOINTS.index("left_knee"), KEYPOINTS.index("right_knee")], 2] += (
        0.3 * crouch[:, None]
    )
    kp_world = np.einsum("nij,nkj->nki", R_wb, kp_body) + p_hip[:, None]
    R_wh = R_wb @ np.stack([rot_x(p) for p in pitch])
    p_head = kp_world[:, KEYPOINTS.index("head")]
    return BodyPoses(
        keypoints_world_m=kp_world,
        Ts_world_body=Ts_world_body,
        keypoints_body_m=kp_body,
        Rs_world_head=R_wh,
        p_world_head_m=p_head,
        p_world_head_top_m=p_head + 0.153 * R_wh[:, :, 1],
        height_m=1.70,
        fps=float(fps),
        meta={"rig": "fake"},
    )


def fake_backend() -> SynthBackend:
    return SynthBackend(
        part_names=PART_NAMES,
        body_shape_bank=body_shape_bank,
        build_primitives=build_primitives,
        render_self_view=render_self_view,
        sample_appearance=sample_appearance,
        shade=shade,
        background=background,
        composite=composite,
        photometric_augment=photometric_augment,
        generate_motion=generate_motion,
        name="fake",
    )


# ---- a tiny Mixamo-named BVH (a walk along +z), for BVH sources in tests ----------------------

_JOINTS: list[tuple[str, str | None, tuple[float, float, float]]] = [
    ("Hips", None, (0, 0, 0)),
    ("Spine", "Hips", (0, 10, 0)),
    ("Spine1", "Spine", (0, 12, 0)),
    ("Spine2", "Spine1", (0, 12, 0)),
    ("Neck", "Spine2", (0, 16, 0)),
    ("Head", "Neck", (0, 10, 2)),
    ("HeadTop_End", "Head", (0, 17, 1)),
]
for _side, _s in (("Left", 1), ("Right", -1)):
    _JOINTS += [
        (f"{_side}Shoulder", "Spine2", (6 * _s, 10, 0)),
        (f"{_side}Arm", f"{_side}Shoulder", (12 * _s, 0, 0)),
        (f"{_side}ForeArm", f"{_side}Arm", (0, -28, 0)),
        (f"{_side}Hand", f"{_side}ForeArm", (0, -26, 0)),
        (f"{_side}HandMiddle4", f"{_side}Hand", (0, -8, 0)),
        (f"{_side}UpLeg", "Hips", (9 * _s, -5, 0)),
        (f"{_side}Leg", f"{_side}UpLeg", (0, -42, 0)),
        (f"{_side}Foot", f"{_side}Leg", (0, -42, 0)),
        (f"{_side}ToeBase", f"{_side}Foot", (0, -5, 12)),
        (f"{_side}Toe_End", f"{_side}ToeBase", (0, 0, 5)),
    ]


def _channels(name: str, t: float) -> list[float]:
    phase = 2 * np.pi * t / 1.1
    if name == "Hips":
        return [0.0, 95.0 + 2.0 * np.cos(2 * phase), 120.0 * t, 0.0, 0.0, 8.0 * t]
    swing = {"LeftUpLeg": 25.0, "RightUpLeg": -25.0, "LeftArm": -15.0, "RightArm": 15.0}
    if name in swing:
        return [0.0, swing[name] * np.sin(phase), 0.0]
    if name == "Head":
        return [0.0, 30.0 + 12.0 * np.sin(2 * np.pi * t / 1.5), 0.0]
    return [0.0, 0.0, 0.0]


def tiny_bvh_text(frames: int = 30, fps: float = 30.0, rename: dict[str, str] | None = None) -> str:
    """A walking Mixamo-style BVH; ``rename`` renames joints (to break the rig mapping)."""
    rename = rename or {}
    children: dict[str | None, list[str]] = {}
    offsets = {}
    for name, parent, off in _JOINTS:
        children.setdefault(parent, []).append(name)
        offsets[name] = off
    lines: list[str] = ["HIERARCHY"]
    order: list[str] = []

    def emit(name: str, depth: int) -> None:
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if depth == 0 else 'JOINT'} {rename.get(name, name)}")
        lines.append(pad + "{")
        lines.append(f"{pad}  OFFSET " + " ".join(f"{v:.4f}" for v in offsets[name]))
        rot = "Zrotation Xrotation Yrotation"
        if depth == 0:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition {rot}")
        else:
            lines.append(f"{pad}  CHANNELS 3 {rot}")
        order.append(name)
        kids = children.get(name, [])
        for kid in kids:
            emit(kid, depth + 1)
        if not kids:
            lines.extend(
                [f"{pad}  End Site", pad + "  {", f"{pad}    OFFSET 0.0 2.0 0.0", pad + "  }"]
            )
        lines.append(pad + "}")

    emit("Hips", 0)
    lines += ["MOTION", f"Frames: {frames}", f"Frame Time: {1 / fps:.7f}"]
    for k in range(frames):
        lines.append(" ".join(f"{v:.5f}" for name in order for v in _channels(name, k / fps)))
    return "\n".join(lines) + "\n"
