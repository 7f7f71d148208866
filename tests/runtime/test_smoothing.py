"""The One-Euro smoother: hand-computed steps, causality, reset, jitter on a noisy sine; the
one-frame lookahead (centred step) by hand and on the sine; the streaming estimator applies
both to its raw estimates, returns each pose one call later with the lookahead, and restarts
them with the window; the smoothed benchmark method (``egopose eval --smooth``) predicts once
and smooths per run."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from egopose.camera import FisheyeCamera
from egopose.data import SyntheticDataset
from egopose.evaluation.prediction import Prediction
from egopose.evaluation.temporal import jitter_cm
from egopose.models import ModelConfig, ShapeNet, Stage1, Stage2
from egopose.runs.networks import RunNetworks
from egopose.runtime.backends import TorchNetworks
from egopose.runtime.latency import synthetic_stream
from egopose.runtime.smoothed_predictor import MemoPredictor, SmoothedPredictor
from egopose.runtime.smoothing import (
    Lookahead,
    OneEuroFilter,
    PoseSmoother,
    SmoothingConfig,
    centred_step,
    smooth_track,
)
from egopose.runtime.stream_config import StreamConfig
from egopose.runtime.streaming import StreamingEstimator

pytestmark = pytest.mark.usefixtures("one_torch_thread")
TWO_PI = 2.0 * math.pi


def test_one_euro_matches_hand_computed_steps() -> None:
    # Cutoffs of 1/(2π) Hz at Δt = 1 s give α = r/(r+1) with r = 2π·fc·Δt = 1: α = 1/2.
    flat = OneEuroFilter(
        SmoothingConfig(min_cutoff_hz=1 / TWO_PI, beta=0.0, d_cutoff_hz=1 / TWO_PI)
    )
    assert [float(flat.filter(np.array(x), float(t))) for t, x in enumerate([0.0, 2.0, 2.0])] == [
        0.0, 1.0, 1.5,
    ]  # fmt: skip
    # With beta = 2/(2π): t=1: ẋ = 2, ẋ̂ = 1, fc = 3/(2π), α = 3/4 → 1.5;
    # t=2: ẋ = (2 - 1.5) = 0.5, ẋ̂ = 0.75, fc = 2.5/(2π), α = 5/7 → 10/7 + 3/7 = 13/7.
    f = OneEuroFilter(SmoothingConfig(min_cutoff_hz=1 / TWO_PI, beta=2 / TWO_PI,
                                      d_cutoff_hz=1 / TWO_PI))  # fmt: skip
    out = [float(f.filter(np.array(x), float(t))) for t, x in enumerate([0.0, 2.0, 2.0])]
    assert out == pytest.approx([0.0, 1.5, 13 / 7])
    # Time steps of another length: α follows Δt (a 2 s step at fc = 1/(2π): r = 2, α = 2/3).
    g = OneEuroFilter(SmoothingConfig(min_cutoff_hz=1 / TWO_PI, beta=0.0))
    g.filter(np.array([0.0]), 0.0)
    assert g.filter(np.array([3.0]), 2.0) == pytest.approx([2.0])
    with pytest.raises(ValueError, match="not after"):
        g.filter(np.array([1.0]), 2.0)
    with pytest.raises(ValueError, match="shape"):
        g.filter(np.zeros(2), 3.0)
    with pytest.raises(ValueError, match="min_cutoff_hz must be positive"):
        SmoothingConfig(min_cutoff_hz=0.0)
    with pytest.raises(ValueError, match="beta must be >= 0"):
        SmoothingConfig(beta=-1.0)


def test_one_euro_is_causal_and_resets() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(30, 4))
    y = x.copy()
    y[15:] += 10.0 * rng.normal(size=(15, 4))  # other future inputs
    cfg = SmoothingConfig()
    fx, fy = OneEuroFilter(cfg), OneEuroFilter(cfg)
    ox = np.stack([fx.filter(v, k / 30) for k, v in enumerate(x)])
    oy = np.stack([fy.filter(v, k / 30) for k, v in enumerate(y)])
    np.testing.assert_array_equal(ox[:15], oy[:15])  # the output up to t never sees t + 1
    assert np.abs(ox[15:] - oy[15:]).max() > 1.0
    # After reset() the filter is a fresh one (times may start over): the first sample
    # passes, the next ones match.
    fx.reset()
    fresh = OneEuroFilter(cfg)
    for k in range(5):
        np.testing.assert_array_equal(fx.filter(y[k], k / 30), fresh.filter(y[k], k / 30))
    np.testing.assert_array_equal(OneEuroFilter(cfg).filter(y[3], 0.0), y[3])


def test_smoothing_a_noisy_sine_cuts_jitter_and_keeps_it_close() -> None:
    fps, n = 30.0, 240
    t = np.arange(n) / fps
    truth = np.zeros((n, 17, 3))
    truth[:, :, 0] = 0.2 * np.sin(TWO_PI * 0.5 * t)[:, None]  # a slow 0.5 Hz, 20 cm swing
    rng = np.random.default_rng(1)
    noisy = truth + rng.normal(0, 0.005, truth.shape)
    f = np.tile([0.0, 0.0, 2.0], (n, 1)) + rng.normal(0, 0.02, (n, 3))
    u = np.tile([0.0, 1.0, 0.0], (n, 1))
    # A fast-adapting setting (the default, 1 / 3 / 1, is tuned on the shipped model, whose
    # noise is far larger than this sine's 5 mm; here it would lag more than it removes).
    config = SmoothingConfig(min_cutoff_hz=1.0, beta=20.0, d_cutoff_hz=3.0, latency_frames=0)
    kp, fs, us = smooth_track(noisy, f, u, fps, config)
    run = [np.arange(n)]
    assert jitter_cm(kp, run).mean() < 0.5 * jitter_cm(noisy, run).mean()
    err = lambda a: np.linalg.norm(a - truth, axis=-1).mean()  # noqa: E731
    assert err(kp) < err(noisy)  # the noise removed outweighs the lag at this speed
    np.testing.assert_allclose(np.linalg.norm(fs, axis=1), 1.0)  # re-normalised
    np.testing.assert_allclose(us, u)  # a constant unit vector passes unchanged
    np.testing.assert_array_equal(kp[0], noisy[0])
    # One frame of lookahead: the centred step over the One-Euro track cuts the jitter at
    # least 3 times more and removes more noise than it adds lag.
    ahead = SmoothingConfig(min_cutoff_hz=1.0, beta=20.0, d_cutoff_hz=3.0, latency_frames=1)
    kp1, fs1, us1 = smooth_track(noisy, f, u, fps, ahead)
    assert jitter_cm(kp1, run).mean() < jitter_cm(kp, run).mean() / 3
    assert err(kp1) < err(kp)
    np.testing.assert_allclose(kp1[1:-1], (kp[:-2] + 2 * kp[1:-1] + kp[2:]) / 4)
    np.testing.assert_allclose(kp1[0], (3 * kp[0] + kp[1]) / 4)  # an end repeats itself
    np.testing.assert_allclose(np.linalg.norm(fs1, axis=1), 1.0)
    np.testing.assert_allclose(us1, u)


def test_lookahead_holds_one_frame_and_keeps_the_order() -> None:
    x = [np.array([0.0, 4.0]), np.array([8.0, 0.0]), np.array([4.0, 4.0])]
    np.testing.assert_allclose(centred_step(x[0], x[1], x[2]), [5.0, 2.0])
    np.testing.assert_allclose(centred_step(None, x[1], None), x[1])
    look = Lookahead()
    assert look.push("a", x[0], False) is None and look.holding
    a = look.push("b", x[1], True)
    assert a is not None and a[0] == "a"
    np.testing.assert_allclose(a[1], (3 * x[0] + x[1]) / 4)  # the run starts at "a"
    b = look.push("lost", None, False)  # a frame without an estimate ends the run
    assert b is not None and b[0] == "b"
    np.testing.assert_allclose(b[1], (x[0] + 3 * x[1]) / 4)
    assert look.push("d", x[2], False) == ("lost", None)
    e = look.push("e", x[0], False)  # a restart: "d" is finished alone
    assert e is not None and e[0] == "d"
    np.testing.assert_allclose(e[1], x[2])
    f = look.flush()
    assert f is not None and f[0] == "e"
    np.testing.assert_allclose(f[1], x[0])
    assert look.flush() is None and not look.holding
    look.push("g", x[0], False)
    look.reset()
    assert look.flush() is None
    for bad in (2, True):  # (a float is the runtime type check's, under the tests)
        with pytest.raises(ValueError, match="latency_frames"):
            SmoothingConfig(latency_frames=bad)


def make_nets() -> RunNetworks:
    torch.manual_seed(0)
    cfg = ModelConfig.preset("cpu", image_size=32, mask_size=16, mhi_window=4, volume_size=9)
    s2 = Stage2(cfg)
    torch.nn.init.normal_(s2.regressor[-1].weight, std=0.05)
    mods = (ShapeNet(cfg), Stage1(cfg), s2)
    for m in mods:
        m.eval().requires_grad_(False)
    return RunNetworks(
        run_dir=Path("."), stage="stage2", cfg1=cfg, shape_net=mods[0], stage1=mods[1],
        stage2=mods[2], camera=FisheyeCamera.from_fov(64, 64, 180.0),
        head_to_camera_m=(0.0, 0.04, 0.085),
    )  # fmt: skip


def test_streaming_estimator_smooths_its_raw_estimates() -> None:
    nets = make_nets()
    images, Ts, ts = synthetic_stream(nets.camera, 10, seed=0)
    cfg = SmoothingConfig(latency_frames=0)
    raw = StreamingEstimator(nets, TorchNetworks(nets), StreamConfig(warmup_frames=2))
    smooth = StreamingEstimator(
        nets, TorchNetworks(nets), StreamConfig(warmup_frames=2, smoothing=cfg)
    )
    raw_poses = raw.run(images, Ts, ts)
    poses = smooth.run(images, Ts, ts)
    ref = PoseSmoother(cfg)
    for r, p, t in zip(raw_poses, poses, ts, strict=True):
        kp, f, u, _ = ref(float(t), r.keypoints_body_m, r.f_body, r.u_body)
        np.testing.assert_allclose(p.keypoints_body_m, kp, atol=1e-9)
        np.testing.assert_allclose(p.f_body, f, atol=1e-9)
        u_perp = u - (u @ f) * f  # the estimator keeps u orthogonal to f
        np.testing.assert_allclose(p.u_body, u_perp / np.linalg.norm(u_perp), atol=1e-9)
        assert abs(p.u_body @ p.f_body) < 1e-9
    np.testing.assert_array_equal(poses[0].keypoints_body_m, raw_poses[0].keypoints_body_m)
    assert np.abs(poses[-1].keypoints_body_m - raw_poses[-1].keypoints_body_m).max() > 1e-6
    assert "smooth" in smooth.last_timings_s and "smooth" not in raw.last_timings_s
    # reset() and a tracking loss restart the smoother: the next estimate is the raw one.
    smooth.reset()
    again = smooth.step(images[5], Ts[5], 0.0)
    raw.reset()
    np.testing.assert_allclose(
        again.keypoints_body_m, raw.step(images[5], Ts[5], 0.0).keypoints_body_m, atol=1e-12
    )
    smooth.step(images[6], None, 0.1)
    after = smooth.step(images[7], Ts[7], 0.2)
    raw.step(images[6], None, 0.1)
    np.testing.assert_allclose(
        after.keypoints_body_m, raw.step(images[7], Ts[7], 0.2).keypoints_body_m, atol=1e-12
    )


class Counting:
    """A predictor of a fixed track that counts its calls."""

    name = "Fixed"

    def __init__(self, pred: Prediction) -> None:
        self.pred, self.calls = pred, 0

    def predict(self, dataset: SyntheticDataset, indices: np.ndarray) -> Prediction:
        self.calls += 1
        return Prediction(*(a[indices] for a in (self.pred.keypoints, self.pred.f, self.pred.u)))


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from egopose.synthesis.config import SynthConfig
    from egopose.synthesis.dataset import build_dataset

    root = tmp_path_factory.mktemp("smoothing") / "ds"
    cfg = SynthConfig(image_size=32, max_frames_per_sequence=12, seed=1)
    build_dataset(["procedural:2"], root, cfg, progress=False)
    return root


def test_smoothed_predictor_smooths_each_run_and_shares_one_pass(small_dataset: Path) -> None:
    ds = SyntheticDataset(str(small_dataset), "all", fields=())
    n = len(ds)
    rng = np.random.default_rng(2)
    track = Prediction(
        rng.normal(size=(n, 17, 3)), rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    )
    inner = Counting(track)
    memo = MemoPredictor(inner)
    cfg = SmoothingConfig(latency_frames=0)
    smoothed = SmoothedPredictor(memo, cfg)
    assert smoothed.name == "Fixed+smooth"
    assert smoothed.source()["smoothing"] == {"filter": "one_euro", **vars(cfg)}
    idx = np.arange(n)
    raw = memo.predict(ds, idx)
    out = smoothed.predict(ds, idx)
    assert inner.calls == 1  # the raw column and the smoothed one: one pass
    starts = list(ds._starts)
    for a, b in zip(starts[:-1], starts[1:], strict=True):  # each sequence from a fresh filter
        kp, f, u = smooth_track(raw.keypoints[a:b], raw.f[a:b], raw.u[a:b], ds.fps, cfg)
        np.testing.assert_allclose(out.keypoints[a:b], kp)
        np.testing.assert_allclose(out.f[a:b], f)
        np.testing.assert_array_equal(out.keypoints[a], raw.keypoints[a])
    # Frames with no scored neighbour pass unchanged (a run of one).
    sparse = smoothed.predict(ds, idx[::2])
    np.testing.assert_array_equal(sparse.keypoints, raw.keypoints[::2])


def test_streaming_with_lookahead_returns_each_pose_one_call_later() -> None:
    nets = make_nets()
    images, Ts, ts = synthetic_stream(nets.camera, 10, seed=3)
    cfg = SmoothingConfig()
    assert cfg.latency_frames == 1  # the default
    raw = StreamingEstimator(nets, TorchNetworks(nets), StreamConfig(warmup_frames=2))
    est = StreamingEstimator(
        nets, TorchNetworks(nets), StreamConfig(warmup_frames=2, smoothing=cfg)
    )
    assert est.latency_frames == 1 and raw.latency_frames == 0
    raw_poses = raw.run(images, Ts, ts)
    assert est.step(images[0], Ts[0], float(ts[0])) is None  # nothing to return yet
    first = est.step(images[1], Ts[1], float(ts[1]))
    assert first is not None and first.timestamp_s == float(ts[0])
    est.reset()
    poses = est.run(images, Ts, ts)
    assert [p.timestamp_s for p in poses] == [float(t) for t in ts]  # one per frame, in order
    assert est.flush() is None
    kp = np.stack([r.keypoints_body_m for r in raw_poses])
    f = np.stack([r.f_body for r in raw_poses])
    u = np.stack([r.u_body for r in raw_poses])
    kp_s, f_s, u_s = smooth_track(kp, f, u, 1.0 / float(ts[1] - ts[0]), cfg)
    for k, p in enumerate(poses):
        np.testing.assert_allclose(p.keypoints_body_m, kp_s[k], atol=1e-9)
        np.testing.assert_allclose(p.f_body, f_s[k], atol=1e-9)
        u_perp = u_s[k] - (u_s[k] @ f_s[k]) * f_s[k]
        np.testing.assert_allclose(p.u_body, u_perp / np.linalg.norm(u_perp), atol=1e-9)
        assert p.status == raw_poses[k].status and p.window_frames == raw_poses[k].window_frames
        np.testing.assert_array_equal(p.mask, raw_poses[k].mask)
    # A lost frame keeps its place and ends the run on both sides.
    est.reset()
    lost = [None if k == 4 else T for k, T in enumerate(Ts)]
    out = est.run(images, lost, ts)
    assert len(out) == len(ts) and out[4].status == "tracking_lost"
    assert np.isnan(out[4].keypoints_body_m).all() and out[5].window_frames == 1
    raw.reset()
    before = raw.run(images[:4], Ts[:4], ts[:4])
    kb = np.stack([r.keypoints_body_m for r in before])
    ref, _, _ = smooth_track(kb, np.stack([r.f_body for r in before]),
                             np.stack([r.u_body for r in before]), 30.0, cfg)  # fmt: skip
    np.testing.assert_allclose(out[3].keypoints_body_m, ref[3], atol=1e-9)  # finished alone
    # The held frame keeps its own camera pose when the caller reuses one buffer.
    est.reset()
    buf = np.array(Ts[0])
    assert est.step(images[0], buf, float(ts[0])) is None
    buf[:] = Ts[1]
    held_pose = est.step(images[1], buf, float(ts[1]))
    assert held_pose is not None
    np.testing.assert_allclose(held_pose.keypoints_world_m, poses[0].keypoints_world_m, atol=1e-6)
    # run(flush=False) keeps the last frame for the next chunk.
    est.reset()
    assert len(est.run(images[:3], Ts[:3], ts[:3], flush=False)) == 2
    rest = est.run(images[3:], Ts[3:], ts[3:])
    assert [p.timestamp_s for p in rest] == [float(t) for t in ts[2:]]
    # skip() frames come out in order too.
    est.reset()
    assert est.step(images[0], Ts[0], 0.0) is None
    held = est.skip(0.1)
    assert held is not None and held.timestamp_s == 0.0
    tail = est.flush()
    assert tail is not None and tail.status == "trajectory_gap" and tail.timestamp_s == 0.1
