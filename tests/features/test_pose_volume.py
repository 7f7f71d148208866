"""The camera from a head pose and the pose volume: conventions, a known sphere, a reference.

Geometry: docs/conventions.md. The reference projection is OpenCV's ``cv2.fisheye`` (valid in
front of the camera), independent of ``egopose.camera``.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from jaxtyping import TypeCheckError

from egopose.camera import FisheyeCamera, HeadRigConfig, head_camera, sample_mount_jitter
from egopose.features.pose_volume import (
    HEAD_TO_CAMERA_M,
    camera_pose_from_head,
    head_to_camera_offsets_m,
    pose_volume,
    voxel_centres_body_m,
)
from egopose.geometry import invert_transform, transform_points
from egopose.motion import generate_sequence
from egopose.motion.bvh_loading import load_body_poses
from egopose.skeleton.body import body_poses
from egopose.skeleton.height import HEAD_TOP_RATIO
from egopose.skeleton.keypoints import keypoint_index

HEAD = keypoint_index("head")

# Under the jaxtyping import hook (pytest --jaxtyping-packages) a wrong type or shape is caught at
# the call (TypeCheckError, naming the parameter) before the function's own ValueError.
REJECTED = (ValueError, TypeCheckError)


def _t(x: object) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x), dtype=torch.float64)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _looking_down_camera() -> tuple[torch.Tensor, torch.Tensor]:
    """A head 0.6 m above the hip centre, looking 37° down, the camera offset by the default."""
    head = _t([[0.0, 0.6, 0.1]])
    f = _t([[0.0, -0.6, 0.8]])
    u = _t([[0.0, 0.8, 0.6]])
    return camera_pose_from_head(head, f, u)


def _body_and_camera(config: HeadRigConfig) -> dict[str, np.ndarray]:
    body = body_poses(generate_sequence(3, 1.0, fps=30.0))
    traj = head_camera(body, config)
    kp_cam = transform_points(
        invert_transform(traj.Ts_world_cam)[:, None], np.asarray(body.keypoints_world_m)
    )
    vertex_u = float(
        np.median(
            np.einsum(
                "ni,ni->n",
                np.asarray(body.p_world_head_top_m) - np.asarray(body.p_world_head_m),
                body.u_world,
            )
        )
    )
    return {
        "kp_body": np.asarray(body.keypoints_body_m),
        "kp_cam": kp_cam,
        "f": traj.f_body,
        "u": traj.u_body,
        "vertex_u": np.float64(vertex_u),
    }


# ---- voxel grid ----------------------------------------------------------------------------


def test_voxel_grid_is_a_5cm_grid_centred_on_the_hip_with_xyz_axes() -> None:
    grid = voxel_centres_body_m(41, 2.0, (0.1, -0.2, 0.3), dtype=torch.float64)
    assert grid.shape == (41, 41, 41, 3)
    np.testing.assert_allclose(grid[20, 20, 20], [0.1, -0.2, 0.3], atol=1e-12)
    np.testing.assert_allclose(grid[0, 0, 0], [-0.9, -1.2, -0.7], atol=1e-12)
    np.testing.assert_allclose(grid[40, 40, 40], [1.1, 0.8, 1.3], atol=1e-12)
    # Axis 0 moves x only, axis 1 y only, axis 2 z only, 5 cm per step.
    np.testing.assert_allclose(grid[21, 20, 20] - grid[20, 20, 20], [0.05, 0, 0], atol=1e-12)
    np.testing.assert_allclose(grid[20, 21, 20] - grid[20, 20, 20], [0, 0.05, 0], atol=1e-12)
    np.testing.assert_allclose(grid[20, 20, 21] - grid[20, 20, 20], [0, 0, 0.05], atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"size": 0}, "size"),
        ({"size": 4.0}, "size"),
        ({"extent_m": 0.0}, "extent_m"),
        ({"extent_m": math.inf}, "extent_m"),
        ({"centre_body_m": (0.0, 1.0)}, "centre_body_m"),
    ],
)
def test_voxel_grid_rejects_bad_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(REJECTED, match=match):
        voxel_centres_body_m(**kwargs)


# ---- camera from head ----------------------------------------------------------------------


def test_camera_from_an_upright_head_has_the_documented_axes_and_offset() -> None:
    head = _t([[0.01, 0.65, 0.02]])
    R, p = camera_pose_from_head(head, _t([[0, 0, 1]]), _t([[0, 1, 0]]), (0.01, 0.04, 0.09))
    # x_cam = f x u = -x_body (the wearer's right), y_cam = -u, z_cam = f.
    np.testing.assert_allclose(R[0], np.diag([-1.0, -1.0, 1.0]), atol=1e-15)
    # lateral is along u x f = +x_body (the wearer's left).
    np.testing.assert_allclose(p[0], [0.02, 0.69, 0.11], atol=1e-15)


def test_head_to_camera_default_is_the_rig_below_the_ratio_head_top() -> None:
    rig = HeadRigConfig()
    expected_up = HEAD_TOP_RATIO * 1.70 - rig.eye_below_vertex_m
    assert HEAD_TO_CAMERA_M == pytest.approx((0.0, expected_up, rig.eye_forward_m), abs=1e-9)
    assert HEAD_TO_CAMERA_M == pytest.approx((0.0, 0.038, 0.085), abs=1e-9)


def test_camera_from_head_orthonormalises_u_and_keeps_f_exact() -> None:
    rng = np.random.default_rng(0)
    f = rng.normal(size=(64, 3)) * rng.uniform(0.5, 2.0, size=(64, 1))
    u = rng.normal(size=(64, 3))
    head = rng.normal(size=(64, 3))
    R, p = camera_pose_from_head(_t(head), _t(f), _t(u), (0.0, 0.0, 0.0))
    R = R.numpy()
    np.testing.assert_allclose(
        R.transpose(0, 2, 1) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(R[..., 2], _unit(f), atol=1e-12)
    # The image up axis -y_cam is u's component orthogonal to f, same side as u.
    up = -R[..., 1]
    assert np.all(np.einsum("ni,ni->n", up, u) > 0)
    np.testing.assert_allclose(np.einsum("ni,ni->n", np.cross(_unit(f), u), up), 0, atol=1e-12)
    np.testing.assert_allclose(p, head, atol=1e-15)


def test_camera_from_head_has_finite_gradients() -> None:
    head = _t([[0.0, 0.6, 0.1]]).requires_grad_()
    f = _t([[0.1, -0.5, 0.9]]).requires_grad_()
    u = _t([[0.0, 0.9, 0.4]]).requires_grad_()
    assert torch.autograd.gradcheck(
        lambda h, a, b: camera_pose_from_head(h, a, b), (head, f, u), eps=1e-6, atol=1e-8
    )


def test_camera_from_head_reproduces_the_dataset_camera_and_offset() -> None:
    # A jittered rig: the camera axes are tilted against the head, the offset is still rigid.
    rig = sample_mount_jitter(11)
    d = _body_and_camera(rig)
    offsets = head_to_camera_offsets_m(_t(d["kp_body"]), _t(d["kp_cam"]), _t(d["f"]), _t(d["u"]))
    assert offsets.shape == (30, 3)
    assert float(offsets.std(dim=0).max()) < 1e-9  # one number per subject
    R, p = camera_pose_from_head(_t(d["kp_body"][:, HEAD]), _t(d["f"]), _t(d["u"]), offsets.mean(0))
    kp_cam = (_t(d["kp_body"]) - p[:, None]) @ R
    np.testing.assert_allclose(kp_cam, d["kp_cam"], atol=1e-9)


def test_offsets_of_an_unjittered_rig_are_the_rig_offsets() -> None:
    d = _body_and_camera(HeadRigConfig())
    offsets = head_to_camera_offsets_m(_t(d["kp_body"]), _t(d["kp_cam"]), _t(d["f"]), _t(d["u"]))
    want = [0.0, float(d["vertex_u"]) - 0.115, 0.085]
    np.testing.assert_allclose(offsets.numpy(), np.broadcast_to(want, (30, 3)), atol=1e-9)


@pytest.mark.shared_data
def test_default_offset_matches_a_shared_bvh_subject(data_root: Path) -> None:
    path = data_root / "cmu_mocap" / "05" / "05_01.bvh"
    if not path.is_file():
        pytest.skip(f"{path} not present")
    body = load_body_poses(path, target_fps=30.0)
    traj = head_camera(body)
    kp_cam = transform_points(
        invert_transform(traj.Ts_world_cam)[:, None], np.asarray(body.keypoints_world_m)
    )
    offsets = head_to_camera_offsets_m(
        _t(body.keypoints_body_m), _t(kp_cam), _t(traj.f_body), _t(traj.u_body)
    )
    np.testing.assert_allclose(offsets.mean(0).numpy(), HEAD_TO_CAMERA_M, atol=1e-6)


# ---- pose volume ---------------------------------------------------------------------------


def test_sphere_silhouette_back_projects_to_its_cone_and_nothing_behind() -> None:
    camera = FisheyeCamera.from_fov(128, 128, 180.0)
    R, p = _looking_down_camera()
    R_np, p_np = R[0].numpy(), p[0].numpy()
    left = np.cross(-R_np[:, 1], R_np[:, 2])
    centre = p_np + 0.7 * _unit(R_np[:, 2] + 0.4 * left)
    radius = 0.2
    axis = _unit(centre - p_np)
    half_angle = math.asin(radius / 0.7)

    rays_body = camera.pixel_rays() @ R_np.T
    mask = np.arccos(np.clip(rays_body @ axis, -1, 1)) <= half_angle
    assert 200 < mask.sum() < 0.5 * mask.size

    vol = pose_volume(torch.from_numpy(mask)[None], R, p, camera)
    assert vol.shape == (1, 41, 41, 41) and vol.dtype == torch.float64
    assert set(torch.unique(vol).tolist()) <= {0.0, 1.0}
    vox = voxel_centres_body_m(dtype=torch.float64).numpy()
    w = vox - p_np
    angle = np.arccos(np.clip(_unit(w) @ axis, -1, 1))
    v = vol[0].numpy().astype(bool)

    # Nearest-pixel lookup moves a ray by at most half a pixel diagonal, < 1/fx radians.
    margin = 1.0 / camera.fx
    inside_sphere = np.linalg.norm(vox - centre, axis=-1) <= radius
    assert inside_sphere.sum() > 100
    assert v[inside_sphere].all()
    assert v[angle < half_angle - margin].all()
    assert not v[angle > half_angle + margin].any()
    behind = (w @ R_np[:, 2]) <= 0
    anti_cone = np.arccos(np.clip(_unit(w) @ -axis, -1, 1)) < half_angle
    assert anti_cone.sum() > 100  # the cube does hold voxels on the cone's mirror image
    assert not v[behind].any()
    # The set voxels are the cone in the cube, up to the boundary band.
    band = np.abs(angle - half_angle) <= margin
    assert v.sum() >= (angle < half_angle - margin).sum()
    assert v.sum() <= (angle < half_angle - margin).sum() + band.sum()


def test_single_pixel_lights_its_voxel_along_its_ray_with_xyz_axes() -> None:
    camera = FisheyeCamera.from_fov(96, 96, 180.0)
    R, p = _looking_down_camera()
    i, j, k = 30, 14, 24
    target = voxel_centres_body_m(dtype=torch.float64)[i, j, k]
    np.testing.assert_allclose(target, [0.5, -0.3, 0.2], atol=1e-12)
    uv, valid = camera.project((target - p[0]) @ R[0])
    assert bool(valid)
    mask = torch.zeros(1, 96, 96, dtype=torch.bool)
    mask[0, int(round(float(uv[1]))), int(round(float(uv[0])))] = True
    vol = pose_volume(mask, R, p, camera)
    assert vol[0, i, j, k] == 1.0
    assert vol[0, k, j, i] == 0.0 and vol[0, j, i, k] == 0.0  # not another axis order
    lit = voxel_centres_body_m(dtype=torch.float64)[vol[0].bool()] - p[0]
    ray = (target - p[0]) / torch.linalg.norm(target - p[0])
    angles = torch.arccos((lit @ ray / torch.linalg.norm(lit, dim=-1)).clamp(-1, 1))
    assert float(angles.max()) < 1.5 / camera.fx  # all on the pixel's ray


def test_pose_volume_matches_opencv_fisheye_reference() -> None:
    rng = np.random.default_rng(5)
    camera = FisheyeCamera.from_fov(80, 64, 180.0)
    mask = cv2.GaussianBlur(rng.random((64, 80)), (0, 0), 3.0) > 0.5
    head = _t([[0.05, 0.62, 0.08]])
    R, p = camera_pose_from_head(head, _t([[0.2, -0.7, 0.7]]), _t([[0.1, 0.7, 0.6]]))
    vol = pose_volume(torch.from_numpy(mask)[None], R, p, camera, size=21, extent_m=1.8)
    vox = voxel_centres_body_m(21, 1.8, dtype=torch.float64).numpy().reshape(-1, 3)
    p_cam = (vox - p[0].numpy()) @ R[0].numpy()
    front = p_cam[:, 2] > 1e-6
    K, D = camera.to_opencv()
    uv, _ = cv2.fisheye.projectPoints(p_cam[front][:, None], np.zeros(3), np.zeros(3), K, D)
    uv = uv[:, 0]
    in_image = (uv[:, 0] >= -0.5) & (uv[:, 0] <= 79.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= 63.5)
    col = np.clip(np.floor(uv[:, 0] + 0.5), 0, 79).astype(int)
    row = np.clip(np.floor(uv[:, 1] + 0.5), 0, 63).astype(int)
    ref = np.zeros(len(vox), bool)
    ref[np.flatnonzero(front)] = in_image & mask[row, col]
    # Exclude rounding ties, where two implementations may legitimately pick different pixels.
    tie = np.zeros(len(vox), bool)
    tie[np.flatnonzero(front)] = (np.abs((uv % 1.0) - 0.5) < 1e-6).any(axis=1)
    got = vol[0].numpy().reshape(-1).astype(bool)
    assert ref.sum() > 200 and (~ref & front).sum() > 200
    np.testing.assert_array_equal(got[~tie], ref[~tie])


def test_pose_volume_is_batched_and_accepts_bool_or_float_masks() -> None:
    camera = FisheyeCamera.from_fov(48, 48, 180.0)
    rng = np.random.default_rng(2)
    B = 3
    head = _t(rng.normal(size=(B, 3)) * 0.1 + [0, 0.6, 0.1])
    f = _t(rng.normal(size=(B, 3)) * 0.2 + [0, -0.6, 0.8])
    u = _t(rng.normal(size=(B, 3)) * 0.2 + [0, 0.8, 0.6])
    R, p = camera_pose_from_head(head, f, u)
    mask = torch.from_numpy(rng.random((B, 48, 48)) > 0.6)
    vol = pose_volume(mask, R.float(), p.float(), camera, size=17)
    assert vol.dtype == torch.float32
    for b in range(B):
        one = pose_volume(mask[b : b + 1], R[b : b + 1], p[b : b + 1], camera, size=17)
        torch.testing.assert_close(vol[b : b + 1], one.float(), rtol=0, atol=0)
    as_float = pose_volume(mask.float() * 0.9, R, p, camera, size=17)
    torch.testing.assert_close(as_float, vol.double(), rtol=0, atol=0)
    assert 0.02 < float(vol.mean()) < 0.6


def test_pose_volume_rejects_mismatched_inputs() -> None:
    camera = FisheyeCamera.from_fov(32, 32, 180.0)
    R, p = _looking_down_camera()
    with pytest.raises(ValueError, match="camera.scaled"):
        pose_volume(torch.ones(1, 16, 16), R, p, camera)
    with pytest.raises(REJECTED, match="R_body_cam"):
        pose_volume(torch.ones(2, 32, 32), R, p, camera)
    with pytest.raises(REJECTED, match="mask"):
        pose_volume(torch.ones(32, 32), R, p, camera)
    with pytest.raises(ValueError, match="head_to_camera_m"):
        camera_pose_from_head(_t([[0, 0, 0]]), _t([[0, 0, 1]]), _t([[0, 1, 0]]), (0.0, 1.0))
