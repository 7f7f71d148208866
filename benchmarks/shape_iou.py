"""Foreground IoU of trained shape nets on a dataset's test side (issue #13), and the ablation of
the shape net's fresh-composite steps.

Scoring. For each ``--run`` (an ``egopose train shape`` run folder), the shape net predicts the
mask of every test frame (or ``--max-frames`` evenly spaced ones) from the composite, at the
net's input resolution; the rendered mask, area-resampled to that resolution, is the truth. Each
frame gets its body-view class from its rendered part labels
(:func:`egopose.evaluation.mask_metrics.body_view_class`: none, hands_only, arms, legs, torso)
and its sequence's source (``cmu_mocap``, ``bandai_namco_1``, ``bandai_namco_2``, ``hdm05``,
``procedural``: the names ``--sources`` takes). Reported overall, per class and per source
(:func:`egopose.evaluation.mask_metrics.mask_scores`): IoU summed over pixels, the per-frame mean
IoU, the mean percentage of pixels marked foreground on the frames with no body in view, and the
net's forward time per frame (batch ``--batch``, this process's torch threads). Issue #13's
targets are printed beside them, met or missed (:data:`TARGETS`). ``--split-method`` scores the
test side of the split remade at read time (``egopose eval``'s option), so one dataset gives
the paper split's and the by-subject split's numbers.

Empty views. The test side holds few frames with no body in view (tens, where a rate of half a
percent wants hundreds), so each net also scores ``--empty-views N`` (default 200) views with no
body made as the dataset's frames are, with seeds no frame or training bank uses
(:func:`egopose.synthesis.empty_views.empty_views`): the mean percentage of pixels marked
foreground, its 95th percentile and the views with more than 1 % marked. The no-body target is
judged on the empty views where there are any (the test frames' number is printed beside it).

Ablation (``--ablation --work DIR``): one shape net with every step of
:data:`egopose.runs.train_config.SHAPE_AUGMENTS` on (``DIR/all``), one with each step off
(``DIR/no-<step>``) and one with none (``DIR/none``), each ``egopose train shape --preset cpu``
as a subprocess (benchmarks/protocol_jobs.py: printed before it runs, recorded in
``DIR/ablation_state.json``); a run folder that already holds a finished run of the same steps is
skipped, an interrupted one resumes. Then every run is scored as above and the table printed
(rows: runs; columns: IoU overall and per class, no-body false positives). ``--max-steps N``
trains N steps each (a smoke run).

Run (prints, writes ``benchmarks/results/shape_iou.json``, or ``shape_ablation.json``)::

    python benchmarks/shape_iou.py --data DATASET --run runs/shape --run runs/shape-coords
    python benchmarks/shape_iou.py --data DATASET --run runs/shape --split-method by-subject
    python benchmarks/shape_iou.py --ablation --data DATASET --work out/shape_ablation
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from egopose.atomic import write_json_atomic  # noqa: E402
from egopose.commands.options import dataset_view  # noqa: E402
from egopose.data import SyntheticDataset  # noqa: E402
from egopose.evaluation.mask_metrics import (  # noqa: E402
    BODY_VIEW_CLASSES,
    MaskCounts,
    body_view_class,
    mask_counts,
    mask_scores,
    mask_summary,
)
from egopose.models import ModelConfig  # noqa: E402
from egopose.runs import CheckpointError, TrainConfig, read_run_config  # noqa: E402
from egopose.runs.inputs import mask_from_logits, resize_mask, resize_rgb, rgb_to_tensor  # noqa: E402
from egopose.runs.networks import load_shape_net  # noqa: E402
from egopose.runs.train_config import SHAPE_AUGMENTS  # noqa: E402
from egopose.synthesis.empty_views import empty_views, synth_config_of  # noqa: E402
from egopose.synthesis.sources import ids_of_sources, source_name  # noqa: E402
from egopose.training.loop import device_type  # noqa: E402
from protocol_jobs import read_state, run_jobs, select_jobs  # noqa: E402

TARGETS: tuple[tuple[str, str, float, str], ...] = (
    ("iou", ">=", 0.85, "IoU overall"),
    ("source_iou", ">=", 0.80, "IoU per source (worst)"),
    ("none_fg_percent", "<=", 0.5, "no-body views' foreground %"),
)
"""Issue #13's targets on the test side: ``(key, comparison, value, label)``."""

ROW_BANDS = 8
"""Bands of image rows in which the empty views' false positives are counted
(:func:`score_empty`)."""

ShapeNetFn = Callable[[torch.Tensor], torch.Tensor]
"""``(B, 3, n, n)`` float RGB in [0, 1] → ``(B, 1, n, n)`` logits (a shape net)."""


def sequence_sources(dataset: SyntheticDataset) -> list[str]:
    """The source name (:func:`egopose.synthesis.sources.source_name`) of every sequence of
    ``dataset``, in its order (``"unknown"`` for one that no ``--source`` of the build claims)."""
    specs = [str(s) for s in dataset.manifest["sources"]]
    name_of: dict[str, str] = {}
    for spec in specs:
        for seq_id in ids_of_sources([spec], specs, dataset.records):
            name_of.setdefault(seq_id, source_name(spec))
    return [name_of.get(rec["id"], "unknown") for rec in dataset.records]


def score_net(
    net: ShapeNetFn, size: int, dataset: SyntheticDataset, indices: np.ndarray, batch: int
) -> dict[str, Any]:
    """Scores of ``net`` (input side ``size``) on the frames ``indices`` of ``dataset`` (read with
    the fields ``rgb``, ``mask`` and ``labels``): :func:`mask_scores` and the forward time."""
    sources = sequence_sources(dataset)
    counts: list[MaskCounts] = []
    classes: list[np.ndarray] = []
    groups: list[str] = []
    net_s = 0.0
    with torch.inference_mode():
        for start in range(0, len(indices), batch):
            idx = [int(i) for i in indices[start : start + batch]]
            samples = [dataset[i] for i in idx]
            seqs = np.array([dataset.locate(i)[0] for i in idx])
            rgb = resize_rgb(rgb_to_tensor(np.stack([s.rgb for s in samples])), size)
            truth = resize_mask(torch.from_numpy(np.stack([s.mask for s in samples])), size)
            t0 = time.perf_counter()
            logits = net(rgb)
            net_s += time.perf_counter() - t0
            counts.append(mask_counts(mask_from_logits(logits).numpy(), truth.numpy()))
            labels = np.stack([s.labels for s in samples])
            cls = np.zeros(len(idx), np.int64)
            for seq in np.unique(seqs):
                rows = seqs == seq
                names = dataset.sequence(int(seq)).meta["part_names"]
                cls[rows] = body_view_class(labels[rows], names)
            classes.append(cls)
            groups += [sources[int(seq)] for seq in seqs]
    if not counts:
        raise ValueError("no frames to score")
    scores = mask_scores(MaskCounts.concat(counts), np.concatenate(classes), groups)
    return {
        "frames": int(len(indices)),
        "batch": int(batch),
        "torch_threads": torch.get_num_threads(),
        "ms_per_frame": 1000.0 * net_s / len(indices),
        "scores": scores,
    }


def score_empty(net: ShapeNetFn, size: int, views: np.ndarray, batch: int) -> dict[str, Any]:
    """False positives of ``net`` on ``(N, H, W, 3)`` uint8 views with no body: the mean
    percentage of pixels marked foreground (``fg_percent``), its 95th percentile, the number of
    views with more than 1 % marked, and the percentage marked in each of
    :data:`ROW_BANDS` bands of image rows, top to bottom (``band_fg_percent``: where the false
    positives are); ``None`` without views."""
    counts: list[MaskCounts] = []
    band_marked = np.zeros(ROW_BANDS)
    with torch.inference_mode():
        for start in range(0, len(views), batch):
            rgb = resize_rgb(rgb_to_tensor(views[start : start + batch]), size)
            predicted = mask_from_logits(net(rgb)).numpy()
            counts.append(mask_counts(predicted, np.zeros_like(predicted)))
            rows = predicted.sum(axis=(0, 2))
            band_marked += [b.sum() for b in np.array_split(rows, ROW_BANDS)]
            height, width = predicted.shape[1:]
    if not counts:
        return {"views": 0, "fg_percent": None, "p95_fg_percent": None,
                "views_over_1_percent": 0, "band_fg_percent": None}  # fmt: skip
    pooled = MaskCounts.concat(counts)
    fg = 100.0 * pooled.predicted / pooled.pixels
    bands = np.array_split(np.arange(height), ROW_BANDS)
    band_pixels = [len(b) * width * len(pooled) for b in bands]
    return {
        "views": len(pooled),
        "fg_percent": mask_summary(pooled, np.ones(len(pooled), bool))["none_fg_percent"],
        "p95_fg_percent": float(np.percentile(fg, 95)),
        "views_over_1_percent": int((fg > 1.0).sum()),
        "band_fg_percent": [
            float(100.0 * m / n) if n else None
            for m, n in zip(band_marked, band_pixels, strict=True)
        ],
    }


def score_run(
    run: Path, dataset: SyntheticDataset, indices: np.ndarray, batch: int, empty: np.ndarray
) -> dict[str, Any]:
    """:func:`score_net` of a shape run folder's net on the test frames and :func:`score_empty`
    on the ``empty`` views, with what the run was trained with."""
    net, config = load_shape_net(run)
    size = int(net.cfg.image_size)
    out: dict[str, Any] = {
        "coord_maps": config.model_config.use_coord_maps,
        "shape_augment": list(config.train.shape_augment) if config.train else None,
        "steps": config.step,
        "image_size": size,
    }
    out |= score_net(net, size, dataset, indices, batch)
    out["empty_views"] = score_empty(net, size, empty, batch)
    out["targets"] = check_targets(out["scores"], out["empty_views"])
    return out


def check_targets(
    scores: dict[str, Any], empty: dict[str, Any] | None = None
) -> dict[str, dict[str, Any]]:
    """Each of :data:`TARGETS` with its value and whether it is met (``None``: no frames to tell).

    The per-source target is met when every source meets it; its value is the worst source's.
    The no-body target is judged on the ``empty`` views (:func:`score_empty`) where there are
    any, else on the test frames with no body in view.
    """
    by_source = {s: r["iou"] for s, r in scores["by_source"].items() if r["iou"] is not None}
    worst = min(by_source, key=lambda s: by_source[s]) if by_source else None
    values = {
        "iou": scores["overall"]["iou"],
        "source_iou": by_source[worst] if worst is not None else None,
        "none_fg_percent": (
            empty["fg_percent"]
            if empty and empty["views"]
            else scores["overall"]["none_fg_percent"]
        ),
    }
    out: dict[str, dict[str, Any]] = {}
    for key, op, target, _ in TARGETS:
        v = values[key]
        met = None if v is None else (v >= target if op == ">=" else v <= target)
        out[key] = {"value": v, "target": target, "met": met}
    out["source_iou"]["worst_source"] = worst
    out["none_fg_percent"]["on"] = "empty views" if empty and empty["views"] else "test frames"
    return out


def _f(v: float | None, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def format_run(name: str, r: dict[str, Any]) -> str:
    """One run's table: overall, per class, per source; then the targets, met or missed."""
    aug = ",".join(r.get("shape_augment") or []) or "none"
    lines = [
        f"{name}: coord maps {r.get('coord_maps')}, augment {aug}, {r.get('steps')} steps, "
        f"{r.get('image_size')} px, {r['frames']} frames, {r['ms_per_frame']:.2f} ms/frame "
        f"(batch {r['batch']}, {r['torch_threads']} threads)",
        f"  {'':16s} {'frames':>7s} {'IoU':>6s} {'frame IoU':>9s} {'no-body FP %':>12s}",
    ]
    s = r["scores"]
    rows = [("overall", s["overall"])]
    rows += [(c, s["by_class"][c]) for c in BODY_VIEW_CLASSES]
    rows += [(f"src {k}", v) for k, v in s["by_source"].items()]
    for label, v in rows:
        lines.append(
            f"  {label:16s} {v['frames']:7d} {_f(v['iou'], '6.3f'):>6s} "
            f"{_f(v['mean_frame_iou'], '9.3f'):>9s} {_f(v['none_fg_percent'], '12.2f'):>12s}"
        )
    e = r.get("empty_views")
    if e and e["views"]:
        lines.append(
            f"  {'empty views':16s} {e['views']:7d} {'':>6s} {'':>9s} "
            f"{_f(e['fg_percent'], '12.2f'):>12s}  (p95 {e['p95_fg_percent']:.2f} %, "
            f"{e['views_over_1_percent']} views over 1 %)"
        )
        bands = " ".join(_f(v, ".2f") for v in e["band_fg_percent"])
        lines.append(f"  {'':16s} empty views' % marked by row band, top to bottom: {bands}")
    for key, op, target, label in TARGETS:
        t = r["targets"][key]
        verdict = {True: "met", False: "MISSED", None: "n/a"}[t["met"]]
        where = f" ({t['worst_source']})" if key == "source_iou" and t["worst_source"] else ""
        where += f" ({t['on']})" if key == "none_fg_percent" else ""
        lines.append(f"  target {label} {op} {target:g}: {_f(t['value'], '.3f')}{where} {verdict}")
    return "\n".join(lines)


def format_ablation(results: dict[str, dict[str, Any]]) -> str:
    """The ablation table: one row per run; IoU overall and per body class, no-body FP %."""
    cols = [c for c in BODY_VIEW_CLASSES if c != "none"]
    head = f"{'run':16s} {'IoU':>6s} " + " ".join(f"{c:>10s}" for c in cols) + f" {'FP %':>6s}"
    lines = [head]
    for name, r in results.items():
        s = r["scores"]
        cells = " ".join(f"{_f(s['by_class'][c]['iou'], '10.3f'):>10s}" for c in cols)
        fp = _f(r["targets"]["none_fg_percent"]["value"], "6.2f")
        lines.append(f"{name:16s} {_f(s['overall']['iou'], '6.3f'):>6s} {cells} {fp:>6s}")
    return "\n".join(lines)


def ablation_runs() -> list[tuple[str, tuple[str, ...]]]:
    """``(run name, steps on)``: all, each step off, none."""
    runs = [("all", SHAPE_AUGMENTS)]
    runs += [(f"no-{s}", tuple(x for x in SHAPE_AUGMENTS if x != s)) for s in SHAPE_AUGMENTS]
    return [*runs, ("none", ())]


def ablation_jobs(args: argparse.Namespace) -> list[dict[str, Any]]:
    """The ``egopose train shape`` jobs of the ablation (:func:`ablation_runs`)."""
    common = [a for d in args.data for a in ("--data", str(d))] + ["--preset", "cpu"]
    if args.split_method:
        common += ["--split-method", args.split_method]
    if args.max_steps:  # a smoke run, not the benchmark
        common += ["--max-steps", str(args.max_steps), "--val-every", str(args.max_steps),
                   "--val-max-frames", "16"]  # fmt: skip
    if not args.progress:
        common.append("--no-progress")
    jobs = []
    for name, steps in ablation_runs():
        out = ["--out", str(args.work / name), "--shape-augment", ",".join(steps) or "none"]
        jobs.append({"name": name, "augment": steps, "args": ["train", "shape", *common, *out]})
    return jobs


def finished_run(run: Path, steps: tuple[str, ...], max_steps: int) -> bool:
    """Whether ``run`` holds a finished shape run of these steps and ``max_steps``, with the
    ``cpu`` preset's coordinate maps (a run from before the preset left them out is not one)."""
    try:
        cfg = read_run_config(run, stage="shape")
    except CheckpointError:
        return False
    return (
        cfg.finished
        and cfg.train is not None
        and tuple(cfg.train.shape_augment) == tuple(steps)
        and cfg.train.max_steps == max_steps
        and cfg.model_config.use_coord_maps == ModelConfig.preset("cpu").use_coord_maps
    )


def _empty_views_of(data: Path, count: int) -> np.ndarray:
    """``count`` empty views of the dataset ``data`` (:func:`empty_views`); exits naming the
    manifest when its config cannot make them (an unknown field, a background folder that is
    not on this machine)."""
    if count == 0:
        return np.zeros((0, 1, 1, 3), np.uint8)
    manifest = data / "manifest.json"
    try:
        synth = synth_config_of(json.loads(manifest.read_text(encoding="utf-8")))
    except (OSError, ValueError) as exc:
        sys.exit(f"error: {manifest}: {exc}")
    if synth.backgrounds_dir is not None and not Path(synth.backgrounds_dir).is_dir():
        sys.exit(
            f"error: {manifest}: config.backgrounds_dir {synth.backgrounds_dir} is not a folder "
            "here (the empty views draw from it); give --empty-views 0 or that folder"
        )
    return empty_views(synth, count)


def _indices(n: int, max_frames: int) -> np.ndarray:
    if max_frames and max_frames < n:
        return np.linspace(0, n - 1, max_frames).round().astype(int)
    return np.arange(n)


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, nargs="+", action="extend", required=True,
                    help="dataset folder(s): shards of one build")  # fmt: skip
    ap.add_argument("--run", type=Path, action="append", default=[], help="shape run folder")
    ap.add_argument("--split-method", choices=("paper", "by-subject"), default=None,
                    help="score the test side of this split, remade at read time")  # fmt: skip
    ap.add_argument("--max-frames", type=int, default=0, help="score at most N test frames")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--empty-views", type=int, default=200,
                    help="also score N views with no body (0: none)")  # fmt: skip
    ap.add_argument("--ablation", action="store_true", help="train and score the ablation")
    ap.add_argument("--work", type=Path, default=None, help="ablation: folder of the runs")
    ap.add_argument("--max-steps", type=int, default=0, help="ablation smoke run: N steps each")
    ap.add_argument("--only", nargs="*", default=None, help="ablation: train only these runs")
    ap.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True)
    ap.add_argument("--out", type=Path, default=None,
                    help="JSON (default benchmarks/results/shape_iou.json, or "
                    "shape_ablation.json with --ablation)")  # fmt: skip
    args = ap.parse_args(argv)

    def log(text: str) -> None:
        print(text, flush=True)

    for d in args.data:
        if not d.is_dir():
            sys.exit(f"error: --data {d}: not a folder")
    if args.empty_views < 0:
        sys.exit(f"error: --empty-views must be >= 0, got {args.empty_views}")
    empty = _empty_views_of(args.data[0], args.empty_views)
    state: dict[str, Any] = {}
    if args.ablation:
        if args.work is None:
            sys.exit("error: --ablation needs --work DIR")
        device = device_type(None)  # what the egopose train it launches resolves
        max_steps = args.max_steps or TrainConfig.preset("shape", "cpu", device=device).max_steps
        jobs = select_jobs(ablation_jobs(args), args.only)
        todo = []
        for job in jobs:
            if finished_run(args.work / job["name"], job["augment"], max_steps):
                log(f"[done] {job['name']} (finished run folder {args.work / job['name']})")
            else:
                todo.append({"name": job["name"], "args": job["args"]})
        state_path = args.work / "ablation_state.json"
        run_jobs(todo, state_path, log)
        state = read_state(state_path)
        runs = {j["name"]: args.work / j["name"] for j in jobs}
    elif args.run:
        runs = {str(r): r for r in args.run}
    else:
        sys.exit("error: give --run RUN (repeatable), or --ablation --work DIR")

    view = dataset_view(args.split_method, None, None)
    dataset = SyntheticDataset(
        [str(d) for d in args.data], "test", fields=("rgb", "mask", "labels"), **view
    )
    if len(dataset) == 0:
        sys.exit(f"error: the test side of {', '.join(map(str, args.data))} has no frames")
    indices = _indices(len(dataset), args.max_frames)
    results: dict[str, dict[str, Any]] = {}
    for name, run in runs.items():
        results[name] = {"run": str(run)} | score_run(run, dataset, indices, args.batch, empty)
        log(format_run(name, results[name]))
    if args.ablation:
        log("\nshape-net ablation (IoU on the test side; FP %: foreground on the no-body views)")
        log(format_ablation(results))

    default = "shape_ablation.json" if args.ablation else "shape_iou.json"
    out = args.out or Path("benchmarks/results") / default
    payload: dict[str, Any] = {
        "data": [str(d) for d in args.data],
        "split": "test",
        "split_method": args.split_method or "stored",
        "test_frames": len(dataset),
        "empty_views_count": args.empty_views,
        "targets": {k: {"op": op, "value": v} for k, op, v, _ in TARGETS},
        "runs": results,
    }
    if args.ablation:
        payload["train_seconds"] = {k: v["seconds"] for k, v in state.items()}
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out, payload, ndigits=6)
    log(f"wrote {out}")


if __name__ == "__main__":
    main()
