"""The valid seed file of every reader under fuzzing (benchmarks/fuzzlib.py), made in code: a
small BVH, a CMU-like ASF skeleton and its AMC clip, trajectories in the TUM, Aria MPS, EuRoC and
COLMAP formats, a camera JSON, a run config and a dataset manifest. Each function returns the
file's text; each must be read and accepted as it is (tests/fuzz: ``check_seed``)."""

from __future__ import annotations

import json
from pathlib import Path

from egopose.atomic import json_dumps
from egopose.camera import FisheyeCamera
from egopose.losses import LossWeights
from egopose.models import ModelConfig
from egopose.runs.config import DatasetIdentity, RunConfig, SplitIdentity, TrainOutcome, UpstreamRun
from egopose.runs.train_config import TrainConfig
from egopose.synthesis import storage

__all__ = [
    "bvh_seed",
    "asf_seed",
    "amc_seed",
    "tum_seed",
    "aria_seed",
    "euroc_seed",
    "colmap_seed",
    "camera_seed",
    "run_config_seed",
    "manifest_seed",
]


def bvh_seed() -> str:
    lines = [
        "HIERARCHY",
        "ROOT Hips",
        "{",
        "  OFFSET 0.0 0.0 0.0",
        "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation",
        "  JOINT Spine",
        "  {",
        "    OFFSET 0.0 10.0 0.0",
        "    CHANNELS 3 Zrotation Xrotation Yrotation",
        "    JOINT Head",
        "    {",
        "      OFFSET 0.0 15.0 0.0",
        "      CHANNELS 3 Zrotation Xrotation Yrotation",
        "      End Site",
        "      {",
        "        OFFSET 0.0 5.0 0.0",
        "      }",
        "    }",
        "  }",
        "  JOINT LeftUpLeg",
        "  {",
        "    OFFSET 5.0 0.0 0.0",
        "    CHANNELS 3 Zrotation Xrotation Yrotation",
        "    End Site",
        "    {",
        "      OFFSET 0.0 -40.0 0.0",
        "    }",
        "  }",
        "}",
        "MOTION",
        "Frames: 4",
        "Frame Time: 0.0333333",
    ]
    for f in range(4):
        lines.append(
            f"{0.5 * f:.4f} 90.0000 {0.1 * f:.4f} {2.5 * f:.4f} {1.5 * f:.4f} -{0.5 * f:.4f} "
            + " ".join(f"{(k + 1) * 1.25 * f:.4f}" for k in range(9))
        )
    return "\n".join(lines) + "\n"


_ASF_BONES = (  # name, parent, direction, length, axis, dof (a small CMU-like tree)
    ("lowerback", "root", "0 1 0", 2.2, "0 0 0 XYZ", "rx ry rz"),
    ("head", "lowerback", "0.09 0.99 -0.06", 1.8, "10 -20 30 ZYX", "rx ry rz"),
    ("lfemur", "root", "0.342 -0.94 0", 7.3, "0 0 20 XYZ", "rx ry rz"),
    ("ltibia", "lfemur", "0.342 -0.94 0", 7.0, "0 0 20 XYZ", "rx"),
    ("lhumerus", "lowerback", "1 0 0", 4.8, "180 -30 -90 XYZ", "rz rx"),
    ("lhipjoint", "root", "0.57 -0.78 0.26", 2.3, "0 0 0 XYZ", ""),
)


def asf_seed() -> str:
    lines = ["# ASF f\u00fcr the fuzzer", ":version 1.10", ":name VICON", ":units", "  mass 1.0"]
    lines += ["  length 0.45", "  angle deg", ":documentation", "  text", ":root"]
    lines += ["   order TX TY TZ RX RY RZ", "   axis XYZ", "   position 0 0 0"]
    lines += ["   orientation 0 0 0", ":bonedata"]
    for k, (name, _, direction, length, axis, dof) in enumerate(_ASF_BONES):
        lines += ["  begin", f"     id {k + 1}", f"     name {name}", f"     direction {direction}"]
        lines += [f"     length {length}", f"     axis {axis}"]
        if dof:
            lines += [f"    dof {dof}", "    limits (-160.0 20.0)"]
            lines += ["           (-70.0 70.0)"] * (len(dof.split()) - 1)
        lines.append("  end")
    lines += [":hierarchy", "  begin", "    root lowerback lfemur lhipjoint", "    lowerback head"]
    lines += ["    lowerback lhumerus", "    lfemur ltibia", "  end"]
    return "\n".join(lines) + "\n"


def amc_seed() -> str:
    lines = ["#!OML:ASF X:\\f\u00fcr Bonn\\seed.ASF", ":FULLY-SPECIFIED", ":DEGREES"]
    for f in range(4):
        lines += [str(f + 1), f"root {0.5 * f:.4f} 16.2 {0.3 * f:.4f} {2.0 * f:.3f} -1291.5 90.0"]
        for name, *_, dof in _ASF_BONES:
            if dof:
                vals = [(k + 1) * 7.5 * f - 400.0 * (k == 1) for k in range(len(dof.split()))]
                lines.append(f"{name} " + " ".join(f"{v:.4f}" for v in vals))
    return "\r\n".join(lines) + "\r\n"


_QUATS = ((0.0, 0.0, 0.0, 1.0), (0.0, 0.7071067811865476, 0.0, 0.7071067811865476))


def tum_seed() -> str:
    rows = ["# timestamp tx ty tz qx qy qz qw"]
    for k in range(5):
        q = _QUATS[k % 2]
        rows.append(
            f"{100.0 + 0.05 * k:.4f} {0.1 * k:.3f} 1.5 {-0.2 * k:.3f} " + " ".join(map(str, q))
        )
    return "\n".join(rows) + "\n"


def aria_seed() -> str:
    head = "graph_uid,tracking_timestamp_us,utc_timestamp_ns,tx_world_device,ty_world_device,"
    head += "tz_world_device,qx_world_device,qy_world_device,qz_world_device,qw_world_device,"
    head += "gravity_x_world,gravity_y_world,gravity_z_world,quality_score"
    rows = [head]
    for k in range(5):
        q = _QUATS[k % 2]
        rows.append(
            f"g0,{1000000 + 33333 * k},{1700000000000000000 + 33333000 * k},{0.1 * k:.3f},"
            f"{0.05 * k:.3f},1.6," + ",".join(map(str, q)) + ",0,0,-9.81,1.0"
        )
    return "\n".join(rows) + "\n"


def euroc_seed() -> str:
    rows = [
        "#timestamp,p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []"
    ]
    for k in range(5):
        x, y, z, w = _QUATS[k % 2]
        rows.append(f"{1403636579758555392 + 5000000 * k},{0.1 * k:.3f},0.2,1.0,{w},{x},{y},{z}")
    return "\n".join(rows) + "\n"


def colmap_seed() -> str:
    rows = ["# Image list with two lines of data per image:", "# Number of images: 4"]
    for k in range(4):
        x, y, z, w = _QUATS[k % 2]
        rows.append(f"{k + 1} {w} {x} {y} {z} {0.1 * k:.3f} 0.2 1.0 1 frame_{k:04d}.png")
        rows.append("10.5 20.5 -1 30.0 40.0 7" if k % 2 else "")
    return "\n".join(rows) + "\n"


def camera_seed() -> str:
    cam = {"model": "kannala_brandt", "width": 640, "height": 480, "fx": 250.0, "fy": 251.0}
    cam |= {"cx": 319.5, "cy": 239.5, "k": [0.01, -0.002, 0.0003, -0.00004], "fov_deg": 190.0}
    return json.dumps(cam, indent=1)


def run_config_seed() -> str:
    camera = FisheyeCamera.from_dict(json.loads(camera_seed())).to_dict()
    dataset = DatasetIdentity(
        roots=("/data/egopose/tiny",),
        manifest_hash="a" * 64,
        camera=camera,
        train_subjects=("mixamo:procedural:0",),
        val_subjects=("mixamo:procedural:1",),
        train_frames=80,
        val_frames=16,
        head_to_camera_m=(0.0, 0.06, 0.1),
        split=SplitIdentity("subject", 0, 0, ("procedural",)),
        train_sequences=("procedural:0",),
    )
    config = RunConfig(
        stage="stage2",
        model=ModelConfig(),
        dataset=dataset,
        mask_source="shape_net",
        loss_weights=LossWeights(),
        upstream=(
            UpstreamRun("shape", Path("/runs/shape"), "b" * 64),
            UpstreamRun("stage1", Path("/runs/s1"), "c" * 64),
        ),
        kp1_noise_m=0.01,
        train=TrainConfig(stage="stage2", max_steps=10),
        code={"egopose": "0.1.0", "git": "deadbeef"},
        result=TrainOutcome(0.25, {"mpjpe_mm": 120.0}),
        step=10,
        weights_sha256="d" * 64,
    )
    return json_dumps(config.to_dict(), indent=1)


def manifest_seed() -> str:
    seqs = [
        {
            "id": f"procedural:{k}",
            "subject": f"mixamo:procedural:{k}",
            "source": "procedural",
            "config_hash": "e" * 64,
            "frames": 8,
            "file": f"sequences/procedural_{k}.npz",
            "file_sha256": f"{k}" * 64,
            "file_bytes": 12345,
        }
        for k in range(3)
    ]
    m = {
        "format": "egopose-synth",
        "format_version": 1,
        "config": {"fps": 30.0, "image_size": 32, "max_frames_per_sequence": 8, "seed": 1},
        "config_hash": "e" * 64,
        "camera": json.loads(camera_seed()),
        "sources": ["procedural:3"],
        "skipped": [{"id": "procedural:9", "reason": "too short"}],
        "split": {
            "method": "subject",
            "seed": 0,
            "train": ["procedural:0", "procedural:1"],
            "test": ["procedural:2"],
            "frames": {"train": 16, "test": 8},
        },
        "sequences": seqs,
    }
    m["format"], m["format_version"] = storage.FORMAT_NAME, storage.FORMAT_VERSION
    return json.dumps(m, indent=1)
