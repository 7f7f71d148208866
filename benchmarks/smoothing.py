"""The streaming smoother's settings measured on held-out data (issue #14, item 3).

For each ``--runs`` (a ``stage1`` or ``stage2`` run folder, ``RUN`` or ``NAME=RUN``) the run
predicts every frame of the test side's sequences (``--max-sequences`` of them, evenly spread over
the test side; at most the first ``--max-frames-per-sequence`` frames of each), whole sequences in
order, as ``egopose eval`` does (:class:`egopose.evaluation.run_predictor.RunPredictor`: a frame's
estimate does not depend on the batch). The raw estimates are then passed through the One-Euro
smoother (:func:`egopose.runtime.smoothing.smooth_track`, what ``StreamingEstimator`` applies frame
by frame), alone (``latency_frames`` 0) and followed by the centred step of one frame of lookahead
(``latency_frames`` 1), for every ``(min_cutoff_hz, beta, d_cutoff_hz, latency_frames)`` of the
grid (:class:`~egopose.runtime.smoothed_predictor.SmoothedPredictor`, as ``egopose eval
--smooth``), from a fresh filter at each sequence's first frame, at the dataset's frame rate. Every
setting is scored by the evaluation's code: keypoint error (cm) and Head V1/V2 (degrees)
(:mod:`egopose.evaluation.metrics`), acceleration error (cm/frame²) and jitter (cm/frame³) with its
ratio to the truth's own jitter (:mod:`egopose.evaluation.temporal`).

``--noisy-truth SIGMA_CM`` (repeatable) adds a surrogate method, ``Truth+noise(σ)``: the true
keypoints plus independent Gaussian noise of ``σ`` cm per coordinate and frame, the true head
vectors plus ``--noisy-truth-head-deg`` (in radians per component) of the same kind (seeded). It
has the truth's motion and a known frame-to-frame noise: the case the smoother is for, which a
barely trained run does not show (a run trained for a few steps predicts a nearly constant pose,
whose jitter is far below the truth's).

Issue #14's targets, marked per setting (:data:`TARGETS`): jitter ≤ 1.5 × the truth's, the
acceleration error at least 30 % below the raw estimate's, and at most 0.2 cm of keypoint error
added. The suggested setting is the one meeting all three with the lowest keypoint error (or,
when none does, the one meeting most, then with the lowest acceleration error); across all
methods, the setting meeting all targets for the most methods, then with the lowest mean
keypoint cost.

Run (prints the table, writes ``benchmarks/results/smoothing.json``)::

    python benchmarks/smoothing.py --data DATASET --runs FullModel=runs/stage2 --max-sequences 4
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from egopose.atomic import write_json_atomic
from egopose.data import SyntheticDataset
from egopose.evaluation.ground_truth import ground_truth
from egopose.evaluation.metrics import angle_deg, mpjpe_cm
from egopose.evaluation.prediction import Prediction, Predictor, frame_runs
from egopose.evaluation.run_predictor import RunPredictor
from egopose.evaluation.temporal import temporal_errors, temporal_summary
from egopose.runs import CheckpointError
from egopose.runs.pretrained import resolve_run
from egopose.runtime.smoothed_predictor import MemoPredictor, SmoothedPredictor
from egopose.runtime.smoothing import SmoothingConfig

TARGETS: dict[str, dict[str, Any]] = {
    "jitter_ratio": {"op": "<=", "value": 1.5, "label": "jitter <= 1.5x truth"},
    "accel_change_percent": {"op": "<=", "value": -30.0, "label": "accel error -30 %"},
    "keypoint_cost_cm": {"op": "<=", "value": 0.2, "label": "keypoint cost <= 0.2 cm"},
}
"""Issue #14's targets for a smoothed setting against the raw estimate."""


class Fixed:
    """A :class:`Predictor` answering stored estimates for the frames ``indices``."""

    def __init__(self, name: str, pred: Prediction, indices: np.ndarray) -> None:
        self.name, self._pred, self._idx = name, pred, indices

    def predict(self, dataset: SyntheticDataset, indices: np.ndarray) -> Prediction:
        if not np.array_equal(indices, self._idx):
            raise ValueError(f"{self.name}: estimates stored for other frames")
        return self._pred


def sequence_indices(
    dataset: SyntheticDataset, max_sequences: int | None, max_frames: int | None
) -> np.ndarray:
    """Flat indices of the first ``max_frames`` frames of ``max_sequences`` sequences evenly
    spread over the dataset side (all when ``None``), in sequence order."""
    n = dataset.num_sequences
    chosen = np.arange(n)
    if max_sequences is not None and max_sequences < n:
        chosen = np.unique(np.linspace(0, n - 1, max_sequences).round().astype(np.int64))
    starts = np.asarray(dataset._starts)
    parts = []
    for s in chosen:
        frames = int(dataset.records[s]["frames"])
        parts.append(starts[s] + np.arange(min(frames, max_frames or frames)))
    return np.concatenate(parts)


def score(pred: Prediction, gt: Any, runs: Sequence[np.ndarray]) -> dict[str, Any]:
    """The keypoint and head errors (means) and the temporal metrics of one estimate."""
    t = temporal_summary(temporal_errors(pred.keypoints, gt.keypoints, runs))
    return {
        "keypoints_cm": float(mpjpe_cm(pred.keypoints, gt.keypoints).mean()),
        "head_f_deg": float(angle_deg(pred.f, gt.f).mean()),
        "head_u_deg": float(angle_deg(pred.u, gt.u).mean()),
        "accel_error_cm": t["accel_error_cm"]["mean"],
        "jitter_cm": t["jitter_cm"]["mean"],
        "jitter_ratio": t["jitter_ratio"],
    }


def mark(row: dict[str, Any], raw: dict[str, Any]) -> dict[str, Any]:
    """``row`` with its change against ``raw`` and which targets it meets."""
    out = dict(row)
    out["keypoint_cost_cm"] = row["keypoints_cm"] - raw["keypoints_cm"]
    base = raw["accel_error_cm"]
    out["accel_change_percent"] = (
        None if not base or row["accel_error_cm"] is None
        else 100.0 * (row["accel_error_cm"] - base) / base
    )  # fmt: skip
    out["targets"] = {k: out[k] is not None and out[k] <= t["value"] for k, t in TARGETS.items()}
    return out


def suggest(settings: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The setting meeting all targets with the lowest keypoint error; else, among those within
    the keypoint cost, the one with the lowest jitter; else the one with the lowest cost."""
    if not settings:
        return None
    full = [s for s in settings if all(s["targets"].values())]
    if full:
        return min(full, key=lambda s: s["keypoints_cm"])
    cheap = [s for s in settings if s["targets"]["keypoint_cost_cm"]]
    if cheap:
        return min(
            cheap, key=lambda s: s["jitter_ratio"] if s["jitter_ratio"] is not None else np.inf
        )
    return min(settings, key=lambda s: s["keypoint_cost_cm"])


def suggest_overall(results: dict[str, Any]) -> dict[str, Any] | None:
    """The grid setting meeting all targets for the most methods, then with the lowest mean
    keypoint cost (``{"min_cutoff_hz", "beta", "d_cutoff_hz", "latency_frames",
    "methods_meeting_all"}``)."""
    entries = list(results.values())
    if not entries or not entries[0]["settings"]:
        return None
    keys = ("min_cutoff_hz", "beta", "d_cutoff_hz", "latency_frames")

    def rank(k: int) -> tuple[int, float]:
        rows = [e["settings"][k] for e in entries]
        met = sum(all(r["targets"].values()) for r in rows)
        return -met, float(np.mean([r["keypoint_cost_cm"] for r in rows]))

    best = min(range(len(entries[0]["settings"])), key=rank)
    row = entries[0]["settings"][best]
    return {k: row[k] for k in keys} | {"methods_meeting_all": -rank(best)[0]}


def noisy_truth(gt: Any, sigma_cm: float, head_deg: float, seed: int) -> Prediction:
    """The truth plus independent Gaussian noise per coordinate and frame (module docstring)."""
    rng = np.random.default_rng(seed)
    kp = gt.keypoints + rng.normal(0.0, sigma_cm / 100.0, gt.keypoints.shape)
    h = np.radians(head_deg)
    return Prediction(kp, gt.f + rng.normal(0, h, gt.f.shape), gt.u + rng.normal(0, h, gt.u.shape))


def _num(v: float | None, fmt: str) -> str:
    return "–" if v is None else format(v, fmt)


def format_table(name: str, result: dict[str, Any]) -> str:
    head = (
        f"{'setting':<22}{'kp cm':>8}{'cost':>7}{'V1 deg':>8}{'accel':>8}{'Δacc %':>8}"
        f"{'jitter':>8}{'×truth':>8}  targets"
    )
    lines = [
        f"{name}: {result['frames']} frames in {result['sequences']} sequences; truth jitter "
        f"{_num(result['truth_jitter_cm'], '.4f')} cm/frame³ (accel cm/frame², jitter "
        "cm/frame³)",
        head,
    ]
    for s in [result["raw"], *result["settings"]]:
        label = (
            "raw"
            if "min_cutoff_hz" not in s
            else f"mc={s['min_cutoff_hz']:g} b={s['beta']:g} dc={s['d_cutoff_hz']:g} "
            f"lat={s['latency_frames']}"
        )
        marks = "" if "targets" not in s else " ".join(
            ("+" if ok else "-") + k.split("_")[0] for k, ok in s["targets"].items()
        )  # fmt: skip
        lines.append(
            f"{label:<22}{s['keypoints_cm']:>8.3f}{_num(s.get('keypoint_cost_cm'), '+.3f'):>7}"
            f"{s['head_f_deg']:>8.2f}{_num(s['accel_error_cm'], '.4f'):>8}"
            f"{_num(s.get('accel_change_percent'), '+.1f'):>8}{_num(s['jitter_cm'], '.4f'):>8}"
            f"{_num(s['jitter_ratio'], '.2f'):>8}  {marks}"
        )
    best = result["suggested"]
    if best is not None:
        met = "meets all targets" if all(best["targets"].values()) else "meets NOT all targets"
        lines.append(
            f"suggested: min_cutoff_hz={best['min_cutoff_hz']:g} beta={best['beta']:g} "
            f"d_cutoff_hz={best['d_cutoff_hz']:g} latency_frames={best['latency_frames']} ({met})"
        )
    return "\n".join(lines)


def _floats(text: str) -> list[float]:
    return [float(v) for v in text.split(",") if v.strip()]


def _latencies(text: str) -> list[int]:
    values = [v.strip() for v in text.split(",") if v.strip()]
    if not values or any(v not in ("0", "1") for v in values):
        raise argparse.ArgumentTypeError(f"latency frames are 0 and/or 1, got {text!r}")
    return [int(v) for v in values]


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, nargs="+", action="extend", required=True,
                    help="dataset folder(s): shards of one build")  # fmt: skip
    ap.add_argument("--runs", nargs="+", action="extend", default=[],
                    help="stage1/stage2 run folders, RUN or NAME=RUN")  # fmt: skip
    ap.add_argument("--noisy-truth", type=float, action="append", default=[], metavar="SIGMA_CM",
                    help="add the surrogate Truth+noise(SIGMA_CM) (repeatable)")  # fmt: skip
    ap.add_argument("--noisy-truth-head-deg", type=float, default=2.0)
    ap.add_argument("--seed", type=int, default=0, help="seed of the surrogate's noise")
    ap.add_argument("--max-sequences", type=int, default=None,
                    help="score N test sequences, evenly spread (default all)")  # fmt: skip
    ap.add_argument("--max-frames-per-sequence", type=int, default=None,
                    help="score the first N frames of each sequence (default all)")  # fmt: skip
    ap.add_argument("--min-cutoff-hz", type=_floats, default=[0.3, 1.0, 3.0],
                    help="grid of min_cutoff_hz (comma list)")  # fmt: skip
    ap.add_argument("--beta", type=_floats, default=[0.0, 3.0, 10.0, 20.0, 30.0],
                    help="grid of beta (comma list)")  # fmt: skip
    ap.add_argument("--d-cutoff-hz", type=_floats, default=[1.0, 3.0],
                    help="grid of d_cutoff_hz (comma list)")  # fmt: skip
    ap.add_argument("--latency-frames", type=_latencies, default=[0, 1],
                    help="grid of latency_frames, 0 and/or 1 (comma list)")  # fmt: skip
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--progress", action=argparse.BooleanOptionalAction, default=False)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/smoothing.json"))
    args = ap.parse_args(argv)
    if not args.runs and not args.noisy_truth:
        sys.exit("error: give --runs and/or --noisy-truth")
    for d in args.data:
        if not d.is_dir():
            sys.exit(f"error: --data {d}: not a folder")
    for name, v in (("--max-sequences", args.max_sequences),
                    ("--max-frames-per-sequence", args.max_frames_per_sequence)):  # fmt: skip
        if v is not None and v < 1:
            sys.exit(f"error: {name} must be >= 1, got {v}")
    dataset = SyntheticDataset([str(d) for d in args.data], "test", fields=())
    if len(dataset) == 0:
        sys.exit(f"error: the test side of {', '.join(map(str, args.data))} has no frames")
    idx = sequence_indices(dataset, args.max_sequences, args.max_frames_per_sequence)
    runs = frame_runs(dataset, idx)
    gt = ground_truth(dataset, idx)
    grid = [
        SmoothingConfig(min_cutoff_hz=mc, beta=b, d_cutoff_hz=dc, latency_frames=int(lat))
        for lat in args.latency_frames
        for dc in args.d_cutoff_hz
        for mc in args.min_cutoff_hz
        for b in args.beta
    ]
    methods: list[tuple[Predictor, str]] = []
    for text in args.runs:
        name, _, value = text.rpartition("=") if "=" in text else ("", "", text)
        try:
            path = resolve_run(value)  # a shipped model's name (pretrained) or a run folder
            predictor = RunPredictor(
                path, name=name or None, batch_size=args.batch_size, progress=args.progress
            )
        except (CheckpointError, ValueError) as exc:
            sys.exit(f"error: --runs {text}: {exc}")
        methods.append((predictor, str(path.resolve())))
    for k, sigma in enumerate(args.noisy_truth):
        pred = noisy_truth(gt, sigma, args.noisy_truth_head_deg, args.seed + k)
        fixed = Fixed(f"Truth+noise({sigma:g}cm)", pred, idx)
        methods.append((fixed, f"surrogate: truth + N(0, {sigma:g} cm)"))
    results: dict[str, Any] = {}
    for predictor, source in methods:
        memo = MemoPredictor(predictor)
        t0 = time.perf_counter()
        try:
            pred = memo.predict(dataset, idx)
        except (CheckpointError, ValueError) as exc:
            sys.exit(f"error: {predictor.name}: {exc}")
        predict_s = time.perf_counter() - t0
        raw = score(pred, gt, runs)
        settings = []
        smooth_s = 0.0
        for cfg in grid:
            t0 = time.perf_counter()
            smoothed = SmoothedPredictor(memo, cfg).predict(dataset, idx)
            smooth_s += time.perf_counter() - t0
            row = {
                "min_cutoff_hz": cfg.min_cutoff_hz,
                "beta": cfg.beta,
                "d_cutoff_hz": cfg.d_cutoff_hz,
                "latency_frames": cfg.latency_frames,
            } | score(smoothed, gt, runs)
            settings.append(mark(row, raw))
        truth = temporal_summary(temporal_errors(gt.keypoints, gt.keypoints, runs))
        results[predictor.name] = {
            "source": source,
            "frames": int(len(idx)),
            "sequences": len(runs),
            "truth_jitter_cm": truth["jitter_cm"]["mean"],
            "predict_s": predict_s,
            "smoother_us_per_frame": 1e6 * smooth_s / max(1, len(grid) * len(idx)),
            "raw": raw,
            "settings": settings,
            "suggested": suggest(settings),
        }
        print(format_table(predictor.name, results[predictor.name]), flush=True)
    overall = suggest_overall(results)
    if overall is not None:
        print(
            f"overall: min_cutoff_hz={overall['min_cutoff_hz']:g} beta={overall['beta']:g} "
            f"d_cutoff_hz={overall['d_cutoff_hz']:g} latency_frames={overall['latency_frames']} "
            "meets all targets for "
            f"{overall['methods_meeting_all']} of {len(results)} methods"
        )
    payload = {
        "command": " ".join(["python", "benchmarks/smoothing.py", *(argv or sys.argv[1:])]),
        "data": [str(d) for d in args.data],
        "split": "test",
        "fps": dataset.fps,
        "targets": TARGETS,
        "runs": results,
        "suggested": overall,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out, payload, ndigits=6)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
