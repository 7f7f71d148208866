"""One model-input builder: the evaluation predictor (:class:`RunPredictor`, batched over a
dataset sequence) and the streaming estimator (frame by frame, from the sequence's images and
camera poses) give the same keypoints and head vectors, for a stage-1 and a stage-2 run trained by
the CLI (shape → stage 1 → stage 2)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from egopose.data import SyntheticDataset
from egopose.evaluation.run_predictor import RunPredictor
from egopose.features import gravity_in_camera
from egopose.runs.inputs import stage1_camera
from egopose.runtime.stream_config import StreamConfig
from egopose.runtime.streaming import StreamingEstimator
from egopose.training.data import FramePool

pytestmark = pytest.mark.usefixtures("one_torch_thread")
TOL = 1e-5


def _stream(dataset: SyntheticDataset, s: int) -> tuple[np.ndarray, np.ndarray, StreamConfig]:
    """The images (uint8, as the dataset stores them) and camera poses of sequence ``s``, and the
    stream settings the dataset's motion history was computed with."""
    seq = dataset.sequence(s)
    rec = dataset.records[s]
    pool = FramePool(dataset, [rec["id"]], fields=("rgb",), window=None, name="parity")
    images = pool.rgb_frames(np.arange(len(pool)))
    Ts = np.asarray(seq["Ts_world_cam"], np.float64)
    config = StreamConfig(
        fps=float(seq.meta["fps"]),
        height_m=float(seq.meta["height_m"]),
        standing_cam_height_m=float(seq.meta["standing_cam_height_m"]),
    )
    return images, Ts, config


@pytest.mark.parametrize("stage", ["stage1", "stage2", "stage1_attitude", "stage2_attitude"])
def test_predictor_and_streaming_agree_frame_by_frame(
    tiny_dataset: Path, runs: dict, stage: str
) -> None:
    dataset = SyntheticDataset(str(tiny_dataset), "test", fields=())
    s = 0
    start, stop = dataset._starts[s], dataset._starts[s + 1]
    offline = RunPredictor(runs[stage]).predict(dataset, np.arange(start, stop))

    images, Ts, config = _stream(dataset, s)
    est = StreamingEstimator.from_run(runs[stage], config=config)
    poses = est.run(images, Ts, np.arange(len(Ts)) / config.fps)
    assert len(poses) == len(offline) == stop - start
    assert all(p.status != "tracking_lost" for p in poses)

    # The predictor's head vectors are stage 1's raw f, u; the estimator's are the camera axes
    # made from them (unit, orthogonal): compare the same thing.
    kp = torch.from_numpy(offline.keypoints)
    R, _ = stage1_camera(kp, torch.from_numpy(offline.f), torch.from_numpy(offline.u),
                         est.nets.head_to_camera_m)  # fmt: skip
    diffs = {
        "keypoints": np.abs(np.stack([p.keypoints_body_m for p in poses]) - offline.keypoints),
        "f": np.abs(np.stack([p.f_body for p in poses]) - R[..., 2].numpy()),
        "u": np.abs(np.stack([p.u_body for p in poses]) + R[..., 1].numpy()),
    }
    worst = {k: float(v.max()) for k, v in diffs.items()}
    print(f"{stage}: max abs diff {worst}")
    assert max(worst.values()) <= TOL, worst
    if "attitude" in stage:  # trained with --attitude-snap: the camera's heights are gravity's
        assert est.cfg1.attitude_snap
        g = gravity_in_camera(Ts)
        f = np.stack([p.f_body for p in poses])
        u = np.stack([p.u_body for p in poses])
        assert float(np.abs(f[:, 1] + g[:, 2]).max()) < 1e-5
        assert float(np.abs(u[:, 1] - g[:, 1]).max()) < 1e-5


@pytest.mark.parametrize("run", ["stage1", "stage1_attitude"])
def test_stream_start_gets_the_datasets_padded_motion_windows(
    tiny_dataset: Path, runs: dict, run: str
) -> None:
    """The tiny dataset's 24-frame sequences are shorter than the 30-frame window: every frame's
    window starts before the sequence. The streaming estimator, from the start of a stream and
    again after a reset, feeds stage 1 the windows the dataset gives training and evaluation
    (the standing-still padding of :func:`egopose.features.mhi_windows`)."""
    dataset = SyntheticDataset(str(tiny_dataset), "test", fields=())
    images, Ts, config = _stream(dataset, 0)
    est = StreamingEstimator.from_run(runs[run], config=config)
    attitude = est.cfg1.has_attitude
    pool = FramePool(
        dataset, [dataset.records[0]["id"]], window=est.window, name="parity", attitude=attitude
    )
    assert pool.motion is not None and len(pool) == len(Ts) < est.window
    assert pool.motion.shape[1] == (16 if attitude else 13)
    first = np.asarray(dataset.sequence(0)["mhi"], np.float64)[0]  # the first frame's column
    if attitude:  # the padding repeats the first frame's attitude too
        first = np.concatenate([first, gravity_in_camera(Ts[0])])
    for restart in range(2):
        est.reset()
        worst = 0.0
        for t in range(len(Ts)):
            est.step(images[t], Ts[t], t / config.fps)
            window = est.current_mhi()
            worst = max(worst, float(np.abs(window - pool.motion[t]).max()))
            pad = est.window - 1 - t
            np.testing.assert_allclose(window[:, :pad], np.tile(first[:, None], (1, pad)), atol=TOL)
        print(f"stream start {restart}: max abs diff of the motion windows {worst:.2e}")
        assert worst <= TOL
    assert float(np.abs(pool.motion[-1][9:12]).max()) > 1e-3  # the windows hold motion
