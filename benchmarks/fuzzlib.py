"""Fuzzing machinery for the readers of user files, shared by ``benchmarks/fuzz.py`` (thousands of
cases) and ``tests/fuzz/`` (a bounded number per reader).

Design. Each reader has a valid **seed** file made in code (:data:`READERS`), a **read**
function and a **plausibility check** of what it returns. A case is the seed after one to three
seeded mutations (:func:`mutate`: byte flips, deletions, insertions, truncation, line
duplication/deletion/swaps, number tokens replaced by nan/inf/huge/negative/empty values, and,
for JSON seeds, structure-aware mutations: a key dropped, a value of the wrong type, nested
garbage, deep nesting, huge integers). Case ``i`` of reader ``r`` with seed ``s`` is fully
determined by ``random.Random(f"{s}:{r}:{i}")``, so any reported case can be replayed with
:func:`run_case`.

Each case ends in one of:

* ``clear``: the reader raised its own egopose error class (a ``ValueError`` subclass:
  :class:`BVHError`, :class:`AsfAmcError` (ASF and AMC), :class:`TrajectoryError`,
  :class:`CameraFileError`, :class:`CheckpointError`, :class:`DatasetError`) and the message
  names the file (its folder path appears in it);
* ``accepted``: the reader returned, and the result passed the reader's plausibility check
  (finite arrays, sane sizes); a check may attach a *note* (why an odd but finite result is
  accepted by design), counted in ``notes``;
* ``implausible``: accepted, but the check failed (a failure);
* ``traceback``: any other exception, or the reader's class without the file in its message;
* ``hang``: the case ran over :data:`CASE_TIMEOUT_S` (``signal.setitimer``; main thread only).
"""

from __future__ import annotations

import json
import math
import random
import re
import signal
import tempfile
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from egopose.atomic import json_dumps
from egopose.camera import FisheyeCamera
from egopose.data.manifest import DatasetError, load_manifest
from egopose.device.camera_file import CameraFileError, read_camera_json
from egopose.device.readers import read_trajectory
from egopose.device.trajectory import TrajectoryError
from egopose.losses import LossWeights
from egopose.models import ModelConfig
from egopose.runs.config import DatasetIdentity, RunConfig, SplitIdentity, TrainOutcome, UpstreamRun
from egopose.runs.folder import read_run_config
from egopose.runs.tensors import CheckpointError
from egopose.runs.train_config import TrainConfig
from egopose.skeleton.amc_reader import load_amc
from egopose.skeleton.asf_reader import AsfAmcError, parse_asf, read_asf
from egopose.skeleton.bvh_header import BVHError
from egopose.skeleton.bvh_reader import load_bvh
from egopose.synthesis import storage

CASE_TIMEOUT_S = 2.0
OUTCOMES = ("clear", "accepted", "implausible", "traceback", "hang")


# -- seeds -------------------------------------------------------------------------------------


def _bvh_seed() -> str:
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


def _asf_seed() -> str:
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


def _amc_seed() -> str:
    lines = ["#!OML:ASF X:\\f\u00fcr Bonn\\seed.ASF", ":FULLY-SPECIFIED", ":DEGREES"]
    for f in range(4):
        lines += [str(f + 1), f"root {0.5 * f:.4f} 16.2 {0.3 * f:.4f} {2.0 * f:.3f} -1291.5 90.0"]
        for name, *_, dof in _ASF_BONES:
            if dof:
                vals = [(k + 1) * 7.5 * f - 400.0 * (k == 1) for k in range(len(dof.split()))]
                lines.append(f"{name} " + " ".join(f"{v:.4f}" for v in vals))
    return "\r\n".join(lines) + "\r\n"


_QUATS = ((0.0, 0.0, 0.0, 1.0), (0.0, 0.7071067811865476, 0.0, 0.7071067811865476))


def _tum_seed() -> str:
    rows = ["# timestamp tx ty tz qx qy qz qw"]
    for k in range(5):
        q = _QUATS[k % 2]
        rows.append(
            f"{100.0 + 0.05 * k:.4f} {0.1 * k:.3f} 1.5 {-0.2 * k:.3f} " + " ".join(map(str, q))
        )
    return "\n".join(rows) + "\n"


def _aria_seed() -> str:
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


def _euroc_seed() -> str:
    rows = [
        "#timestamp,p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []"
    ]
    for k in range(5):
        x, y, z, w = _QUATS[k % 2]
        rows.append(f"{1403636579758555392 + 5000000 * k},{0.1 * k:.3f},0.2,1.0,{w},{x},{y},{z}")
    return "\n".join(rows) + "\n"


def _colmap_seed() -> str:
    rows = ["# Image list with two lines of data per image:", "# Number of images: 4"]
    for k in range(4):
        x, y, z, w = _QUATS[k % 2]
        rows.append(f"{k + 1} {w} {x} {y} {z} {0.1 * k:.3f} 0.2 1.0 1 frame_{k:04d}.png")
        rows.append("10.5 20.5 -1 30.0 40.0 7" if k % 2 else "")
    return "\n".join(rows) + "\n"


def _camera_seed() -> str:
    cam = {"model": "kannala_brandt", "width": 640, "height": 480, "fx": 250.0, "fy": 251.0}
    cam |= {"cx": 319.5, "cy": 239.5, "k": [0.01, -0.002, 0.0003, -0.00004], "fov_deg": 190.0}
    return json.dumps(cam, indent=1)


def _run_config_seed() -> str:
    camera = FisheyeCamera.from_dict(json.loads(_camera_seed())).to_dict()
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


def _manifest_seed() -> str:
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
        "camera": json.loads(_camera_seed()),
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


# -- readers -----------------------------------------------------------------------------------


def _finite(*arrays: Any) -> bool:
    return all(np.all(np.isfinite(np.asarray(a, dtype=np.float64))) for a in arrays)


def _check_motion(m: Any) -> str | None:
    if not _finite(m.local_rotations, m.local_translations_m, m.skeleton.offsets_m):
        return "non-finite motion"
    if not (math.isfinite(m.fps) and m.fps > 0) or m.local_rotations.shape[0] < 1:
        return f"fps {m.fps} or {m.local_rotations.shape[0]} frames"
    if np.abs(m.local_translations_m).max() > 1e3:
        return "note: lengths over 1 km (finite; the reader bounds speed, not size)"
    return None


def _check_trajectory(t: Any) -> str | None:
    if not _finite(t.timestamps_s, t.Ts_world_cam) or t.num_frames < 1:
        return "non-finite or empty trajectory"
    if not np.all(np.diff(t.timestamps_s) > 0):
        return "timestamps do not increase"
    R = t.Ts_world_cam[:, :3, :3]
    if not np.allclose(R @ np.swapaxes(R, -1, -2), np.eye(3), atol=1e-5):
        return "rotations are not orthonormal"
    if np.abs(t.Ts_world_cam[:, :3, 3]).max() > 1e6 or t.timestamps_s[-1] - t.timestamps_s[0] > 1e7:
        return "note: positions over 1e6 or a span over 1e7 s (finite; no bound by design)"
    return None


def _check_camera(c: Any) -> str | None:
    vals = [c.fx, c.fy, c.cx, c.cy, *c.k, c.fov_deg]
    if not _finite(vals):
        return f"non-finite intrinsics {vals}"
    if not (0 < c.width <= 100_000 and 0 < c.height <= 100_000):
        return f"image size {c.width}x{c.height}"
    if not (c.fx > 0 and c.fy > 0 and 0 < c.fov_deg <= 360):
        return f"fx {c.fx} fy {c.fy} fov {c.fov_deg}"
    return None


def _check_run_config(c: Any) -> str | None:
    json_dumps(c.to_dict())  # must serialise back
    if c.step is not None and c.step < 0:
        return f"step {c.step} < 0"
    return None


def _check_manifest(result: Any) -> str | None:
    merged, ordered = result
    if merged["totals"]["sequences"] != len(ordered):
        return "totals disagree with the sequences"
    if any(rec["frames"] < 0 for _, rec in ordered):
        return "negative frame count"
    if merged["totals"]["frames"] > 10**9:
        return "note: frame counts over 1e9 (the files are checked by egopose check, not here)"
    return None


def _check_asf(a: Any) -> str | None:
    if not _finite(a.offsets, a.root_C, *[b.C for b in a.bones]) or a.num_joints < 2:
        return "non-finite skeleton or no bones"
    Cs = np.array([b.C for b in a.bones])
    if not np.allclose(Cs @ np.swapaxes(Cs, -1, -2), np.eye(3), atol=1e-9):
        return "bone axes are not rotations"
    if not (math.isfinite(a.units_to_m) and a.units_to_m > 0):
        return f"units_to_m {a.units_to_m}"
    if np.abs(a.offsets * a.units_to_m).max() > 1e3:
        return "note: lengths over 1 km (finite; no bound on size by design)"
    return None


def _read_bvh(path: Path) -> Any:
    return load_bvh(path)


def _read_asf(path: Path) -> Any:
    return read_asf(path)


def _read_amc(path: Path) -> Any:
    # the AMC is mutated, its skeleton is the seed ASF (fuzzed on its own as "asf")
    return load_amc(path, parse_asf(_asf_seed(), "seed.asf"))


def _trajectory_reader(fmt: str) -> Callable[[Path], Any]:
    def read(path: Path) -> Any:
        kwargs: dict[str, Any] = {"fps": 30.0} if fmt == "colmap" else {}
        return read_trajectory(path, fmt, **kwargs)  # type: ignore[arg-type]

    return read


def _read_camera(path: Path) -> Any:
    return read_camera_json(path)


def _read_run_config(path: Path) -> Any:
    return read_run_config(path.parent)


def _read_manifest(path: Path) -> Any:
    return load_manifest(path.parent)


def _errors(name: str) -> tuple[type[BaseException], ...]:
    """The reader's own error classes (a clear error is one of these naming the file)."""
    if name == "bvh":
        return (BVHError,)
    if name in ("asf", "amc"):
        return (AsfAmcError,)
    if name in ("tum", "aria", "euroc", "colmap"):
        return (TrajectoryError,)
    return {"camera_json": (CameraFileError,), "run_config": (CheckpointError,)}.get(
        name, (DatasetError,)
    )


@dataclass(frozen=True)
class Reader:
    """One reader under fuzzing: its seed, the file name it reads, and how to check a result."""

    name: str
    filename: str
    seed: Callable[[], str]
    read: Callable[[Path], Any]
    check: Callable[[Any], str | None]
    is_json: bool = False


READERS: dict[str, Reader] = {
    r.name: r
    for r in (
        Reader("bvh", "clip.bvh", _bvh_seed, _read_bvh, _check_motion),
        Reader("asf", "skeleton.asf", _asf_seed, _read_asf, _check_asf),
        Reader("amc", "clip_001_120.amc", _amc_seed, _read_amc, _check_motion),
        Reader("tum", "traj.txt", _tum_seed, _trajectory_reader("tum"), _check_trajectory),
        Reader(
            "aria",
            "closed_loop_trajectory.csv",
            _aria_seed,
            _trajectory_reader("aria"),
            _check_trajectory,
        ),  # fmt: skip
        Reader("euroc", "data.csv", _euroc_seed, _trajectory_reader("euroc"), _check_trajectory),
        Reader(
            "colmap", "images.txt", _colmap_seed, _trajectory_reader("colmap"), _check_trajectory
        ),  # fmt: skip
        Reader("camera_json", "camera.json", _camera_seed, _read_camera, _check_camera, True),
        Reader(
            "run_config", "config.json", _run_config_seed, _read_run_config, _check_run_config, True
        ),  # fmt: skip
        Reader("manifest", "manifest.json", _manifest_seed, _read_manifest, _check_manifest, True),
    )
}


# -- mutations ---------------------------------------------------------------------------------

_NUMBER = re.compile(rb"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_TOKENS = (
    b"nan NaN inf -inf 1e308 -1e308 1e999 0 -0 -1 99999999999999999999999 1e-320 0x1f 1_0 + - . e5"
)
_TOKENS += b" 2147483648 -9223372036854775809 1e12 00000000000000000000000001"
_NUMBER_TOKENS = [b"", *_TOKENS.split()]
_INSERTS = [b"\x00", b"\xff\xfe", b"\r", b"\n", b"\t", b",", b"{", b"}", b"[", b"]", b'"', b"#"]
_INSERTS += [b"\xef\xbb\xbf", b"MOTION", b"End Site", b"JOINT X", b"\xe2\x80\xa8", b" ", b"\\"]
_JSON_VALUES: list[Any] = [None, True, False, "", "x", [], {}, 0, -1, 1.5, 10**12, -(10**12),
                           2**64, 1e308, float("nan"), float("inf"), [1, "a", None], {"a": {}},
                           "../../etc/passwd", "/abs/path", "a" * 300]  # fmt: skip


def _text_mutation(rng: random.Random, data: bytes) -> tuple[bytes, str]:
    n = len(data)
    kind = rng.choice(
        [
            "flip",
            "delete",
            "insert",
            "truncate",
            "dup_line",
            "drop_line",
            "swap_lines",
            "number",
            "number",
            "number",
            "repeat_line_many",
        ]  # fmt: skip
    )
    if n == 0:
        kind = "insert"
    if kind == "flip":
        i = rng.randrange(n)
        return data[:i] + bytes([data[i] ^ (1 << rng.randrange(8))]) + data[i + 1 :], f"flip@{i}"
    if kind == "delete":
        i = rng.randrange(n)
        k = rng.choice([1, 1, 2, 5, 20, 200])
        return data[:i] + data[i + k :], f"delete@{i}+{k}"
    if kind == "insert":
        i = rng.randrange(n + 1)
        ins = rng.choice(_INSERTS) if rng.random() < 0.7 else rng.randbytes(rng.randint(1, 8))
        return data[:i] + ins + data[i:], f"insert@{i}:{ins[:8]!r}"
    if kind == "truncate":
        i = rng.randrange(n)
        return data[:i], f"truncate@{i}"
    lines = data.split(b"\n")
    if kind in ("dup_line", "drop_line", "repeat_line_many"):
        i = rng.randrange(len(lines))
        if kind == "drop_line":
            return b"\n".join(lines[:i] + lines[i + 1 :]), f"drop_line{i}"
        times = 1 if kind == "dup_line" else rng.choice([10, 100, 1000])
        return b"\n".join(
            lines[: i + 1] + [lines[i]] * times + lines[i + 1 :]
        ), f"dup_line{i}x{times}"
    if kind == "swap_lines":
        i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
        lines[i], lines[j] = lines[j], lines[i]
        return b"\n".join(lines), f"swap_lines{i},{j}"
    spans = [m.span() for m in _NUMBER.finditer(data)]
    if not spans:
        return data, "number:none"
    a, b = rng.choice(spans)
    tok = rng.choice(_NUMBER_TOKENS)
    return data[:a] + tok + data[b:], f"number@{a}:{tok.decode()}"


def _json_paths(obj: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _json_paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += _json_paths(v, (*prefix, i))
    return out


def _json_mutation(rng: random.Random, data: bytes) -> tuple[bytes, str]:
    try:
        doc = json.loads(data)
    except (ValueError, RecursionError):
        return _text_mutation(rng, data)
    kind = rng.choice(["drop", "retype", "retype", "garbage", "deep", "dup_item", "rename"])
    if kind == "deep":
        depth = rng.choice([100, 1000, 100_000])
        text = json.dumps(doc)
        i = rng.randrange(len(text) + 1)
        return (text[:i] + "[" * depth + "]" * depth + text[i:]).encode(), f"deep{depth}@{i}"
    paths = [p for p in _json_paths(doc) if p]
    if not paths:
        return json.dumps(rng.choice(_JSON_VALUES)).encode(), "json:replace_root"
    path = rng.choice(paths)
    parent = doc
    for key in path[:-1]:
        parent = parent[key]
    last = path[-1]
    where = "/".join(map(str, path))
    if kind == "drop":
        del parent[last]
    elif kind == "retype":
        parent[last] = rng.choice(_JSON_VALUES)
    elif kind == "garbage":
        parent[last] = {"x": [rng.choice(_JSON_VALUES) for _ in range(3)], "y": parent[last]}
    elif kind == "dup_item" and isinstance(parent, list):
        parent.insert(last, parent[last])
    elif kind == "rename" and isinstance(parent, dict):
        parent[f"{last}_"] = parent.pop(last)
    else:
        parent[last] = rng.choice(_JSON_VALUES)
    return json.dumps(doc, indent=1).encode(), f"json:{kind}:{where}"


def mutate(rng: random.Random, seed: bytes, is_json: bool) -> tuple[bytes, list[str]]:
    """``seed`` after one to three mutations, and their descriptions."""
    data, names = seed, []
    for _ in range(rng.choice([1, 1, 1, 2, 3])):
        step = _json_mutation if is_json and rng.random() < 0.6 else _text_mutation
        data, name = step(rng, data)
        names.append(name)
    return data, names


# -- running -----------------------------------------------------------------------------------


class _Hang(BaseException):
    """Raised by the timer; a BaseException so that a reader's ``except Exception`` lets it by."""


def _alarm(signum: int, frame: Any) -> None:
    raise _Hang


@dataclass
class CaseResult:
    reader: str
    index: int
    mutations: list[str]
    outcome: str
    detail: str = ""
    seconds: float = 0.0


@dataclass
class ReaderSummary:
    cases: int = 0
    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(OUTCOMES, 0))
    notes: dict[str, int] = field(default_factory=dict)
    failures: list[CaseResult] = field(default_factory=list)
    max_case_s: float = 0.0


def classify(reader: Reader, path: Path, call: Callable[[], Any]) -> tuple[str, str]:
    """``(outcome, detail)`` of one call of a reader on ``path`` (module docstring)."""
    old = signal.signal(signal.SIGALRM, _alarm)
    start = time.monotonic()
    outer = signal.setitimer(signal.ITIMER_REAL, CASE_TIMEOUT_S)  # e.g. pytest-timeout's
    try:
        try:
            result = call()
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old)
            if outer[0] > 0:  # give the outer timer back what is left of it
                left = max(outer[0] - (time.monotonic() - start), 1e-3)
                signal.setitimer(signal.ITIMER_REAL, left, outer[1])
        problem = reader.check(result)
    except _Hang:
        return "hang", f"over {CASE_TIMEOUT_S} s"
    except _errors(reader.name) as exc:
        if str(path.parent) not in str(exc):
            return "traceback", f"{type(exc).__name__} without the file: {exc}"[:500]
        return "clear", str(exc)[:300]
    except Exception as exc:  # noqa: BLE001 - anything else is a failure to report
        tb = traceback.format_exception(type(exc), exc, exc.__traceback__)
        return "traceback", f"{type(exc).__name__}: {str(exc)[:300]}\n{''.join(tb[-3:])}"[:1500]
    if problem is not None and not problem.startswith("note: "):
        return "implausible", problem
    return "accepted", (problem or "")[6:]


def run_case(reader: Reader, index: int, seed: int, workdir: Path) -> CaseResult:
    """Case ``index`` of ``reader`` under fuzz seed ``seed``, in a fresh folder of ``workdir``."""
    rng = random.Random(f"{seed}:{reader.name}:{index}")
    data, names = mutate(rng, reader.seed().encode(), reader.is_json)
    folder = workdir / f"{reader.name}_{index}"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / reader.filename
    path.write_bytes(data)
    start = time.perf_counter()
    outcome, detail = classify(reader, path, lambda: reader.read(path))
    seconds = time.perf_counter() - start
    path.unlink()
    folder.rmdir()
    return CaseResult(reader.name, index, names, outcome, detail, seconds)


def fuzz_reader(reader: Reader, cases: int, seed: int = 0) -> ReaderSummary:
    """Run ``cases`` cases of ``reader``; failures (implausible, traceback, hang) are kept."""
    summary = ReaderSummary()
    with tempfile.TemporaryDirectory(prefix=f"fuzz_{reader.name}_") as tmp:
        for i in range(cases):
            res = run_case(reader, i, seed, Path(tmp))
            summary.cases += 1
            summary.counts[res.outcome] += 1
            summary.max_case_s = max(summary.max_case_s, res.seconds)
            if res.outcome in ("implausible", "traceback", "hang"):
                summary.failures.append(res)
            elif res.detail and res.outcome == "accepted":
                summary.notes[res.detail] = summary.notes.get(res.detail, 0) + 1
    return summary


def check_seed(reader: Reader) -> tuple[str, str]:
    """The outcome of the unmutated seed (must be ``accepted``)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / reader.filename
        path.write_text(reader.seed(), encoding="utf-8")
        return classify(reader, path, lambda: reader.read(path))
