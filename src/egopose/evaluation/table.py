"""Scoring every method with the same code, and the benchmark table in the paper's layout.

Design. :func:`evaluate` reads the ground truth of the chosen frames once
(:func:`~egopose.evaluation.ground_truth.ground_truth`), asks each :class:`Predictor` for the same
frames and scores them with :func:`~egopose.evaluation.metrics.frame_errors` and
:func:`~egopose.evaluation.metrics.summarize`. The result is the ``results.json`` document
(schema: docs/evaluation.md, stable); :func:`format_table` and :func:`results_markdown` render
it as the paper's Table 1 (rows Keypoints, Head V1, Head V2 as ``mean (std)``; one column per
method). The temporal metrics (:mod:`egopose.evaluation.temporal`: acceleration error, jitter)
are a second table (:func:`format_temporal_table`, :data:`TEMPORAL_ROWS`), so Table 1 keeps the
paper's rows; they are computed on the runs of consecutive scored frames of each sequence.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from egopose.data import SyntheticDataset
from egopose.evaluation.ground_truth import GroundTruth, ground_truth
from egopose.evaluation.metrics import (
    VISIBILITY_CLASSES,
    frame_errors,
    mean_std,
    summarize,
    visibility_counts,
)
from egopose.evaluation.prediction import Prediction, Predictor, frame_runs
from egopose.evaluation.temporal import temporal_errors, temporal_summary

__all__ = [
    "PAPER_METHODS",
    "PAPER_ROWS",
    "TEMPORAL_ROWS",
    "paper_order",
    "dataset_info",
    "evaluate",
    "format_table",
    "format_temporal_table",
    "results_markdown",
    "temporal_note",
    "write_results",
]

PAPER_ROWS: tuple[tuple[str, str], ...] = (
    ("Keypoints", "keypoints_cm"),
    ("Head V1", "head_f_deg"),
    ("Head V2", "head_u_deg"),
)
"""The rows of the paper's Table 1: label and metric."""
PAPER_METHODS: tuple[str, ...] = (
    "Stage1",
    "Stage1RNN",
    "FullModel",
    "ShapeOnly",
    "MotionOnly",
    "NoHeight",
    "HandMap",
    "xr-egopose",
    "pd-egopose",
    "HeadOnly",
    "AllStand",
    "AllSit",
)
"""The columns of the paper's Table 1, in its order (HeadOnly is ours)."""


def paper_order(names: Sequence[str]) -> list[int]:
    """Positions that sort ``names`` into the paper's column order; other names (renamed runs,
    ``-gtmask`` runs) follow the paper method they start with, or go last, in the given order."""

    def key(k: int) -> tuple[int, int]:
        name = names[k]
        for rank, m in enumerate(PAPER_METHODS):
            if name == m or name.startswith(m + "-") or name.startswith(m + "+"):
                return rank, k
        return len(PAPER_METHODS), k

    return sorted(range(len(names)), key=key)


_EXTRA_ROWS: tuple[tuple[str, str], ...] = (
    ("PA-MPJPE", "pa_mpjpe_cm"),
    ("Upper body", "upper_cm"),
    ("Lower body", "lower_cm"),
)
TEMPORAL_ROWS: tuple[tuple[str, str], ...] = (
    ("Accel error", "accel_error_cm"),
    ("Jitter", "jitter_cm"),
    ("Jitter / truth", "jitter_ratio"),
)
"""The rows of the temporal table: acceleration error (cm/frame²), jitter (cm/frame³) and the
jitter's ratio to the truth's own (docs/evaluation.md)."""


def dataset_info(dataset: SyntheticDataset, indices: np.ndarray) -> dict[str, Any]:
    """The ``"dataset"`` entry of ``results.json``: what was scored."""
    from egopose.training.data import manifest_hash

    return {
        "roots": [str(Path(r).resolve()) for r in dataset.roots],
        "manifest_hash": manifest_hash(dataset),
        "config_hash": dataset.manifest.get("config_hash"),
        "split_kind": dataset.manifest.get("split", {}).get("kind"),
        "sequences": dataset.num_sequences,
        "frames_in_split": len(dataset),
        "frames_scored": int(len(indices)),
        "camera": dataset.manifest.get("camera"),
    }


def evaluate(
    dataset: SyntheticDataset,
    indices: np.ndarray,
    predictors: Sequence[Predictor],
    *,
    progress: bool = False,
) -> tuple[dict[str, Any], GroundTruth, dict[str, Prediction]]:
    """Score every predictor on the frames ``indices`` of ``dataset``.

    Returns:
        ``(results, ground truth, predictions by method name)``; ``results`` is the
        ``results.json`` document (docs/evaluation.md).

    Raises:
        ValueError: two predictors share a name.
    """
    from tqdm.auto import tqdm

    names = [p.name for p in predictors]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"method names {dup} appear twice; name runs apart with NAME=RUN_DIR")
    idx = np.asarray(indices, dtype=np.int64)
    gt = ground_truth(dataset, idx)
    runs = frame_runs(dataset, idx)
    methods: dict[str, Any] = {}
    predictions: dict[str, Prediction] = {}
    for p in tqdm(predictors, desc="methods", unit="method", disable=not progress):
        pred = p.predict(dataset, idx)
        if len(pred) != len(idx):
            raise ValueError(f"{p.name}: {len(pred)} predictions for {len(idx)} frames")
        errors = frame_errors(pred.keypoints, pred.f, pred.u, gt.keypoints, gt.f, gt.u)
        entry = summarize(errors, gt.visibility, gt.subjects if len(gt.subjects) else None)
        temporal = temporal_errors(pred.keypoints, gt.keypoints, runs)
        entry.update(temporal_summary(temporal))
        source = getattr(p, "source", None)
        entry["source"] = source() if callable(source) else {"kind": type(p).__name__}
        methods[p.name] = entry
        predictions[p.name] = pred
    info = dataset_info(dataset, idx)
    info["visibility_frames"] = dict(visibility_counts(gt.visibility))
    truth = temporal_errors(gt.keypoints, gt.keypoints, runs)
    info["temporal"] = {
        "runs": len(runs),
        "accel_terms": int(len(truth.accel_error_cm)),
        "jitter_terms": int(len(truth.gt_jitter_cm)),
        "gt_jitter_cm": mean_std(truth.gt_jitter_cm),
    }
    results = {
        "dataset": info,
        "split": dataset.side,
        "n_frames": int(len(idx)),
        "methods": methods,
    }
    return results, gt, predictions


def _cell(stat: Any, digits: int = 2) -> str:
    if stat is None or isinstance(stat, int | float):  # a ratio (None: no terms)
        return "–" if stat is None else f"{stat:.2f}"
    if stat.get("mean") is None:
        return "–"
    return f"{stat['mean']:.{digits}f} ({stat['std']:.{digits}f})"


def _rows(
    results: Mapping[str, Any], rows: Sequence[tuple[str, str]], digits: int = 2
) -> list[list[str]]:
    methods = results["methods"]
    return [[label] + [_cell(methods[m].get(key), digits) for m in methods] for label, key in rows]


def format_table(results: Mapping[str, Any], *, extra_rows: bool = False) -> str:
    """The paper's Table 1 as plain text: rows Keypoints (cm), Head V1 and V2 (degrees), each
    ``mean (std)`` over frames; one column per method (with ``extra_rows``: PA-MPJPE, upper and
    lower body too)."""
    body = _rows(results, PAPER_ROWS + (_EXTRA_ROWS if extra_rows else ()))
    return _plain(["", *results["methods"]], body)


def temporal_note(results: Mapping[str, Any]) -> str:
    """What the temporal table was computed on, with the truth's own jitter."""
    t = results["dataset"].get("temporal")
    if t is None:
        return ""
    gt = t["gt_jitter_cm"]
    own = "–" if gt["mean"] is None else f"{gt['mean']:.3f}"
    return (
        f"Temporal metrics over {t['runs']} runs of consecutive frames ({t['accel_terms']} "
        f"acceleration, {t['jitter_terms']} jitter terms); acceleration error in cm/frame², "
        f"jitter in cm/frame³; the truth's own jitter is {own} cm/frame³."
    )


def format_temporal_table(results: Mapping[str, Any]) -> str:
    """The temporal table as plain text (:data:`TEMPORAL_ROWS`; one column per method); empty
    for a ``results.json`` written before the temporal metrics were."""
    methods = results["methods"]
    if not methods or any("accel_error_cm" not in e for e in methods.values()):
        return ""
    return _plain(["", *methods], _rows(results, TEMPORAL_ROWS, 3))


def _plain(header: list[str], body: list[list[str]]) -> str:
    """Columns padded to their widest cell: labels left, numbers right."""
    widths = [max(len(r[c]) for r in [header, *body]) for c in range(len(header))]
    lines = ["  ".join(h.rjust(w) if c else h.ljust(w) for c, (h, w) in enumerate(zip(r, widths,
             strict=True))) for r in [header, *body]]  # fmt: skip
    return "\n".join(lines)


def _md(header: list[str], rows: list[list[str]]) -> list[str]:
    return [
        "| " + " | ".join(header) + " |",
        "|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|",
        *("| " + " | ".join(r) + " |" for r in rows),
    ]


def subject_rows(results: Mapping[str, Any], metric: str = "keypoints_cm") -> list[list[str]]:
    """Rows ``[subject (frames), cell per method]`` of ``metric`` by subject (empty without
    ``by_subject`` entries: a ``results.json`` from before they were written)."""
    methods = results["methods"]
    if not methods or any("by_subject" not in e for e in methods.values()):
        return []
    first = next(iter(methods.values()))["by_subject"]
    return [
        [f"{name} ({first[name]['n_frames']})"]
        + [_cell(methods[m]["by_subject"].get(name, {}).get(metric, {})) for m in methods]
        for name in first
    ]


def format_subject_table(results: Mapping[str, Any], metric: str = "keypoints_cm") -> str:
    """A plain-text table of ``metric`` by subject (rows) and method (columns)."""
    rows = subject_rows(results, metric)
    return _plain(["", *results["methods"]], rows) if rows else ""


def results_markdown(results: Mapping[str, Any], figures: Sequence[str] = ()) -> str:
    """``results.md``: the paper's table, the extra metrics, the split by visibility, how each
    method was made, and links to the figures."""
    methods = results["methods"]
    d = results["dataset"]
    out = [
        "# Evaluation results",
        "",
        f"Dataset {', '.join(d['roots'])}, split side `{results['split']}`: "
        f"{results['n_frames']} of {d['frames_in_split']} frames scored. Keypoint errors in cm "
        "(body-local frame, 1.70 m body), head errors in degrees; mean (std) over frames.",
        "",
        *_md(["", *methods], _rows(results, PAPER_ROWS + _EXTRA_ROWS)),
        "",
    ]
    if format_temporal_table(results):
        out += [
            "## Temporal",
            "",
            temporal_note(results) + " Jitter / truth: the prediction's jitter over the truth's.",
            "",
            *_md(["", *methods], _rows(results, TEMPORAL_ROWS, 3)),
            "",
        ]
    out += [
        "## By visibility",
        "",
        "Keypoint error (cm) by what of the body the frame shows (`none`: empty mask; "
        "`hands_only`: only hands; `more`: any other part).",
        "",
    ]
    vis_rows = []
    for c in VISIBILITY_CLASSES:
        n = d["visibility_frames"][c]
        vis_rows.append(
            [f"{c} ({n})"]
            + [_cell(methods[m]["by_visibility"][c]["keypoints_cm"]) for m in methods]
        )
    out += [*_md(["", *methods], vis_rows), ""]
    subj = subject_rows(results)
    if subj:
        out += [
            "## By subject",
            "",
            "Keypoint error (cm) on the frames of each subject (frames in brackets).",
            "",
            *_md(["", *methods], subj),
            "",
        ]
    out += ["## Methods", ""]
    for m, entry in methods.items():
        src = entry.get("source", {})
        out.append(f"- **{m}**: " + ", ".join(f"{k} `{v}`" for k, v in src.items()))
    if figures:
        out += ["", "## Figures", ""] + [f"![{Path(f).stem}]({Path(f).name})" for f in figures]
    return "\n".join(out) + "\n"


def write_results(
    out_dir: Path, results: Mapping[str, Any], figures: Sequence[str] = ()
) -> tuple[Path, Path]:
    """Write ``results.json`` and ``results.md`` into ``out_dir`` atomically."""
    from egopose.atomic import write_json_atomic

    out_dir = Path(out_dir)
    json_path = out_dir / "results.json"
    write_json_atomic(json_path, results)
    md_path = out_dir / "results.md"
    _write_text_atomic(md_path, results_markdown(results, figures))
    return json_path, md_path


def _write_text_atomic(path: Path, text: str) -> None:
    import os
    import tempfile

    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
