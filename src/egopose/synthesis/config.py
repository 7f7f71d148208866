"""The content config of a synthetic dataset build: what every sequence's pixels and labels
depend on.

Design. :class:`SynthConfig` is frozen and validated in ``__post_init__``; its fields (less where
the background photos live and which variants exist, :mod:`egopose.synthesis.provenance`) are
hashed into every sequence's ``config_hash``, so a resumed build rebuilds exactly the sequences
whose content would change. :func:`parse_speeds` reads the ``--speeds`` option into the
``speeds`` field's form (sorted, distinct, in :data:`~egopose.synthesis.sources.SPEED_RANGE`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from egopose.camera import FisheyeCamera
from egopose.synthesis.sources import SPEED_RANGE

__all__ = ["SynthConfig", "parse_speeds"]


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
            (:data:`~egopose.synthesis.visibility.KEYPOINT_PARTS`): joint centres are inside
            the limbs, so their own surface is always nearer; a pixel labelled with one of the
            keypoint's own parts within this depth counts as visible.
        num_body_shapes: size of the body shape bank (the paper uses 190 meshes).
        backgrounds_dir: a folder of background photos (``None``: procedural backgrounds).
        backgrounds_per_sequence: each sequence draws at most this many backgrounds once and
            each frame pastes one of them at random (a procedural room costs 15-30 ms to trace,
            more than everything else per frame together; the shape net sees a new mix every
            sequence).
        frames_per_background: a sequence of ``N`` frames draws
            ``min(backgrounds_per_sequence, ceil(N / frames_per_background))`` backgrounds, so
            a short clip does not pay for eight (:meth:`num_backgrounds`).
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
    frames_per_background: int = 60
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
        if type(self.frames_per_background) is not int or self.frames_per_background < 1:
            raise ValueError(
                "SynthConfig.frames_per_background must be an int >= 1, got "
                f"{self.frames_per_background!r}"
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

    def num_backgrounds(self, frames: int) -> int:
        """How many backgrounds a sequence of ``frames`` frames draws (at least one)."""
        return max(1, min(self.backgrounds_per_sequence, -(-frames // self.frames_per_background)))

    def camera(self) -> FisheyeCamera:
        return FisheyeCamera.from_fov(self.image_size, self.image_size, self.fov_deg)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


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
