"""The picture of docs/camera.md "Mounted cameras": a tilted frame before and after the remap.

One frame of a procedural wearer (the synthetic renderer, a shaded body over a sky fixed to world
directions) seen by a 220° 320-px camera pitched 30° down from the head camera, remapped into
the 180° 256-px training camera without the tilt (as ``egopose infer`` did before it knew the
mount), remapped through ``R_train_cam``, and the training camera's own view. Prints the mean
absolute difference of each remap from the training camera's view over the pixels both see.

Run once (writes ``docs/images/tilted_camera.png``)::

    .venv/bin/python benchmarks/tilted_camera_figure.py
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from egopose.camera import FisheyeCamera, head_camera
from egopose.device import LensRemap, tilt_rotation
from egopose.motion.procedural import generate_sequence
from egopose.skeleton.body import body_poses
from egopose.synthesis.body_model import build_primitives
from egopose.synthesis.body_shape import BodyShape
from egopose.synthesis.render import render_self_view
from egopose.viz import save_figure

ROOT = Path(__file__).resolve().parents[1]


def scene(prims, T_world_cam: np.ndarray, camera: FisheyeCamera, frame: int) -> np.ndarray:
    """RGB uint8: the shaded body over a sky fixed to world directions (any lens, same scene)."""
    out = render_self_view(prims, T_world_cam[None], camera, frames=[frame])
    d_cam = camera.pixel_rays()
    d_world = d_cam @ T_world_cam[:3, :3].T
    up = np.clip(d_world[..., 1], -1.0, 1.0)[..., None]
    sky = np.where(up > 0, [90, 140, 210], [120, 105, 80]) * (0.55 + 0.45 * np.abs(up))
    sky = sky + 25.0 * np.sin(6.0 * np.arctan2(d_world[..., 0], d_world[..., 2]))[..., None]
    lit = np.clip(-(out.normals_cam[0].numpy() * d_cam).sum(-1), 0.0, 1.0)[..., None]
    body = np.array([225, 170, 140]) * (0.35 + 0.65 * lit)
    img = np.where(out.mask[0].numpy()[..., None], body, sky) * camera.valid_mask()[..., None]
    return np.clip(img, 0, 255).astype(np.uint8)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "images" / "tilted_camera.png")
    ap.add_argument("--tilt-deg", type=float, default=30.0)
    args = ap.parse_args()

    body = body_poses(generate_sequence(3, 4.0, 30.0))
    prims, rig, frame = build_primitives(body, BodyShape()), head_camera(body), 100
    train = FisheyeCamera.from_fov(256, 256, 180.0)
    real = FisheyeCamera.from_fov(320, 320, 220.0)
    R = tilt_rotation(args.tilt_deg)
    T_train = rig.Ts_world_cam[frame]
    T_real = T_train.copy()
    T_real[:3, :3] = T_train[:3, :3] @ R
    recorded = scene(prims, T_real, real, frame)
    naive, turned = LensRemap.between(real, train), LensRemap.between(real, train, R)
    truth = scene(prims, T_train, train, frame)
    panels = [
        (recorded, f"recorded: 220° lens, {args.tilt_deg:g}° down"),
        (naive(recorded), "remapped, tilt ignored"),
        (turned(recorded), "remapped through R_train_cam"),
        (truth, "the training camera's own view"),
    ]
    both = (naive.map_x >= 0) & (turned.map_x >= 0)
    for img, name in panels[1:3]:
        err = np.abs(img.astype(np.float64) - truth)[both].mean()
        print(f"{name}: mean |difference| from the training view {err:.2f} grey levels")
    fig = Figure(figsize=(10.0, 2.85), dpi=100)
    for k, (img, caption) in enumerate(panels):
        ax = fig.add_subplot(1, 4, k + 1)
        ax.imshow(img, interpolation="nearest")
        ax.set_title(caption, fontsize=10)
        ax.set_axis_off()
    fig.tight_layout()
    print(f"wrote {save_figure(fig, args.out)} ({args.out.stat().st_size / 1024:.0f} kB)")


if __name__ == "__main__":
    main()
