"""The streaming estimator: frame-by-frame output equals an offline batched computation with the
same pure functions; tracking loss, jumps and gaps restart the window as documented; bad inputs
raise clear errors; global repositioning recovers a known placement."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from egopose.camera import FisheyeCamera
from egopose.features import mhi_windows, motion_history_image
from egopose.features.pose_volume import camera_pose_from_head, pose_volume
from egopose.geometry import make_transform, rot_x, rot_z, yaw_matrix
from egopose.models import ModelConfig, ShapeNet, Stage1, Stage1RNN, Stage2, mask_to_shape_input
from egopose.runs.inputs import resize_rgb
from egopose.runs.networks import RunNetworks
from egopose.runtime.backends import TorchNetworks
from egopose.runtime.latency import synthetic_stream
from egopose.runtime.reposition import head_heading, reposition_to_world
from egopose.runtime.stream_config import StreamConfig
from egopose.runtime.streaming import StreamingEstimator

HEAD = 0
OFFSET = (0.0, 0.04, 0.085)
WINDOW = 6
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def make_nets(
    variant: str = "full",
    stage2: bool = True,
    seed: int = 0,
    *,
    attitude: str = "off",
    attitude_snap: bool = False,
    stage2_design: str = "paper",
) -> RunNetworks:
    """Random-weight networks of a small cpu-preset config, as a run would load them."""
    torch.manual_seed(seed)
    cfg = ModelConfig.preset(
        "cpu",
        variant=variant,
        image_size=32,
        mask_size=16,
        mhi_window=WINDOW,
        volume_size=9,
        attitude=attitude,
        attitude_snap=attitude_snap,
        stage2_design=stage2_design,
    )
    s1 = Stage1RNN(cfg) if variant == "stage1_rnn" else Stage1(cfg)
    s2 = Stage2(cfg) if stage2 else None
    if s2 is not None:  # the last layer starts at zero; make stage 2 do something
        head = s2.regressor if s2.crops is None else s2.crops.head
        assert head is not None
        torch.nn.init.normal_(head[-1].weight, std=0.05)
    shape = ShapeNet(cfg) if (stage2 or cfg.uses_shape) else None
    for m in (shape, s1, s2):
        if m is not None:
            m.eval().requires_grad_(False)
    return RunNetworks(
        run_dir=Path("."),
        stage="stage2" if stage2 else "stage1",
        cfg1=cfg,
        shape_net=shape,
        stage1=s1,
        stage2=s2,
        camera=FisheyeCamera.from_fov(64, 64, 180.0),
        head_to_camera_m=OFFSET,
    )


def estimator(nets: RunNetworks, **config: object) -> StreamingEstimator:
    return StreamingEstimator(nets, TorchNetworks(nets), StreamConfig(**config))  # type: ignore[arg-type]


def stream(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return synthetic_stream(FisheyeCamera.from_fov(64, 64, 180.0), n, seed=seed)


@torch.no_grad()
def offline(nets: RunNetworks, images: np.ndarray, Ts: np.ndarray, cfg: StreamConfig) -> dict:
    """The batched offline computation over a whole sequence, from the same pure functions."""
    c = nets.cfg1
    cols = motion_history_image(Ts, cfg.height_m, cfg.standing_cam_m)
    mhi = torch.from_numpy(mhi_windows(cols, c.mhi_window).astype(np.float32))
    rgb = torch.from_numpy(images).permute(0, 3, 1, 2).float() / 255.0
    mask = shape_input = None
    if nets.shape_net is not None:
        n = nets.shape_net.cfg.image_size
        mask = nets.shape_net(resize_rgb(rgb, n))[:, 0] > 0
        shape_input = mask_to_shape_input(mask, c.mask_size) if c.uses_shape else None
    if isinstance(nets.stage1, Stage1RNN):
        out = nets.stage1(mhi[None], shape_input[None])
        kp, f, u, mf = out.keypoints[0], out.f[0], out.u[0], out.motion_feature[0]
    else:
        out = nets.stage1(mhi if c.uses_motion else None, shape_input)
        kp, f, u, mf = out
    R, p = camera_pose_from_head(kp[:, HEAD], f, u, OFFSET)
    if nets.stage2 is not None:
        cam = nets.camera.scaled(mask.shape[-1], mask.shape[-1])
        vol = pose_volume(mask, R, p, cam, size=c.volume_size, extent_m=c.volume_extent_m)
        kp = nets.stage2(vol[:, None], mf, kp)
    world = np.stack(
        [
            reposition_to_world(
                kp[i].double().numpy(), R[i].double().numpy(), p[i].double().numpy(), Ts[i]
            )[0]
            for i in range(len(Ts))
        ]
    )
    return {
        "kp": kp.double().numpy(),
        "f": R[..., 2].double().numpy(),
        "u": -R[..., 1].double().numpy(),
        "world": world,
    }


def check_equal(poses: list, ref: dict, tol: float = 1e-5) -> None:
    np.testing.assert_allclose(np.stack([p.keypoints_body_m for p in poses]), ref["kp"], atol=tol)
    np.testing.assert_allclose(np.stack([p.f_body for p in poses]), ref["f"], atol=tol)
    np.testing.assert_allclose(np.stack([p.u_body for p in poses]), ref["u"], atol=tol)
    np.testing.assert_allclose(
        np.stack([p.keypoints_world_m for p in poses]), ref["world"], atol=tol
    )


@pytest.mark.parametrize(
    "variant, stage2", [("full", True), ("motion_only", False), ("stage1_rnn", False)]
)
def test_frame_by_frame_equals_offline(variant: str, stage2: bool) -> None:
    nets = make_nets(variant, stage2)
    images, Ts, ts = stream(20)
    est = estimator(nets)
    poses = est.run(images, Ts, ts)
    check_equal(poses, offline(nets, images, Ts, est.config))
    # the window is bounded: window + 1 poses however long the stream
    assert len(est._poses) == WINDOW + 1
    assert [p.status for p in poses[: WINDOW + 1]] == ["warming_up"] * (WINDOW - 1) + ["ok"] * 2
    assert all(p.valid == (p.status == "ok") for p in poses)
    assert poses[-1].mask is not None if nets.shape_net is not None else poses[-1].mask is None


def test_reset_starts_a_new_stream() -> None:
    nets = make_nets()
    images, Ts, ts = stream(12)
    est = estimator(nets)
    first = est.step(images[0], Ts[0], 0.0)
    est.run(images[1:], Ts[1:], ts[1:])
    est.reset()
    again = est.step(images[0], Ts[0], 0.0)  # timestamps may restart after reset()
    np.testing.assert_array_equal(first.keypoints_body_m, again.keypoints_body_m)
    assert again.window_frames == 1 and again.status == "warming_up"


@pytest.mark.parametrize("lost", ["nan", "none", "zeros"])
def test_tracking_loss_restarts_the_window(lost: str) -> None:
    nets = make_nets()
    images, Ts, ts = stream(20)
    bad = {"nan": np.full((4, 4), np.nan), "none": None, "zeros": np.zeros((4, 4))}[lost]
    est = estimator(nets, warmup_frames=3)
    poses = est.run(images[:8], Ts[:8], ts[:8])
    lost_pose = est.step(images[8], bad, float(ts[8]))
    assert lost_pose.status == "tracking_lost" and not lost_pose.valid
    assert (
        np.isnan(lost_pose.keypoints_body_m).all() and np.isnan(lost_pose.keypoints_world_m).all()
    )
    assert not lost_pose.in_view.any() and lost_pose.window_frames == 0
    after = est.run(images[9:], Ts[9:], ts[9:])
    assert [p.status for p in after[:4]] == ["warming_up", "warming_up", "ok", "ok"]
    assert [p.window_frames for p in after[:3]] == [1, 2, 3]
    # after the loss the estimates are those of a sequence that starts at frame 9
    check_equal(after, offline(nets, images[9:], Ts[9:], est.config))
    assert poses[-1].status == "ok"


def test_a_skipped_frame_restarts_the_window_as_a_gap() -> None:
    """``skip`` (a trajectory hole): an all-NaN pose with the caller's status; the next frame
    restarts the window as reset_gap even one period later."""
    nets = make_nets()
    images, Ts, ts = stream(16)
    est = estimator(nets, warmup_frames=2)
    est.run(images[:8], Ts[:8], ts[:8])
    hole = est.skip(float(ts[8]), "trajectory_gap")
    assert hole.status == "trajectory_gap" and not hole.valid
    assert np.isnan(hole.keypoints_world_m).all() and hole.window_frames == 0
    after = est.run(images[9:], Ts[9:], ts[9:])
    assert [p.status for p in after[:3]] == ["reset_gap", "ok", "ok"]
    check_equal(after, offline(nets, images[9:], Ts[9:], est.config))
    with pytest.raises(ValueError, match="not after"):
        est.skip(float(ts[3]))
    with pytest.raises(ValueError, match="status must be one of"):
        est.skip(100.0, "broken")


def test_jump_and_gap_restart_the_window() -> None:
    nets = make_nets()
    images, Ts, ts = stream(24)
    Ts = Ts.copy()
    Ts[10:, :3, 3] += (2.0, 0.0, 0.0)  # a 2 m relocalisation jump between frames 9 and 10
    est = estimator(nets, warmup_frames=2)
    poses = est.run(images[:16], Ts[:16], ts[:16])
    assert poses[9].status == "ok" and poses[10].status == "reset_jump"
    assert poses[11].status == "ok" and not poses[10].valid
    check_equal(poses[10:], offline(nets, images[10:16], Ts[10:16], est.config))
    # a turn of 90 degrees within one frame is a jump too
    T_turn = Ts[16].copy()
    T_turn[:3, :3] = yaw_matrix(math.pi / 2) @ Ts[15, :3, :3]
    assert est.step(images[16], T_turn, float(ts[16])).status == "reset_jump"
    # 3 frame periods without a frame (> 2): a gap
    est2 = estimator(nets, warmup_frames=2)
    ts_gap = ts.copy()
    ts_gap[12:] += 2.0 / 30.0
    poses = est2.run(images[:20], Ts[:20], ts_gap[:20])
    statuses = [p.status for p in poses]
    assert statuses[12] == "reset_gap" and statuses[11] == "ok" and statuses[13] == "ok"
    # 2 periods exactly (one dropped frame) is accepted as is
    est3 = estimator(nets, warmup_frames=2)
    ts_drop = ts.copy()
    ts_drop[12:] += 1.0 / 30.0
    assert [p.status for p in est3.run(images[:14], Ts[:14], ts_drop[:14])][12] == "ok"


def test_bad_inputs_raise_clear_errors() -> None:
    est = estimator(make_nets())
    images, Ts, _ = stream(2)
    img = images[0]
    with pytest.raises(ValueError, match=r"32x32 \(HxW\) but the run's camera is 64x64"):
        est.step(img[::2, ::2], Ts[0], 0.0)
    with pytest.raises(ValueError, match=r"\(H, W, 3\) RGB"):
        est.step(np.zeros((64, 64, 4), np.uint8), Ts[0], 0.0)
    with pytest.raises(ValueError, match="dtype must be uint8 or float"):
        est.step(img.astype(np.int32), Ts[0], 0.0)
    with pytest.raises(ValueError, match=r"in \[0, 1\], got \[0, 255\]"):
        est.step(img.astype(np.float32), Ts[0], 0.0)
    with pytest.raises(ValueError, match="non-finite"):
        est.step(np.full((64, 64, 3), np.nan, np.float32), Ts[0], 0.0)
    with pytest.raises(ValueError, match=r"T_world_cam must be \(4, 4\)"):
        est.step(img, Ts[0][:3], 0.0)
    est.step(img, Ts[0], 1.0)
    with pytest.raises(ValueError, match="is not after the previous"):
        est.step(img, Ts[1], 1.0)
    with pytest.raises(ValueError, match="finite"):
        est.step(img, Ts[1], float("nan"))
    # float input in [0, 1] equals the uint8 frame it came from
    a = estimator(make_nets()).step(img, Ts[0], 0.0)
    b = estimator(make_nets()).step(img.astype(np.float64) / 255.0, Ts[0], 0.0)
    np.testing.assert_allclose(a.keypoints_body_m, b.keypoints_body_m, atol=1e-6)
    with pytest.raises(ValueError, match="warmup_frames"):
        StreamConfig(warmup_frames=0)


@settings(max_examples=40, deadline=None)
@given(
    yaw=st.floats(-math.pi, math.pi),
    pitch=st.floats(-1.5, 1.5),
    roll=st.floats(-0.4, 0.4),
    body_yaw=st.floats(-math.pi, math.pi),
    x=st.floats(-5, 5),
    z=st.floats(-5, 5),
)
def test_repositioning_recovers_the_body_placement(
    yaw: float, pitch: float, roll: float, body_yaw: float, x: float, z: float
) -> None:
    """With the true head pose, repositioning puts every keypoint where it is in the world."""
    rng = np.random.default_rng(0)
    kp_body = rng.normal(scale=0.4, size=(17, 3))
    # camera in the body frame: looking along +z turned by yaw, pitched and rolled
    R_body_cam = yaw_matrix(yaw) @ np.diag([-1.0, -1.0, 1.0]) @ rot_x(pitch) @ rot_z(roll)
    p_body_cam = np.array([0.02, 0.6, 0.1])
    T_world_body = make_transform(yaw_matrix(body_yaw), np.array([x, 0.0, z]))
    T_world_cam = T_world_body @ make_transform(R_body_cam, p_body_cam)
    kp_world, T_est = reposition_to_world(kp_body, R_body_cam, p_body_cam, T_world_cam)
    np.testing.assert_allclose(T_est, T_world_body, atol=1e-9)
    np.testing.assert_allclose(kp_world, kp_body @ T_world_body[:3, :3].T + T_world_body[:3, 3])


def test_head_heading_reference_values() -> None:
    f, u = np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])
    assert head_heading(f, u) == 0.0
    assert head_heading(np.array([1.0, 0.0, 0.0]), u) == pytest.approx(math.pi / 2)
    # looking straight down or up, the heading comes from u
    assert head_heading(np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, 1.0])) == 0.0
    assert head_heading(np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, -1.0])) == 0.0
    R = yaw_matrix(0.7)
    assert head_heading(R @ [0.0, -0.6, 0.8], R @ [0.0, 0.8, 0.6]) == pytest.approx(0.7)
