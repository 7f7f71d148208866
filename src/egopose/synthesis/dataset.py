"""The synthetic dataset builder behind ``egopose synth`` (paper 3.2.2, 3.5; docs/dataset.md).

Design. A build is three steps:

1. **Discover** (:mod:`egopose.synthesis.sources`): the ``--source`` specs become one ordered
   list of sequences with ids, subjects and frame estimates; unreadable BVH files are skipped
   with their reasons. The split (:mod:`egopose.synthesis.splits`) is fixed here, over the
   whole list, so every shard writes the same one. Each source first becomes its phase and
   playback-speed variants (``--phases``, ``--speeds``;
   :func:`~egopose.synthesis.sources.expand_variants`), sequences of their own that share the
   source's subject and record its id as their ``group``; the split keeps a group together.
2. **Synthesise** each sequence of this shard (index ``% N == I``), in-process or in a spawn
   pool of ``--workers`` processes: load the body (BVH via the rig loader, or the procedural
   generator), attach the head camera with the subject's mount jitter, and per frame render the
   self-view (mask, depth, part labels, normals; engineer A's renderer), shade it with the
   sequence's appearance, paste it on a background and augment it photometrically (engineer B's
   modules), then project the keypoints and the hand centres and test them against the rendered
   depth (:func:`keypoint_visibility`). The arrays go into ``sequences/<id>.npz``
   (:mod:`egopose.synthesis.storage`), atomically.
3. **Record** ``manifest.json`` (``manifest.shard-I-of-N.json`` for a shard) and
   ``splits.json``, atomically.

Determinism: every random draw comes from ``SeedSequence(global seed, name)`` streams
(:func:`~egopose.synthesis.sources.seed_sequence`): the body shape and the mount jitter from
the subject, the appearance, shading, backgrounds and augmentation from the sequence id (a
variant's own id: variants get new appearances and backgrounds), a procedural motion from the
group, so the output does not depend on the order, the shard or the number of workers (workers
use one torch thread each, the in-process path too, so float reductions are the same).

Resume: a sequence whose file exists and whose recorded ``config_hash`` (the content config,
the sequence id, the source file's sha256 and, for a variant, its phase and speed) matches is
not rebuilt. ``phases`` and ``speeds`` choose *which* sequences exist, not what any one holds,
so they are left out of the content config: changing them builds only the new variants.

Geometry follows docs/conventions.md: keypoints in the body-local frame, ``f``/``u`` the camera's
axes in that frame, ``T_world_cam`` in the OpenCV camera convention, pixel centres at integers.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import multiprocessing
import os
import subprocess
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from egopose.camera import FisheyeCamera, HeadRigConfig, head_camera, sample_mount_jitter
from egopose.features import motion_history_image
from egopose.geometry import invert_transform, transform_points
from egopose.skeleton.keypoints import KEYPOINTS
from egopose.skeleton.types import BodyPoses
from egopose.synthesis import storage
from egopose.synthesis.sources import (
    SPEED_RANGE,
    SequenceSource,
    SourceSpec,
    SourceSpecError,
    discover_sources,
    expand_variants,
    ids_of_sources,
    parse_source_spec,
    seed_sequence,
)
from egopose.synthesis.splits import SPLIT_METHODS, make_split

__all__ = [
    "HAND_LENGTH_RATIO",
    "HAND_PARTS",
    "KEYPOINT_PARTS",
    "BuildReport",
    "SynthBackend",
    "SynthConfig",
    "SynthError",
    "build_dataset",
    "code_version",
    "default_backend",
    "hand_centres_world",
    "keypoint_visibility",
    "parse_shard",
    "parse_speeds",
    "synthesize_sequence",
]

HAND_LENGTH_RATIO = 0.108
"""Hand length (wrist crease to the tip of the middle finger), fraction of stature (Drillis &
Contini 1966, via Winter 2009). The hand centre is half of it beyond the wrist when the rig has
no hand-end joint."""

KEYPOINT_PARTS: dict[str, tuple[str, ...]] = {
    "head": ("head", "neck"),
    "neck": ("neck", "head", "torso"),
    "spine": ("torso", "pelvis"),
    **{
        f"{s}_{name}": tuple(f"{s}_{p}" if p not in ("torso", "pelvis") else p for p in parts)
        for s in ("left", "right")
        for name, parts in (
            ("shoulder", ("torso", "upper_arm")),
            ("elbow", ("upper_arm", "forearm")),
            ("wrist", ("forearm", "hand")),
            ("hip", ("pelvis", "thigh")),
            ("knee", ("thigh", "shin")),
            ("ankle", ("shin", "foot")),
            ("toe", ("foot",)),
        )
    },
}
"""The body parts whose surface covers each keypoint (a joint centre lies inside them)."""

HAND_PARTS: tuple[tuple[str, ...], tuple[str, ...]] = (("left_hand",), ("right_hand",))

_HASH_EXCLUDE = ("backgrounds_dir", "phases", "speeds")


class SynthError(RuntimeError):
    """A build that cannot go on (a skipped file under ``--strict``, a bad argument)."""


@dataclass(frozen=True)
class SynthConfig:
    """What a dataset's content depends on (hashed into every sequence's ``config_hash``).

    Attributes:
        fps: frame rate the motion is resampled to.
        image_size: square image side (pixels); the camera is ``from_fov(size, size, fov_deg)``.
        fov_deg: the fisheye's field of view.
        seed: global seed.
        max_frames_per_sequence: keep at most this many frames per sequence (``None``: all).
        batch_frames: frames rendered per batch (affects memory; the random streams are drawn per
            batch, so it is part of the content).
        jpeg_quality: JPEG quality of the stored composites.
        occlusion_tolerance_m: a keypoint is occluded when the rendered surface at its pixel is
            nearer than the keypoint by more than this (the spec's "a few cm").
        own_part_depth_m: how far a keypoint may lie under the surface of its own parts
            (:data:`KEYPOINT_PARTS`): joint centres are inside the limbs, so their own surface is
            always nearer; a pixel labelled with one of the keypoint's own parts within this
            depth counts as visible.
        num_body_shapes: size of the body shape bank (the paper uses 190 meshes).
        backgrounds_dir: a folder of background photos (``None``: procedural backgrounds).
        backgrounds_per_sequence: each sequence draws this many backgrounds once and each frame
            pastes one of them at random (a procedural room costs 15-30 ms to trace, more than
            everything else per frame together; the shape net sees a new mix every sequence).
        phases: time phases per BVH source whose file rate is an integer multiple ``m`` of
            ``fps`` (at most ``m``, evenly spread: ``sources.phase_offsets``).
        speeds: playback speeds, each a sequence per phase (sorted, distinct, in
            :data:`~egopose.synthesis.sources.SPEED_RANGE`; ``s > 1`` plays faster).
    """

    fps: float = 30.0
    image_size: int = 256
    fov_deg: float = 180.0
    seed: int = 0
    max_frames_per_sequence: int | None = None
    batch_frames: int = 16
    jpeg_quality: int = 90
    occlusion_tolerance_m: float = 0.04
    own_part_depth_m: float = 0.20
    num_body_shapes: int = 190
    backgrounds_dir: str | None = None
    backgrounds_per_sequence: int = 8
    phases: int = 1
    speeds: tuple[float, ...] = (1.0,)

    def __post_init__(self) -> None:
        if not (isinstance(self.phases, int) and self.phases >= 1):
            raise ValueError(f"SynthConfig.phases must be an int >= 1, got {self.phases!r}")
        speeds = tuple(sorted(float(v) for v in self.speeds))
        lo, hi = SPEED_RANGE
        bad = [v for v in speeds if not (math.isfinite(v) and lo <= v <= hi)]
        if not speeds or bad or len(set(speeds)) != len(speeds):
            raise ValueError(
                f"SynthConfig.speeds must be distinct values in [{lo}, {hi}], got "
                f"{list(self.speeds)}"
            )
        object.__setattr__(self, "speeds", speeds)
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"SynthConfig.fps must be positive, got {self.fps}")
        if not (isinstance(self.image_size, int) and 16 <= self.image_size <= 4096):
            raise ValueError(
                f"SynthConfig.image_size must be an int in [16, 4096], got {self.image_size!r}"
            )
        if not 0 < self.fov_deg < 360:
            raise ValueError(f"SynthConfig.fov_deg must be in (0, 360), got {self.fov_deg}")
        if self.max_frames_per_sequence is not None and self.max_frames_per_sequence < 1:
            raise ValueError(
                "SynthConfig.max_frames_per_sequence must be >= 1, got "
                f"{self.max_frames_per_sequence}"
            )
        if self.batch_frames < 1:
            raise ValueError(f"SynthConfig.batch_frames must be >= 1, got {self.batch_frames}")
        if self.backgrounds_per_sequence < 1:
            raise ValueError(
                "SynthConfig.backgrounds_per_sequence must be >= 1, got "
                f"{self.backgrounds_per_sequence}"
            )
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(
                f"SynthConfig.jpeg_quality must be in [1, 100], got {self.jpeg_quality}"
            )
        if not self.occlusion_tolerance_m >= 0 or not self.own_part_depth_m >= 0:
            raise ValueError(
                "SynthConfig.occlusion_tolerance_m and own_part_depth_m must be >= 0, got "
                f"{self.occlusion_tolerance_m}, {self.own_part_depth_m}"
            )
        if self.num_body_shapes < 1:
            raise ValueError(
                f"SynthConfig.num_body_shapes must be >= 1, got {self.num_body_shapes}"
            )

    def camera(self) -> FisheyeCamera:
        return FisheyeCamera.from_fov(self.image_size, self.image_size, self.fov_deg)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class SynthBackend:
    """The renderer and appearance functions a build uses (the contract of issue 3).

    The default (:func:`default_backend`) binds ``egopose.synthesis.body_model``/``render``
    (engineer A) and ``appearance``/``backgrounds``/``augment`` (engineer B). Tests inject
    small ones. Every field must be a module-level function so that a spawn pool can pickle it.

    Attributes:
        part_names: label names, index = label id (0 = background).
        body_shape_bank: ``(n, seed) -> list of shapes``.
        build_primitives: ``(body, shape) -> primitives``.
        render_self_view: ``(prims, Ts_world_cam (B,4,4), camera, frames=idx) -> RenderOutput``
            with ``mask (B,H,W)``, ``depth_m (B,H,W)`` (along the ray, inf on background),
            ``labels (B,H,W)``, ``normals_cam``.
        sample_appearance: ``rng -> appearance``.
        shade: ``(render, appearance, rng, camera) -> (B,H,W,3)`` foreground RGB in [0, 1].
        background: ``(rng, camera, folder | None) -> (H,W,3)`` in [0, 1].
        composite: ``(fg, mask, backgrounds, camera=camera) -> (B,H,W,3)``.
        photometric_augment: ``(images, rng) -> images``.
        generate_motion: ``(seed, duration_s, fps) -> Motion | BodyPoses``. A speed variant
            resamples a returned Motion; a BodyPoses cannot be resampled, so the variant asks
            again at ``fps / speed`` and relabels it ``fps`` (right for a generator that samples
            a continuous-time motion, like the test backend's).
        name: recorded in the manifest and hashed into the content config.
    """

    part_names: tuple[str, ...]
    body_shape_bank: Callable[[int, int], Sequence[Any]]
    build_primitives: Callable[[BodyPoses, Any], Any]
    render_self_view: Callable[..., Any]
    sample_appearance: Callable[[np.random.Generator], Any]
    shade: Callable[[Any, Any, np.random.Generator, FisheyeCamera], Any]
    background: Callable[[np.random.Generator, FisheyeCamera, str | None], Any]
    composite: Callable[..., Any]
    photometric_augment: Callable[[Any, np.random.Generator], Any]
    generate_motion: Callable[[int, float, float], Any]
    name: str = "default"


# ---- the default backend: module-level wrappers (picklable) around engineers A and B --------


def _default_body_shape_bank(n: int, seed: int) -> Sequence[Any]:
    from egopose.synthesis.body_model import body_shape_bank

    return body_shape_bank(n=n, seed=seed)


def _default_build_primitives(body: BodyPoses, shape: Any) -> Any:
    from egopose.synthesis.body_model import build_primitives

    return build_primitives(body, shape)


def _default_render(prims: Any, Ts_world_cam: np.ndarray, camera: FisheyeCamera, **kw: Any) -> Any:
    from egopose.synthesis.render import render_self_view

    return render_self_view(prims, Ts_world_cam, camera, **kw)


def _default_sample_appearance(rng: np.random.Generator) -> Any:
    from egopose.synthesis.appearance import sample_appearance

    return sample_appearance(rng)


def _default_shade(
    render: Any, appearance: Any, rng: np.random.Generator, camera: FisheyeCamera
) -> Any:
    from egopose.synthesis.appearance import shade

    return shade(render, appearance, rng, camera=camera)


@functools.lru_cache(maxsize=4)
def _image_folder(folder: str, camera: FisheyeCamera) -> Any:
    from egopose.synthesis.backgrounds import ImageFolderBackgrounds

    return ImageFolderBackgrounds(folder, camera, 0)


def _default_background(rng: np.random.Generator, camera: FisheyeCamera, folder: str | None) -> Any:
    if folder is not None:
        return _image_folder(folder, camera).sample(rng)
    from egopose.synthesis.backgrounds import procedural_background

    return procedural_background(rng, camera)


def _default_composite(fg: Any, mask: Any, backgrounds: Any, *, camera: FisheyeCamera) -> Any:
    from egopose.synthesis.backgrounds import composite as _composite

    return _composite(fg, mask, backgrounds, camera=camera)


def _default_augment(images: Any, rng: np.random.Generator) -> Any:
    from egopose.synthesis.augment import photometric_augment

    return photometric_augment(images, rng)


def _default_generate_motion(seed: int, duration_s: float, fps: float) -> Any:
    from egopose.motion import generate_sequence

    return generate_sequence(seed, duration_s, fps=fps)


def default_backend() -> SynthBackend:
    """The contract's renderer (engineer A) and appearance (engineer B) functions."""
    from egopose.synthesis.body_model import PART_NAMES

    return SynthBackend(
        part_names=tuple(PART_NAMES),
        body_shape_bank=_default_body_shape_bank,
        build_primitives=_default_build_primitives,
        render_self_view=_default_render,
        sample_appearance=_default_sample_appearance,
        shade=_default_shade,
        background=_default_background,
        composite=_default_composite,
        photometric_augment=_default_augment,
        generate_motion=_default_generate_motion,
        name="default",
    )


# ---- pure helpers ------------------------------------------------------------------------------


def _np(x: Any) -> np.ndarray:
    """A torch tensor or array-like as a numpy array (detached, on the CPU)."""
    if hasattr(x, "detach"):
        return x.detach().cpu().numpy()
    return np.asarray(x)


def _part_table(part_names: Sequence[str], parts: Sequence[Sequence[str]]) -> np.ndarray:
    """``(K, L)`` bool: entry ``[k, l]`` says label ``l`` is one of point ``k``'s own parts."""
    table = np.zeros((len(parts), len(part_names)), dtype=bool)
    for k, names in enumerate(parts):
        for name in names:
            if name in part_names:
                table[k, part_names.index(name)] = True
    return table


def keypoint_visibility(
    p_cam: np.ndarray,
    camera: FisheyeCamera,
    depth_m: np.ndarray,
    labels: np.ndarray,
    own_parts: np.ndarray,
    *,
    occlusion_tolerance_m: float = 0.04,
    own_part_depth_m: float = 0.20,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project points and test them against a rendered depth map.

    A point is *in the field of view* when :meth:`FisheyeCamera.project` says it is valid, and
    *visible* when, in addition, the rendered surface at its pixel (nearest pixel centre) is not
    nearer than the point by more than ``occlusion_tolerance_m`` — or is a surface of one of the
    point's own parts at most ``own_part_depth_m`` nearer (a joint centre lies inside its limb,
    so that limb's own skin always hides it by the limb's radius). Depths are distances along
    the ray, as the renderer's ``depth_m``.

    Args:
        p_cam: ``(B, K, 3)`` points in the camera frame.
        camera: the camera.
        depth_m: ``(B, H, W)`` rendered depth along the ray (inf on background).
        labels: ``(B, H, W)`` part labels.
        own_parts: ``(K, L)`` bool table of each point's own labels.
        occlusion_tolerance_m: slack for a foreign surface in front of the point.
        own_part_depth_m: slack for the point's own parts.

    Returns:
        ``uv (B, K, 2)`` float64, ``in_fov (B, K)`` and ``visible (B, K)`` bool.
    """
    p_cam = np.asarray(p_cam, dtype=np.float64)
    B, K, _ = p_cam.shape
    uv, in_fov = camera.project(p_cam)
    uv = np.asarray(uv, dtype=np.float64)
    in_fov = np.asarray(in_fov, dtype=bool)
    H, W = depth_m.shape[1:]
    safe = np.where(np.isfinite(uv), uv, 0.0)
    col = np.clip(np.rint(safe[..., 0]).astype(np.int64), 0, W - 1)
    row = np.clip(np.rint(safe[..., 1]).astype(np.int64), 0, H - 1)
    b = np.broadcast_to(np.arange(B)[:, None], (B, K))
    surface_m = np.asarray(depth_m, dtype=np.float64)[b, row, col]
    label = np.asarray(labels).astype(np.int64)[b, row, col]
    dist_m = np.linalg.norm(p_cam, axis=-1)
    own = np.asarray(own_parts, dtype=bool)[np.arange(K)[None, :], label]
    unoccluded = surface_m >= dist_m - occlusion_tolerance_m
    own_surface = own & (surface_m >= dist_m - own_part_depth_m)
    visible = in_fov & (unoccluded | own_surface)
    return uv, in_fov, visible


def hand_centres_world(body: BodyPoses) -> np.ndarray:
    """``(N, 2, 3)`` left and right hand centres in the world.

    The midpoint of the wrist and the rig's hand-end joint (a fingertip) when the body carries
    it, else ``HAND_LENGTH_RATIO / 2 · height`` beyond the wrist along the forearm.
    """
    from egopose.skeleton.rig import RigMappingError, builtin_rig

    kp = np.asarray(body.keypoints_world_m, dtype=np.float64)
    ends: list[str | None] = [None, None]
    try:
        rig = builtin_rig(str(body.meta.get("rig", "")))
        ends = [rig.left_hand_end, rig.right_hand_end]
    except RigMappingError:
        pass
    out = np.empty((kp.shape[0], 2, 3))
    for s, side in enumerate(("left", "right")):
        wrist = kp[:, KEYPOINTS.index(f"{side}_wrist")]
        elbow = kp[:, KEYPOINTS.index(f"{side}_elbow")]
        end = ends[s]
        match = [i for i, n in enumerate(body.joint_names) if end and n.split(":")[-1] == end]
        if match and body.joints_world_m is not None:
            out[:, s] = 0.5 * (wrist + np.asarray(body.joints_world_m)[:, match[0]])
        else:
            d = wrist - elbow
            d /= np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
            out[:, s] = wrist + 0.5 * HAND_LENGTH_RATIO * body.height_m * d
    return out


def _slice_body(body: BodyPoses, stop: int) -> BodyPoses:
    if stop >= body.num_frames:
        return body
    changes = {
        f.name: getattr(body, f.name)[:stop]
        for f in dataclasses.fields(body)
        if isinstance(getattr(body, f.name), np.ndarray)
        and getattr(body, f.name).shape[:1] == (body.num_frames,)
    }
    return dataclasses.replace(body, **changes)


def _jsonable(x: Any) -> Any:
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: _jsonable(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    if x is None or isinstance(x, bool | int | float | str):
        return x
    return repr(x)


def _hash(data: Any) -> str:
    return hashlib.sha256(json.dumps(_jsonable(data), sort_keys=True).encode()).hexdigest()


def content_config(config: SynthConfig, backend: SynthBackend) -> dict[str, Any]:
    """What the content depends on: the config (less where backgrounds live), the backend name,
    the file format and the package version."""
    from egopose import __version__

    cfg = {k: v for k, v in config.to_dict().items() if k not in _HASH_EXCLUDE}
    cfg["backgrounds"] = "folder" if config.backgrounds_dir else "procedural"
    return {
        "config": cfg,
        "backend": backend.name,
        "format_version": storage.FORMAT_VERSION,
        "egopose_version": __version__,
    }


def sequence_config_hash(content: dict[str, Any], src: SequenceSource) -> str:
    """The hash a sequence file records: content config, id, source hash, kind and, for a
    variant only (so the real-time phase-0 sequence keeps the hash it had before variants
    existed), the group, phase and speed."""
    key = {**content, "id": src.id, "source_sha256": src.sha256, "kind": src.kind}
    if src.is_variant:
        key["variant"] = {"group": src.group, "phase_frames": src.phase_frames, "speed": src.speed}
    return _hash(key)


def code_version() -> dict[str, str | None]:
    """``egopose.__version__`` and the git commit of the source tree (``None`` if unknown)."""
    from egopose import __version__

    commit: str | None = None
    try:
        res = subprocess.run(
            ["git", "-C", str(Path(__file__).resolve().parent), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
        if res.returncode == 0:
            commit = res.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {"egopose_version": __version__, "git_commit": commit}


def parse_shard(text: str) -> tuple[int, int]:
    """``"I/N"`` → ``(I, N)`` with ``0 <= I < N``.

    Raises:
        ValueError: naming the bad value.
    """
    i_text, sep, n_text = text.partition("/")
    try:
        if not sep:
            raise ValueError
        index, count = int(i_text), int(n_text)
    except ValueError:
        raise ValueError(f"--shard {text!r}: want I/N with integers, e.g. 0/4") from None
    if count < 1 or not 0 <= index < count:
        raise ValueError(f"--shard {text!r}: want 0 <= I < N (0-based I), got I={index}, N={count}")
    return index, count


def parse_speeds(text: str) -> tuple[float, ...]:
    """``"0.85,1.0,1.15"`` → ``(0.85, 1.0, 1.15)`` (sorted; each in ``SPEED_RANGE``, distinct).

    Raises:
        ValueError: naming the bad value.
    """
    parts = [p.strip() for p in text.split(",")]
    out: list[float] = []
    for part in parts:
        try:
            value = float(part)
        except ValueError:
            raise ValueError(f"--speeds {text!r}: {part!r} is not a number") from None
        lo, hi = SPEED_RANGE
        if not (math.isfinite(value) and lo <= value <= hi):
            raise ValueError(f"--speeds {text!r}: {part} is outside [{lo}, {hi}]")
        if value in out:
            raise ValueError(f"--speeds {text!r}: {part} is given twice")
        out.append(value)
    return tuple(sorted(out))


# ---- one sequence ------------------------------------------------------------------------------


class _SkipSequence(Exception):
    """The sequence's input is bad (recorded, or fatal under --strict)."""


def _load_body(src: SequenceSource, config: SynthConfig, backend: SynthBackend) -> BodyPoses:
    from egopose.skeleton.body import body_poses, load_body_poses
    from egopose.skeleton.bvh import BVHError, resample_motion
    from egopose.skeleton.rig import RigMappingError

    if src.kind == "bvh":
        if src.phase_frames and not src.source_fps > 0:
            raise ValueError(f"{src.id}: a phase variant needs the file's rate (source_fps)")
        offset_s = src.phase_frames / src.source_fps if src.phase_frames else 0.0
        try:
            body = load_body_poses(
                Path(src.source), target_fps=config.fps, time_offset_s=offset_s, speed=src.speed
            )
        except (BVHError, RigMappingError, ValueError, OSError) as exc:
            raise _SkipSequence(f"{type(exc).__name__}: {exc}") from exc
    else:
        # The group's seed and duration: a speed variant plays its speed-1 sequence's motion
        # (the generator plans its actions to fit the duration, so a longer one is not a
        # continuation); under --max-frames-per-sequence a fast variant has fewer frames.
        motion_seed = int(seed_sequence(config.seed, "motion", src.group).generate_state(1)[0])
        duration_s = src.duration_s
        if config.max_frames_per_sequence is not None:
            duration_s = min(duration_s, (config.max_frames_per_sequence + 1) / config.fps)
        result = backend.generate_motion(motion_seed, duration_s, config.fps)
        if src.speed != 1.0 and isinstance(result, BodyPoses):
            again = backend.generate_motion(motion_seed, duration_s, config.fps / src.speed)
            result = dataclasses.replace(again, fps=float(config.fps))
        elif src.speed != 1.0:
            result = resample_motion(result, config.fps, speed=src.speed)
        body = result if isinstance(result, BodyPoses) else body_poses(result)
    if body.num_frames < 1:
        raise _SkipSequence("no frames after loading")
    if config.max_frames_per_sequence is not None:
        body = _slice_body(body, config.max_frames_per_sequence)
    return body


@functools.lru_cache(maxsize=2)
def _shape_bank(fn: Callable[[int, int], Sequence[Any]], n: int, seed: int) -> tuple[Any, ...]:
    return tuple(fn(n, seed))


def synthesize_sequence(
    src: SequenceSource,
    config: SynthConfig,
    backend: SynthBackend,
    *,
    progress: Callable[[int], None] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Render one sequence: the arrays of :data:`~egopose.synthesis.storage.SEQUENCE_ARRAYS`
    (less ``meta_json``) and the metadata.

    Raises:
        _SkipSequence: the input cannot be loaded (bad BVH, unmappable rig).
    """
    body = _load_body(src, config, backend)
    camera = config.camera()
    N = body.num_frames
    H = W = config.image_size

    # Subject-level draws: body shape and mount jitter (same for all of a subject's sequences).
    # A time-phase/speed variant is augmentation, so it draws its own body shape (body-shape
    # resampling); the plain sequence keeps the subject's.
    bank = _shape_bank(backend.body_shape_bank, config.num_body_shapes, config.seed)
    shape_key = src.id if src.is_variant else src.subject
    shape_index = int(seed_sequence(config.seed, "shape", shape_key).generate_state(1)[0]) % len(
        bank
    )
    shape = bank[shape_index]
    rig: HeadRigConfig = sample_mount_jitter(
        np.random.default_rng(seed_sequence(config.seed, "mount", src.subject))
    )
    # Sequence-level streams.
    rng_app, rng_shade, rng_bg, rng_aug = (
        np.random.default_rng(s) for s in seed_sequence(config.seed, "sequence", src.id).spawn(4)
    )
    appearance = backend.sample_appearance(rng_app)

    traj = head_camera(body, rig)
    Ts_world_cam = np.asarray(traj.Ts_world_cam, dtype=np.float64)
    Ts_cam_world = invert_transform(Ts_world_cam)
    kp_cam = transform_points(Ts_cam_world[:, None], np.asarray(body.keypoints_world_m))
    hands_cam = transform_points(Ts_cam_world[:, None], hand_centres_world(body))
    mhi = motion_history_image(Ts_world_cam, body.height_m, traj.standing_cam_height_m)

    part_names = tuple(backend.part_names)
    own_kp = _part_table(part_names, [KEYPOINT_PARTS[k] for k in KEYPOINTS])
    own_hand = _part_table(part_names, HAND_PARTS)
    circle = camera.valid_mask()

    prims = backend.build_primitives(body, shape)
    uv = np.empty((N, len(KEYPOINTS), 2))
    in_fov = np.empty((N, len(KEYPOINTS)), bool)
    visible = np.empty((N, len(KEYPOINTS)), bool)
    hand_uv = np.empty((N, 2, 2))
    hand_in_fov = np.empty((N, 2), bool)
    hand_visible = np.empty((N, 2), bool)
    masks = np.empty((N, H, W), bool)
    labels = np.empty((N, H, W), np.uint8)
    jpegs: list[bytes] = []
    backgrounds = np.stack(
        [
            _np(backend.background(rng_bg, camera, config.backgrounds_dir)).astype(np.float32)
            for _ in range(config.backgrounds_per_sequence)
        ]
    )
    for start in range(0, N, config.batch_frames):
        idx = np.arange(start, min(N, start + config.batch_frames))
        out = backend.render_self_view(prims, Ts_world_cam[idx], camera, frames=idx)
        mask = _np(out.mask).astype(bool)
        depth = _np(out.depth_m).astype(np.float64)
        lab = _np(out.labels).astype(np.uint8)
        if mask.shape != (len(idx), H, W):
            raise RuntimeError(
                f"renderer returned a mask of shape {mask.shape}, want {(len(idx), H, W)}"
            )
        masks[idx], labels[idx] = mask, lab
        tol = {
            "occlusion_tolerance_m": config.occlusion_tolerance_m,
            "own_part_depth_m": config.own_part_depth_m,
        }
        uv[idx], in_fov[idx], visible[idx] = keypoint_visibility(
            kp_cam[idx], camera, depth, lab, own_kp, **tol
        )
        hand_uv[idx], hand_in_fov[idx], hand_visible[idx] = keypoint_visibility(
            hands_cam[idx], camera, depth, lab, own_hand, **tol
        )
        fg = backend.shade(out, appearance, rng_shade, camera)
        bgs = backgrounds[rng_bg.integers(len(backgrounds), size=len(idx))]
        comp = backend.composite(_np(fg), mask, bgs, camera=camera)
        rgb = _np(backend.photometric_augment(comp, rng_aug)).astype(np.float32)
        # A real fisheye records black outside its image circle, whatever the augmentation did.
        rgb8 = np.rint(np.clip(rgb, 0.0, 1.0) * 255.0).astype(np.uint8) * circle[None, :, :, None]
        jpegs.extend(storage.encode_jpeg(img, config.jpeg_quality) for img in rgb8)
        if progress is not None:
            progress(len(idx))

    offsets = np.zeros(N + 1, np.int64)
    offsets[1:] = np.cumsum([len(j) for j in jpegs])
    arrays: dict[str, np.ndarray] = {
        "frame_index": np.arange(N, dtype=np.int32),
        "keypoints_body_m": np.asarray(body.keypoints_body_m, np.float32),
        "keypoints_cam_m": kp_cam.astype(np.float32),
        "f_body": np.asarray(traj.f_body, np.float32),
        "u_body": np.asarray(traj.u_body, np.float32),
        "Ts_world_cam": Ts_world_cam.astype(np.float32),
        "Ts_world_body": np.asarray(body.Ts_world_body, np.float32),
        "cam_height_m": np.asarray(traj.cam_height_m, np.float32),
        "g": (np.asarray(traj.cam_height_m) / traj.standing_cam_height_m).astype(np.float32),
        "mhi": np.ascontiguousarray(mhi.T, dtype=np.float32),
        "uv": uv.astype(np.float32),
        "in_fov": in_fov,
        "visible": visible,
        "hand_uv": hand_uv.astype(np.float32),
        "hand_in_fov": hand_in_fov,
        "hand_visible": hand_visible,
        "mask_bits": storage.pack_masks(masks),
        "labels": labels,
        "rgb_jpeg": np.frombuffer(b"".join(jpegs), np.uint8),
        "rgb_offsets": offsets,
    }
    meta = {
        "format": storage.FORMAT_NAME,
        "format_version": storage.FORMAT_VERSION,
        **_identity(src),
        "rig": body.meta.get("rig", src.rig),
        "num_frames": N,
        "fps": float(body.fps),
        "height_m": float(body.height_m),
        "standing_cam_height_m": float(traj.standing_cam_height_m),
        "image_size": [H, W],
        "camera": camera.to_dict(),
        "head_rig": dataclasses.asdict(rig),
        "body_shape_index": shape_index,
        "body_shape": _jsonable(shape),
        "appearance": _jsonable(appearance),
        "part_names": list(part_names),
        "keypoints": list(KEYPOINTS),
        "body_meta": _jsonable(
            {k: body.meta.get(k) for k in ("original_height_m", "height_scale", "floor_offset_m")}
        ),
    }
    return arrays, meta


# ---- the build ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Task:
    src: SequenceSource
    config: SynthConfig
    backend: SynthBackend
    path: Path
    config_hash: str


def _identity(src: SequenceSource) -> dict[str, Any]:
    """What names a sequence and its source, in the manifest record and the sequence's meta."""
    return {
        "id": src.id,
        "subject": src.subject,
        "group": src.group,
        "phase_frames": src.phase_frames,
        "speed": src.speed,
        "kind": src.kind,
        "source": src.source,
        "sha256": src.sha256,
    }


def _record(src: SequenceSource, frames: int, path: Path, config_hash: str) -> dict[str, Any]:
    return {
        **_identity(src),
        "frames": int(frames),
        "file": f"sequences/{path.name}",
        "config_hash": config_hash,
    }


def _existing(task: _Task) -> dict[str, Any] | None:
    if not task.path.is_file():
        return None
    meta = storage.read_sequence_meta(task.path)
    if meta is None or meta.get("config_hash") != task.config_hash:
        return None
    return _record(task.src, int(meta["num_frames"]), task.path, task.config_hash)


def _run_task(task: _Task, progress: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Build (or reuse) one sequence; returns its manifest record, or ``{"skipped": reason}``."""
    done = _existing(task)
    if done is not None:
        return {**done, "reused": True}
    try:
        arrays, meta = synthesize_sequence(task.src, task.config, task.backend, progress=progress)
    except _SkipSequence as exc:
        return {"id": task.src.id, "source": task.src.source, "skipped": str(exc)}
    meta["config_hash"] = task.config_hash
    storage.write_sequence(task.path, arrays, meta)
    return {**_record(task.src, meta["num_frames"], task.path, task.config_hash), "reused": False}


def _init_worker(threads: int) -> None:
    import torch

    torch.set_num_threads(threads)


@dataclass(frozen=True)
class BuildReport:
    """What a build did. ``built`` + ``reused`` = sequences written or kept this run;
    ``phases_limited`` maps each source that has fewer phases than asked to the reason."""

    out_dir: Path
    manifest_path: Path
    sequences: int
    frames: int
    built: int
    reused: int
    skipped: tuple[dict[str, str], ...]
    seconds: float
    phases_limited: dict[str, str] = dataclasses.field(default_factory=dict)


def _manifest_name(shard: tuple[int, int]) -> str:
    index, count = shard
    return "manifest.json" if count == 1 else f"manifest.shard-{index}-of-{count}.json"


def _iter_results(
    tasks: list[_Task], workers: int, bar: Any
) -> Iterator[tuple[_Task, dict[str, Any]]]:
    if workers <= 1 or len(tasks) <= 1:
        import torch

        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            for task in tasks:
                result = _run_task(task, progress=bar.update)
                if result.get("reused") or "skipped" in result:
                    bar.update(result.get("frames", 0))
                yield task, result
        finally:
            torch.set_num_threads(threads)
        return
    ctx = multiprocessing.get_context("spawn")
    # Scripts that call build_dataset(workers > 1) need an ``if __name__ == "__main__":`` guard.
    with ctx.Pool(workers, initializer=_init_worker, initargs=(1,)) as pool:
        for task, result in zip(tasks, pool.imap(_run_task, tasks), strict=True):
            bar.update(result.get("frames", 0))
            yield task, result


def build_dataset(
    sources: Sequence[str | SourceSpec],
    out_dir: str | os.PathLike[str],
    config: SynthConfig | None = None,
    *,
    split: str = "paper",
    train_only: Sequence[str] = (),
    shard: tuple[int, int] = (0, 1),
    workers: int = 1,
    strict: bool = False,
    progress: bool = True,
    backend: SynthBackend | None = None,
) -> BuildReport:
    """Build (or resume) a synthetic dataset in ``out_dir`` (layout: docs/dataset.md).

    Args:
        sources: ``bvh:DIR`` / ``procedural:N`` specs (strings or parsed).
        out_dir: the dataset folder (created).
        config: the content config (default :class:`SynthConfig()`).
        split: ``"paper"`` or ``"by-subject"``.
        train_only: sources (:func:`~egopose.synthesis.sources.source_name`, e.g.
            ``bandai_namco_1``) whose sequences are extra training data only: always on the train
            side, and the split is made over the other sources.
        shard: ``(I, N)``: build only sequences whose discovery index ``% N == I``.
        workers: processes (spawn); 1 builds in-process.
        strict: fail on the first skipped file instead of recording it.
        progress: show a tqdm bar (frames/s, ETA) on stderr.
        backend: renderer/appearance functions (default :func:`default_backend`).

    Returns:
        A :class:`BuildReport`.

    Raises:
        SynthError: bad arguments (before any work), or a skipped file under ``strict``.
    """
    import time

    from tqdm import tqdm

    t0 = time.perf_counter()
    config = SynthConfig() if config is None else config
    if split not in SPLIT_METHODS:
        raise SynthError(f"--split {split!r}: want one of {', '.join(SPLIT_METHODS)}")
    index, count = shard
    if count < 1 or not 0 <= index < count:
        raise SynthError(f"shard {index}/{count}: want 0 <= I < N")
    if workers < 1:
        raise SynthError(f"--workers must be >= 1, got {workers}")
    if not sources:
        raise SynthError("give at least one --source (bvh:DIR or procedural:N)")
    if config.backgrounds_dir is not None and not Path(config.backgrounds_dir).is_dir():
        raise SynthError(f"--backgrounds {config.backgrounds_dir}: not a folder")
    try:
        specs = [s if isinstance(s, SourceSpec) else parse_source_spec(s) for s in sources]
        bases, skipped = discover_sources(specs, seed=config.seed, fps=config.fps)
        sequences, limited = expand_variants(
            bases, phases=config.phases, speeds=config.speeds, fps=config.fps
        )
    except (SourceSpecError, ValueError) as exc:
        raise SynthError(str(exc)) from None
    if strict and skipped:
        raise SynthError(f"--strict: {skipped[0].source}: {skipped[0].reason}")
    if not sequences:
        raise SynthError(
            "no usable sequences: " + "; ".join(f"{s.source}: {s.reason}" for s in skipped)
        )
    backend = default_backend() if backend is None else backend
    try:
        pinned = ids_of_sources(list(train_only), specs, [dataclasses.asdict(s) for s in sequences])
    except ValueError as exc:
        raise SynthError(f"--train-only: {exc}") from None
    try:
        the_split = make_split(
            split,
            [s.id for s in sequences],
            subjects={s.id: s.subject for s in sequences},
            groups={s.id: s.group for s in sequences},
            frames={
                s.id: min(s.estimated_frames, config.max_frames_per_sequence or s.estimated_frames)
                for s in sequences
            },
            seed=config.seed,
            train_only=pinned,
        )
    except ValueError as exc:
        raise SynthError(str(exc)) from None

    out = Path(out_dir)
    seq_dir = out / "sequences"
    seq_dir.mkdir(parents=True, exist_ok=True)
    if count == 1:
        # An unsharded run owns the folder: drop temporaries an interrupted run left behind
        # (sharded runs may share the folder with running shards, so they leave them).
        for stale in seq_dir.glob(".*.npz.tmp"):
            stale.unlink(missing_ok=True)
    content = content_config(config, backend)
    mine = [s for i, s in enumerate(sequences) if i % count == index]
    tasks = [
        _Task(s, config, backend, seq_dir / f"{s.id}.npz", sequence_config_hash(content, s))
        for s in mine
    ]
    records: list[dict[str, Any]] = []
    late_skips: list[dict[str, str]] = []
    built = reused = 0
    total = sum(
        min(s.estimated_frames, config.max_frames_per_sequence or s.estimated_frames) for s in mine
    )
    with tqdm(
        total=total, unit="frame", desc="synth", disable=not progress, dynamic_ncols=True
    ) as bar:
        for task, result in _iter_results(tasks, workers, bar):
            if "skipped" in result:
                if strict:
                    raise SynthError(f"--strict: {result['source']}: {result['skipped']}")
                late_skips.append(
                    {"id": result["id"], "source": result["source"], "reason": result["skipped"]}
                )
                continue
            if result.pop("reused"):
                reused += 1
            else:
                built += 1
            records.append(result)
            bar.set_postfix_str(task.src.id, refresh=False)

    all_skipped = [dataclasses.asdict(s) for s in skipped] + late_skips
    manifest = {
        "format": storage.FORMAT_NAME,
        "format_version": storage.FORMAT_VERSION,
        "config": config.to_dict(),
        "content": content,
        "config_hash": _hash(content),
        "seed": config.seed,
        "code": code_version(),
        "camera": config.camera().to_dict(),
        "sources": [str(s) for s in specs],
        "source_files": {
            **{s.source: s.sha256 for s in sequences if s.kind == "bvh"},
            **{s.source: s.sha256 for s in skipped},
        },
        "shard": {"index": index, "count": count},
        "num_discovered": len(sequences),
        "variants": {
            "phases": config.phases,
            "speeds": list(config.speeds),
            "groups": len({s.group for s in sequences}),
            "phases_limited": limited,
        },
        "sequences": records,
        "skipped": all_skipped,
        "split": the_split.to_dict(),
        "totals": {"sequences": len(records), "frames": int(sum(r["frames"] for r in records))},
    }
    manifest_path = out / _manifest_name(shard)
    storage.write_json_atomic(out / "splits.json", the_split.to_dict())
    storage.write_json_atomic(manifest_path, manifest)
    return BuildReport(
        out_dir=out,
        manifest_path=manifest_path,
        sequences=len(records),
        frames=manifest["totals"]["frames"],
        built=built,
        reused=reused,
        skipped=tuple(all_skipped),
        seconds=time.perf_counter() - t0,
        phases_limited=limited,
    )
