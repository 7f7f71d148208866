"""Rendering one sequence: from a motion source to the arrays and metadata of its file.

Design. :func:`synthesize_sequence` loads the body (a BVH file through the rig loader, or the
backend's procedural generator; a phase or speed variant resamples it), attaches the head
camera with the subject's mount jitter, and renders the self-view in batches of
``batch_frames``: mask, depth, part labels and normals from the backend's renderer, shaded with
the sequence's appearance, pasted on one of the sequence's backgrounds, augmented
photometrically and stored as JPEG (black outside the image circle, as a real fisheye records).
Keypoints and hand centres are projected and tested against the rendered depth
(:mod:`egopose.synthesis.visibility`). A strided source (``src.stride = k``) renders every
``k``-th frame of the loaded sequence only; its camera and motion history image are computed at
the full rate first, and ``mhi`` keeps all the loaded sequence's columns
(:mod:`egopose.synthesis.strides`).

Determinism: every draw comes from a ``SeedSequence(global seed, name)`` stream
(:func:`~egopose.synthesis.sources.seed_sequence`): the body shape and the mount jitter from
the subject (a variant draws its own body shape), the appearance, shading, backgrounds and
augmentation from the sequence id, a procedural motion from the group. A sequence's content
therefore depends on nothing but the config, the backend and the sequence itself.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from egopose.atomic import to_jsonable
from egopose.camera import HeadRigConfig, head_camera, sample_mount_jitter
from egopose.features import motion_history_image
from egopose.geometry import invert_transform, transform_points
from egopose.skeleton.keypoints import KEYPOINTS
from egopose.skeleton.types import BodyPoses
from egopose.synthesis import storage
from egopose.synthesis.backend import SynthBackend
from egopose.synthesis.backend import backend_array as _np
from egopose.synthesis.config import SynthConfig
from egopose.synthesis.image_circle import circle_u8
from egopose.synthesis.provenance import sequence_identity
from egopose.synthesis.sources import SequenceSource, seed_sequence
from egopose.synthesis.strides import stride_indices
from egopose.synthesis.visibility import (
    HAND_PARTS,
    KEYPOINT_PARTS,
    hand_centres_world,
    keypoint_visibility,
    part_table,
)

__all__ = ["SkipSequence", "jpeg_frames", "synthesize_sequence"]


class SkipSequence(Exception):
    """The sequence's input is bad (recorded, or fatal under --strict)."""


def _take_frames(body: BodyPoses, frames: np.ndarray | slice) -> BodyPoses:
    """``body`` at some of its frames (every per-frame array indexed by ``frames``)."""
    changes = {
        f.name: getattr(body, f.name)[frames]
        for f in dataclasses.fields(body)
        if isinstance(getattr(body, f.name), np.ndarray)
        and getattr(body, f.name).shape[:1] == (body.num_frames,)
    }
    return dataclasses.replace(body, **changes)


def _slice_body(body: BodyPoses, stop: int) -> BodyPoses:
    return body if stop >= body.num_frames else _take_frames(body, slice(0, stop))


def _load_body(src: SequenceSource, config: SynthConfig, backend: SynthBackend) -> BodyPoses:
    from egopose.motion.bvh_loading import load_body_poses
    from egopose.motion.resample import resample_motion
    from egopose.skeleton.body import body_poses
    from egopose.skeleton.mocap_errors import MocapFileError
    from egopose.skeleton.rig_mapping import RigMappingError

    if src.kind in ("bvh", "amc"):
        if src.phase_frames and not src.source_fps > 0:
            raise ValueError(f"{src.id}: a phase variant needs the file's rate (source_fps)")
        offset_s = src.phase_frames / src.source_fps if src.phase_frames else 0.0
        # An AMC file is read on the skeleton and at the rate discovery found for it.
        amc: dict[str, Any] = (
            {"asf": src.skeleton or None, "source_fps": src.source_fps or None}
            if src.kind == "amc"
            else {}
        )
        try:
            body = load_body_poses(
                Path(src.source),
                target_fps=config.fps,
                time_offset_s=offset_s,
                speed=src.speed,
                **amc,
            )
        except (MocapFileError, RigMappingError, ValueError, OSError) as exc:
            raise SkipSequence(f"{type(exc).__name__}: {exc}") from exc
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
        raise SkipSequence("no frames after loading")
    if config.max_frames_per_sequence is not None:
        body = _slice_body(body, config.max_frames_per_sequence)
    return body


@functools.lru_cache(maxsize=2)
def _shape_bank(fn: Callable[[int, int], Sequence[Any]], n: int, seed: int) -> tuple[Any, ...]:
    return tuple(fn(n, seed))


def jpeg_frames(rgb: np.ndarray, circle_u8: np.ndarray, quality: int) -> list[bytes]:
    """JPEG files of ``(B, H, W, 3)`` float RGB frames: clipped to ``[0, 1]`` (**in place**: the
    caller's frames are consumed), rounded to 8 bits (``rint(255 x)``, half to even, as OpenCV's
    float32 ``convertScaleAbs``), and black outside the image circle (``circle_u8``: 255 inside,
    0 outside, ``(H, W, 3)``), as a real fisheye records it whatever the augmentation did."""
    import cv2

    out = []
    for frame in rgb:
        np.clip(frame, 0.0, 1.0, out=frame)  # a frame at a time: no copy of the batch
        rgb8 = cv2.bitwise_and(cv2.convertScaleAbs(frame, alpha=255.0), circle_u8)
        out.append(storage.encode_jpeg_bgr(cv2.cvtColor(rgb8, cv2.COLOR_RGB2BGR), quality))
    return out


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
        SkipSequence: the input cannot be loaded (bad BVH, unmappable rig).
    """
    loaded = _load_body(src, config, backend)
    camera = config.camera()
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

    # The camera and the motion history image at the full rate of the loaded sequence; then
    # the stride keeps every k-th frame (egopose.synthesis.strides): the motion history keeps
    # all its columns, so a kept frame's window is the full-rate one ending at its frame_index.
    traj = head_camera(loaded, rig)
    Ts_full = np.asarray(traj.Ts_world_cam, dtype=np.float64)
    mhi = motion_history_image(Ts_full, loaded.height_m, traj.standing_cam_height_m)
    kept = stride_indices(loaded.num_frames, src.stride)
    body = loaded if src.stride == 1 else _take_frames(loaded, kept)
    N = body.num_frames
    Ts_world_cam = Ts_full[kept]
    Ts_cam_world = invert_transform(Ts_world_cam)
    kp_cam = transform_points(Ts_cam_world[:, None], np.asarray(body.keypoints_world_m))
    hands_cam = transform_points(Ts_cam_world[:, None], hand_centres_world(body))

    part_names = tuple(backend.part_names)
    own_kp = part_table(part_names, [KEYPOINT_PARTS[k] for k in KEYPOINTS])
    own_hand = part_table(part_names, HAND_PARTS)
    circle = circle_u8(camera)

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
            for _ in range(config.num_backgrounds(N))
        ]
    )
    for start in range(0, N, config.batch_frames):
        idx = np.arange(start, min(N, start + config.batch_frames))
        out = backend.render_self_view(prims, Ts_world_cam[idx], camera, frames=idx)
        mask = _np(out.mask).astype(bool, copy=False)
        depth = _np(out.depth_m)
        lab = _np(out.labels).astype(np.uint8, copy=False)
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
        rgb = _np(backend.photometric_augment(comp, rng_aug)).astype(np.float32, copy=False)
        if not rgb.flags.writeable:  # (a backend's read-only view: jpeg_frames clips in place)
            rgb = rgb.copy()
        jpegs.extend(jpeg_frames(rgb, circle, config.jpeg_quality))
        if progress is not None:
            progress(len(idx))

    offsets = np.zeros(N + 1, np.int64)
    offsets[1:] = np.cumsum([len(j) for j in jpegs])
    arrays: dict[str, np.ndarray] = {
        "frame_index": kept.astype(np.int32),
        "keypoints_body_m": np.asarray(body.keypoints_body_m, np.float32),
        "keypoints_cam_m": kp_cam.astype(np.float32),
        "f_body": np.asarray(traj.f_body, np.float32)[kept],
        "u_body": np.asarray(traj.u_body, np.float32)[kept],
        "Ts_world_cam": Ts_world_cam.astype(np.float32),
        "Ts_world_body": np.asarray(body.Ts_world_body, np.float32),
        "cam_height_m": np.asarray(traj.cam_height_m, np.float32)[kept],
        "g": (np.asarray(traj.cam_height_m)[kept] / traj.standing_cam_height_m).astype(np.float32),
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
        **sequence_identity(src),
        "rig": body.meta.get("rig", src.rig),
        "derived_keypoints": to_jsonable(body.meta.get("derived_keypoints", {})),
        "num_frames": N,
        "loaded_frames": loaded.num_frames,
        "fps": float(body.fps),
        "height_m": float(body.height_m),
        "standing_cam_height_m": float(traj.standing_cam_height_m),
        "image_size": [H, W],
        "camera": camera.to_dict(),
        "head_rig": dataclasses.asdict(rig),
        "body_shape_index": shape_index,
        "body_shape": to_jsonable(shape),
        "appearance": to_jsonable(appearance),
        "part_names": list(part_names),
        "keypoints": list(KEYPOINTS),
        "body_meta": to_jsonable(
            {k: body.meta.get(k) for k in ("original_height_m", "height_scale", "floor_offset_m")}
        ),
    }
    return arrays, meta
