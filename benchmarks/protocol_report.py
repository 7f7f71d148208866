"""The paper protocol's report: the issues' targets checked on its evaluations
(benchmarks/paper_protocol.py, which writes them into ``paper_protocol.json`` and
``WORK/protocol.md``).

Each function takes the protocol's ``results`` (``{"paper" | "by_subject": results.json}``, or one
split's document for :func:`targets`) and returns the numbers each target compares, with
``met``: the paper's targets (:func:`targets`), issue #14's headline (:func:`headline`) and stage
2's refinement (:func:`refinement`), issue #13 item 4's image branch (:func:`image_branch`).
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "ATTITUDE_ROW",
    "ATTITUDE_STAGE1_ROW",
    "GTMASK_ROW",
    "headline",
    "image_branch",
    "refinement",
    "targets",
]

ATTITUDE_ROW = "FullModel+attitude"
"""The column of the shipped recipe (``--beyond-paper``), beside the paper-faithful FullModel."""
ATTITUDE_STAGE1_ROW = "Stage1+attitude"
"""The column of its stage 1, which stage 2 refines."""
GTMASK_ROW = "Stage1-gtmask"
"""Stage 1 on the rendered masks (``--beyond-paper``): what the shape net's masks cost."""


def _keypoints_cm(results: dict[str, Any]) -> dict[str, float]:
    """Each method's mean keypoint error (cm) in one split's ``results.json``."""
    return {k: v["keypoints_cm"]["mean"] for k, v in results["methods"].items()}


def targets(paper: dict[str, Any]) -> dict[str, Any]:
    """The issue's targets on the paper-split run, each with the numbers it compares."""
    m = _keypoints_cm(paper)
    full = m["FullModel"]
    head = paper["methods"]["FullModel"]
    out: dict[str, Any] = {
        "fullmodel_over_allstand": {
            "value": round(full / m["AllStand"], 3), "target": "<= 0.5 (paper 0.51)",
            "met": full <= 0.5 * m["AllStand"],
        },
        "fullmodel_beats": {
            k: {"FullModel": round(full, 2), k: round(m[k], 2), "met": full < m[k]}
            for k in ("Stage1", "MotionOnly", "ShapeOnly") if k in m
        },
        "head_deg": {
            "f": round(head["head_f_deg"]["mean"], 2), "u": round(head["head_u_deg"]["mean"], 2),
            "target": "<= 15", "met": max(head["head_f_deg"]["mean"], head["head_u_deg"]["mean"])
            <= 15.0,
        },
    }  # fmt: skip
    if "FullModel-CMUonly" in m:
        out["extra_data_cm"] = {
            "FullModel (CMU + extra sources)": round(full, 2),
            "FullModel (CMU alone)": round(m["FullModel-CMUonly"], 2),
            "gain": round(m["FullModel-CMUonly"] - full, 2),
        }
    return out


BASELINES = ("xr-egopose", "pd-egopose", "HeadOnly")
HEADLINE_RATIO = {"by_subject": 0.60, "paper": 0.70}
"""Issue #14, "The headline": the keypoint error over AllStand's, at most, per split."""


def headline(results: dict[str, Any]) -> dict[str, Any]:
    """Issue #14's headline targets, per split, for FullModel and FullModel+attitude: the ratio
    to AllStand, and the margin over each baseline (>= 0.5 cm on the by-subject split; ahead of
    xr-egopose on the paper split)."""
    out: dict[str, Any] = {}
    for split, r in results.items():
        m = _keypoints_cm(r)
        if "AllStand" not in m:  # an --only run that did not score it
            continue
        rows: dict[str, Any] = {}
        for method in ("FullModel", ATTITUDE_ROW):
            if method not in m:
                continue
            ratio = m[method] / m["AllStand"]
            row: dict[str, Any] = {
                "keypoints_cm": round(m[method], 2),
                "over_allstand": round(ratio, 3),
                "target": f"<= {HEADLINE_RATIO[split]}",
                "met": ratio <= HEADLINE_RATIO[split],
            }
            need = 0.5 if split == "by_subject" else 0.0
            for base in BASELINES if split == "by_subject" else ("xr-egopose",):
                if base in m:
                    margin = m[base] - m[method]
                    row[f"ahead_of_{base}_cm"] = round(margin, 2)
                    row["met"] = row["met"] and (margin >= need if need else margin > 0)
            rows[method] = row
        out[split] = rows
    return out


REFINEMENT_CM = 0.5
"""Issue #14 item 1: what stage 2 gains over its own stage 1, at least, on each split."""


def refinement(results: dict[str, Any]) -> dict[str, Any]:
    """Per split, what each stage 2 gains over the stage 1 it refines (keypoint error, cm):
    FullModel over Stage1 (the paper's), and FullModel+attitude over Stage1+attitude."""
    out: dict[str, Any] = {}
    for split, r in results.items():
        m = _keypoints_cm(r)
        rows = {}
        for full, first in (("FullModel", "Stage1"), (ATTITUDE_ROW, ATTITUDE_STAGE1_ROW)):
            if full in m and first in m:
                gain = m[first] - m[full]
                rows[full] = {
                    full: round(m[full], 2), first: round(m[first], 2), "gain_cm": round(gain, 2),
                    "target": f">= {REFINEMENT_CM}", "met": gain >= REFINEMENT_CM,
                }  # fmt: skip
        if rows:
            out[split] = rows
    return out


IMAGE_BRANCH = {
    "shape_only_over_allstand": 0.75,
    "mask_gap_cm": 0.5,
    "ahead_of_motion_only_cm": {"paper": 1.0, "by_subject": 0.5},
}
"""Issue #13 item 4, per split: ShapeOnly / AllStand at most, Stage1 on the shape net's masks
within this of Stage1 on the rendered masks, FullModel ahead of MotionOnly by at least this."""


def image_branch(results: dict[str, Any]) -> dict[str, Any]:
    """Per split, issue #13 item 4's three targets with the numbers each compares (those whose
    methods the split's evaluation scored)."""
    out: dict[str, Any] = {}
    for split, r in results.items():
        m = _keypoints_cm(r)
        rows: dict[str, Any] = {}
        if "ShapeOnly" in m and "AllStand" in m:
            ratio = m["ShapeOnly"] / m["AllStand"]
            limit = IMAGE_BRANCH["shape_only_over_allstand"]
            rows["shape_only_over_allstand"] = {
                "value": round(ratio, 3), "target": f"<= {limit}", "met": ratio <= limit,
            }  # fmt: skip
        if "Stage1" in m and GTMASK_ROW in m:
            gap = m["Stage1"] - m[GTMASK_ROW]
            limit = IMAGE_BRANCH["mask_gap_cm"]
            rows["mask_gap_cm"] = {
                "Stage1": round(m["Stage1"], 2), GTMASK_ROW: round(m[GTMASK_ROW], 2),
                "value": round(gap, 2), "target": f"<= {limit}", "met": gap <= limit,
            }  # fmt: skip
        if "FullModel" in m and "MotionOnly" in m:
            ahead = m["MotionOnly"] - m["FullModel"]
            need = IMAGE_BRANCH["ahead_of_motion_only_cm"][split]  # type: ignore[index]
            rows["ahead_of_motion_only_cm"] = {
                "FullModel": round(m["FullModel"], 2), "MotionOnly": round(m["MotionOnly"], 2),
                "value": round(ahead, 2), "target": f">= {need}", "met": ahead >= need,
            }  # fmt: skip
        if rows:
            out[split] = rows
    return out
