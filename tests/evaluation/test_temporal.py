"""Temporal metrics against closed forms (constant velocity, a known quadratic and cubic),
sequence boundaries and gaps, and the temporal rows of the eval table and ``results.json`` (on a
tiny built dataset, with the truth and a shifted truth as predictors)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from egopose.data import SyntheticDataset
from egopose.evaluation.ground_truth import ground_truth
from egopose.evaluation.prediction import Prediction, frame_runs
from egopose.evaluation.table import (
    PAPER_ROWS,
    TEMPORAL_ROWS,
    evaluate,
    format_table,
    format_temporal_table,
    results_markdown,
)
from egopose.evaluation.temporal import (
    acceleration_error_cm,
    consecutive_runs,
    finite_difference,
    jitter_cm,
    temporal_errors,
    temporal_summary,
)


def track(values: np.ndarray) -> np.ndarray:
    """``(n,)`` metres → ``(n, 17, 3)``: every keypoint moves by ``values`` along x."""
    out = np.zeros((len(values), 17, 3))
    out[:, :, 0] = values[:, None]
    return out


def test_constant_velocity_has_no_acceleration_and_no_jitter() -> None:
    t = np.arange(10.0)
    x = track(0.3 + 0.02 * t)
    x[:, 5, 2] += 0.01 * t  # another direction, another speed
    run = consecutive_runs(np.zeros(10, np.int64), np.arange(10))
    assert np.allclose(jitter_cm(x, run), 0.0)
    still = track(np.zeros(10))
    assert np.allclose(acceleration_error_cm(x, still, run), 0.0)
    assert len(jitter_cm(x, run)) == 7 and len(acceleration_error_cm(x, still, run)) == 8


def test_known_quadratic_and_cubic() -> None:
    t = np.arange(8.0)
    # x = c t² (metres): second difference 2c per frame², third difference 0.
    quad = track(0.01 * t**2)
    run = [np.arange(8)]
    acc = acceleration_error_cm(quad, track(np.zeros(8)), run)
    assert np.allclose(acc, 2.0)  # 2 · 0.01 m = 2 cm/frame²
    assert np.allclose(jitter_cm(quad, run), 0.0)
    # Against a truth with acceleration 2·0.004: the error is the difference, 1.2 cm/frame².
    assert np.allclose(acceleration_error_cm(quad, track(0.004 * t**2), run), 1.2)
    # x = c t³: third difference 6c; jitter is the mean norm over keypoints.
    cubic = track(0.001 * t**3)
    cubic[:, :8, 0] *= -1  # the sign does not matter for a norm
    assert np.allclose(jitter_cm(cubic, run), 0.6)
    assert np.allclose(finite_difference(np.array([0.0, 1, 8, 27]), 3), [6.0])
    with pytest.raises(ValueError, match="order must be 2 or 3"):
        finite_difference(np.zeros(5), 1)


def test_runs_respect_sequence_boundaries_and_gaps() -> None:
    seq = np.array([1, 0, 0, 0, 1, 1, 0, 0])
    frame = np.array([0, 2, 0, 1, 1, 2, 5, 6])
    runs = consecutive_runs(seq, frame)
    assert [r.tolist() for r in runs] == [[2, 3, 1], [6, 7], [0, 4, 5]]
    # A jump between two sequences is never differenced: two linear runs stay jitter- and
    # acceleration-free although the concatenation is not linear.
    x = track(np.array([0.0, 0.1, 0.2, 0.3, 5.0, 5.1, 5.2, 5.3]))
    two = consecutive_runs(np.repeat([0, 1], 4), np.tile(np.arange(4), 2))
    assert np.allclose(jitter_cm(x, two), 0.0) and len(jitter_cm(x, two)) == 2
    assert np.allclose(acceleration_error_cm(x, np.zeros_like(x), two), 0.0)
    assert len(jitter_cm(x, [np.arange(8)])) == 5 and jitter_cm(x, [np.arange(8)]).max() > 100
    # Runs shorter than 3 (4) frames give no acceleration (jitter) terms: None in the summary.
    short = consecutive_runs(np.zeros(4, np.int64), np.array([0, 1, 3, 4]))
    s = temporal_summary(temporal_errors(x[:4], x[:4], short))
    assert s["accel_error_cm"] == {"mean": None, "std": None} and s["jitter_ratio"] is None


def test_summary_ratio() -> None:
    t = np.arange(12.0)
    rng = np.random.default_rng(0)
    gt = track(0.001 * t**3)
    pred = gt + rng.normal(0, 0.01, gt.shape)
    runs = [np.arange(12)]
    s = temporal_summary(temporal_errors(pred, gt, runs))
    assert s["jitter_ratio"] == pytest.approx(s["jitter_cm"]["mean"] / 0.6)
    assert s["accel_error_cm"]["mean"] > 0 and s["accel_error_cm"]["std"] > 0


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from egopose.synthesis.config import SynthConfig
    from egopose.synthesis.dataset import build_dataset

    root = tmp_path_factory.mktemp("temporal") / "ds"
    cfg = SynthConfig(image_size=32, max_frames_per_sequence=12, seed=1)
    build_dataset(["procedural:2"], root, cfg, progress=False)
    return root


class Truth:
    """The true pose, shifted by ``offset_m`` from the ``shift_from``-th frame of each sequence
    on (a step: one acceleration term of each side of the step is off)."""

    def __init__(self, name: str, offset_m: float = 0.0, shift_from: int = 10**9) -> None:
        self.name, self.offset_m, self.shift_from = name, offset_m, shift_from

    def predict(self, dataset: SyntheticDataset, indices: np.ndarray) -> Prediction:
        gt = ground_truth(dataset, indices)
        kp = gt.keypoints.copy()
        local = (
            indices
            - np.asarray(dataset._starts)[
                np.searchsorted(dataset._starts, indices, side="right") - 1
            ]
        )
        kp[local >= self.shift_from, :, 1] += self.offset_m
        return Prediction(kp, gt.f, gt.u)


def test_eval_results_and_tables_have_the_temporal_rows(small_dataset: Path) -> None:
    ds = SyntheticDataset(str(small_dataset), "all", fields=())
    idx = np.arange(len(ds))
    results, _, _ = evaluate(ds, idx, [Truth("Truth"), Truth("Step", 0.05, 6)])
    lengths = [len(r) for r in frame_runs(ds, idx)]
    assert lengths == [int(r["frames"]) for r in ds.records]
    info = results["dataset"]["temporal"]
    assert info["runs"] == 2 and info["accel_terms"] == sum(n - 2 for n in lengths)
    assert info["jitter_terms"] == sum(n - 3 for n in lengths)
    truth, step = results["methods"]["Truth"], results["methods"]["Step"]
    assert truth["accel_error_cm"] == {"mean": 0.0, "std": 0.0}
    assert truth["jitter_ratio"] == pytest.approx(1.0)
    assert truth["jitter_cm"]["mean"] == pytest.approx(info["gt_jitter_cm"]["mean"])
    # The 5 cm step at frame 6 of each sequence: second differences at frames 5 and 6 are off
    # by 5 cm each (of 10 terms per 12-frame sequence).
    assert step["accel_error_cm"]["mean"] == pytest.approx(5.0 * 2 * 2 / info["accel_terms"])

    table = format_table(results)
    assert [line.split()[0] for line in table.splitlines()[1:]] == ["Keypoints", "Head", "Head"]
    assert len(table.splitlines()) == 1 + len(PAPER_ROWS)  # Table 1 keeps the paper's rows
    temporal = format_temporal_table(results).splitlines()
    assert temporal[0].split() == ["Truth", "Step"]
    labels = [label for label, _ in TEMPORAL_ROWS]
    assert [line[: len(lab)] for line, lab in zip(temporal[1:], labels, strict=True)] == labels
    assert temporal[1].split()[2:4] == ["0.000", "(0.000)"]
    assert temporal[3].split()[-2] == "1.00"
    md = results_markdown(results)
    assert "## Temporal" in md and "| Accel error | 0.000 (0.000) |" in md

    # Evenly spaced frames (every other one) are never consecutive: no terms, "–" cells.
    sparse, _, _ = evaluate(ds, idx[::2], [Truth("Truth")])
    assert sparse["dataset"]["temporal"]["accel_terms"] == 0
    assert sparse["methods"]["Truth"]["accel_error_cm"]["mean"] is None
    assert "–" in format_temporal_table(sparse).splitlines()[1]
