"""The demo runs end to end on procedural motion and writes what it promises."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image

from egopose.demo import DemoConfig, run_demo


def test_demo_writes_figures_summary_and_readable_bvh(tmp_path: Path) -> None:
    summary = run_demo(
        tmp_path, DemoConfig(sequences=1, duration_s=20.0, seed=3), log=lambda _: None
    )
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk == json.loads(json.dumps(summary))
    (entry,) = on_disk["sequences"]
    assert entry["frames"] == 600 and entry["rig"] == "mixamo"
    assert (tmp_path / entry["file"]).is_file()
    # Standing still keeps the camera at its standing height; lowered actions bring it down.
    actions = entry["actions"]
    assert abs(actions["idle"]["g_mean"] - 1.0) < 0.03
    lowered = [a for a in ("sit", "squat", "kneel_one", "kneel_both") if a in actions]
    assert lowered and all(actions[a]["g_mean"] < 0.85 for a in lowered)
    # The head camera looks forward: the head keypoint itself is never in view.
    assert entry["keypoint_in_view_fraction"]["head"] == 0.0
    # The synthetic dataset holds every frame, and the wearer is visible in some of them.
    assert on_disk["dataset"]["frames"] == 600 and on_disk["dataset"]["sequences"] == 1
    assert 0.05 < on_disk["dataset"]["any_body_part_visible"] <= 1.0
    assert (tmp_path / "dataset" / "manifest.json").is_file()
    for name in ("mhi.png", "self_view.png", "sample.png", "dataset/stats.png"):
        image = np.asarray(Image.open(tmp_path / name).convert("L"), dtype=float)
        assert image.shape[0] > 300 and image.shape[1] > 600 and image.std() > 10
