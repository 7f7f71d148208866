"""Fresh composites for the shape net: new backgrounds, clothing, prints, empty views and sensors.

Why. A synthetic dataset renders each frame once, on one of a few backgrounds per sequence, so a
shape net trained on the stored composites sees the same few thousand images again and again and
learns the rooms as much as the wearer (docs/paper_protocol.md: foreground IoU 0.42 on the test
split, floor marked as body). The renderer's outputs make it cheap to build a new composite from a
stored one at every step: the mask says which pixels are the wearer, the part labels which part
each is, so the body can be cut out, re-dressed and pasted on a new background, and the image can
go through a different camera sensor, without rendering again.

What (each switch is a name of :data:`SHAPE_AUGMENTS`; the ablation turns them off one by one,
``benchmarks/shape_iou.py``):

* ``background``: with probability :attr:`ShapeAugment.background_prob`, the pixels outside the
  mask are replaced by a procedural background from a bank
  (:func:`egopose.synthesis.procedural_backgrounds.procedural_background` at the net's
  resolution, each drawn the first time it is used), rotated about the principal point by a
  random angle and mirrored with probability 1/2 (both keep the image circle);
* ``negatives``: with probability :attr:`ShapeAugment.negative_prob` the frame becomes a view
  with no body at all (a bank background, empty mask): the hard negatives that teach the net that
  a floor or a skin-coloured wall is not the wearer;
* ``recolour``: each body part's pixels get their own random per-channel gain and offset
  (clothing, skin tones and lighting the body model's materials do not have);
* ``prints``: stripes, checks or blobs of a random colour painted on one or two garment parts
  (prints and logos on clothing, watches on the forearm);
* ``sensor``: the photometric chain of the renderer with wider ranges
  (:func:`egopose.synthesis.augment.photometric_augment`: blur, vignetting, exposure, white
  balance, contrast, saturation, read and shot noise, gamma), then lateral chromatic aberration
  (red and blue scaled about the principal point by up to ±1.5 %) and re-encoding as JPEG at a
  random quality, as a real head-mounted camera delivers.

The mask changes only by ``negatives`` (emptied); every other step keeps it, because it only moves
colours (``tests/training/test_shape_augment.py``). Pixels outside the image circle stay 0. Images
are ``(B, H, W, 3)`` float32 in [0, 1], channels last (docs/conventions.md); the draws come from one
numpy generator in a fixed order, so the same generator state gives the same batch.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from egopose.camera import FisheyeCamera
from egopose.runs.train_config import SHAPE_AUGMENTS
from egopose.synthesis.augment import AugmentConfig, photometric_augment
from egopose.synthesis.primitives import PART_NAMES
from egopose.synthesis.procedural_backgrounds import procedural_background

__all__ = [
    "SENSOR_AUGMENT",
    "SHAPE_AUGMENTS",
    "BackgroundBank",
    "ShapeAugment",
    "recompose",
]

SENSOR_AUGMENT = AugmentConfig(
    exposure_stops=(-1.5, 1.0),
    white_balance=0.2,
    contrast=(0.6, 1.4),
    saturation=(0.4, 1.6),
    gamma=(0.7, 1.4),
    blur_prob=0.4,
    blur_sigma_px=(0.3, 1.5),
    vignetting=(0.0, 0.6),
    read_noise_std=(0.0, 0.03),
    shot_noise=(0.0, 0.05),
)
"""The ``sensor`` step's photometric ranges (wider than the renderer's own, ``AugmentConfig()``)."""

# Parts that wear clothes (``prints``): everything but the head, neck and hands.
_GARMENT_PARTS = tuple(
    p for p in PART_NAMES if p not in {"background", "head", "neck", "left_hand", "right_hand"}
)


@dataclass(frozen=True)
class ShapeAugment:
    """Which steps run and how often (module docstring).

    Attributes:
        enabled: the names of :data:`SHAPE_AUGMENTS` that run (any order; stored sorted by it).
        background_prob: probability of a new background (``background``).
        negative_prob: probability of an empty view (``negatives``).
        recolour_prob: probability that a frame's parts are recoloured (``recolour``).
        print_prob: probability of a print on a garment (``prints``).
        aberration_prob: probability of chromatic aberration (``sensor``).
        jpeg_prob: probability of a JPEG round trip (``sensor``), quality drawn in [25, 90].
    """

    enabled: tuple[str, ...] = SHAPE_AUGMENTS
    background_prob: float = 0.7
    negative_prob: float = 0.08
    recolour_prob: float = 0.6
    print_prob: float = 0.3
    aberration_prob: float = 0.3
    jpeg_prob: float = 0.3

    def __post_init__(self) -> None:
        unknown = sorted(set(self.enabled) - set(SHAPE_AUGMENTS))
        if unknown:
            raise ValueError(f"shape augment {unknown}: want names of {', '.join(SHAPE_AUGMENTS)}")
        object.__setattr__(
            self, "enabled", tuple(n for n in SHAPE_AUGMENTS if n in set(self.enabled))
        )
        for f in dataclasses.fields(self):
            if f.name != "enabled" and not 0.0 <= float(getattr(self, f.name)) <= 1.0:
                raise ValueError(f"ShapeAugment.{f.name} must be in [0, 1]")

    def on(self, name: str) -> bool:
        """Whether step ``name`` runs."""
        return name in self.enabled


class BackgroundBank:
    """``count`` procedural backgrounds seen through ``camera``, each float32 ``(H, W, 3)``.

    Background ``i`` is drawn from its own generator ``(seed, i)`` the first time it is used and
    kept, so the bank costs only what a run uses (about 10 ms per 128-px image) and the same
    seed gives the same bank. :meth:`draw` returns one rotated about the principal point and
    maybe mirrored, which keeps the image circle of a centred camera.
    """

    def __init__(self, camera: FisheyeCamera, count: int, seed: int) -> None:
        if count < 1:
            raise ValueError(f"a background bank needs count >= 1, got {count}")
        self.camera = camera
        self.count = int(count)
        self.seed = int(seed)
        self.centre = (float(camera.cx), float(camera.cy))
        self._images: dict[int, np.ndarray] = {}

    def image(self, i: int) -> np.ndarray:
        """Background ``i`` as drawn (no rotation)."""
        if i not in self._images:
            rng = np.random.default_rng([self.seed, 0xB6, i])
            self._images[i] = procedural_background(rng, self.camera).astype(np.float32)
        return self._images[i]

    def draw(self, rng: np.random.Generator) -> np.ndarray:
        """One background ``(H, W, 3)``: a bank image turned by a uniform angle, mirrored with
        probability 1/2."""
        image = self.image(int(rng.integers(self.count)))
        angle = float(rng.uniform(0.0, 360.0))
        flip = bool(rng.random() < 0.5)
        h, w = image.shape[:2]
        rot = cv2.getRotationMatrix2D(self.centre, angle, 1.0)
        out = cv2.warpAffine(image, rot, (w, h), flags=cv2.INTER_LINEAR)
        return np.ascontiguousarray(out[:, ::-1]) if flip else out


def _recolour(image: np.ndarray, labels: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Per-part random gain in [0.4, 1.6] and offset in [−0.15, 0.15] per channel (label 0, the
    background, unchanged)."""
    n = int(labels.max()) + 1
    gain = rng.uniform(0.4, 1.6, size=(n, 3)).astype(np.float32)
    offset = rng.uniform(-0.15, 0.15, size=(n, 3)).astype(np.float32)
    gain[0], offset[0] = 1.0, 0.0
    return np.clip(image * gain[labels] + offset[labels], 0.0, 1.0)


def _print_pattern(shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    """A random ``(H, W)`` bool pattern: stripes, checks or blobs."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    kind = int(rng.integers(3))
    period = float(rng.uniform(3.0, 14.0)) * max(h, w) / 128.0
    theta = float(rng.uniform(0.0, np.pi))
    a = xx * np.cos(theta) + yy * np.sin(theta)
    if kind == 0:
        return np.sin(2 * np.pi * a / period) > 0
    if kind == 1:
        b = -xx * np.sin(theta) + yy * np.cos(theta)
        return (np.sin(2 * np.pi * a / period) > 0) ^ (np.sin(2 * np.pi * b / period) > 0)
    centres = rng.uniform(0, [w, h], size=(int(rng.integers(3, 12)), 2))
    radius = float(rng.uniform(1.0, 4.0)) * max(h, w) / 128.0
    d2 = (xx[..., None] - centres[:, 0]) ** 2 + (yy[..., None] - centres[:, 1]) ** 2
    return (d2 < radius**2).any(-1)


def _prints(
    image: np.ndarray, labels: np.ndarray, garments: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """Paint one pattern of one random colour on one or two garment parts."""
    parts = rng.choice(garments, size=int(rng.integers(1, 3)), replace=False)
    where = np.isin(labels, parts) & _print_pattern(labels.shape, rng)
    colour = rng.uniform(0.0, 1.0, size=3).astype(np.float32)
    return np.where(where[..., None], colour, image)


def _aberration(
    image: np.ndarray, centre: tuple[float, float], rng: np.random.Generator
) -> np.ndarray:
    """Red and blue scaled about ``centre`` by factors in [0.985, 1.015] (lateral aberration)."""
    out = image.copy()
    h, w = image.shape[:2]
    for channel in (0, 2):
        warp = cv2.getRotationMatrix2D(centre, 0.0, float(rng.uniform(0.985, 1.015)))
        out[..., channel] = cv2.warpAffine(
            np.ascontiguousarray(image[..., channel]), warp, (w, h), flags=cv2.INTER_LINEAR
        )
    return out


def _jpeg(image: np.ndarray, quality: int) -> np.ndarray:
    """A JPEG round trip at ``quality`` (RGB float in [0, 1] in and out)."""
    u8 = np.clip(image * 255.0 + 0.5, 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", u8[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("cv2.imencode could not encode the augmented frame")
    decoded = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    if decoded is None:
        raise RuntimeError("cv2.imdecode could not decode the augmented frame")
    return decoded[..., ::-1].astype(np.float32) / 255.0


def recompose(
    images: np.ndarray,
    masks: np.ndarray,
    labels: np.ndarray,
    *,
    part_names: Sequence[str],
    circle: np.ndarray,
    bank: BackgroundBank | None,
    rng: np.random.Generator,
    config: ShapeAugment = ShapeAugment(),
) -> tuple[np.ndarray, np.ndarray]:
    """New composites of a batch (module docstring).

    Args:
        images: ``(B, H, W, 3)`` float32 composites in [0, 1].
        masks: ``(B, H, W)`` bool foreground.
        labels: ``(B, H, W)`` integer part labels at the images' resolution (0 = background).
        part_names: the dataset's part names (label ``i`` is ``part_names[i]``).
        circle: ``(H, W)`` bool, the image circle (pixels outside are set to 0).
        bank: the backgrounds (needed when ``background`` or ``negatives`` is on).
        rng: the only source of randomness.
        config: the steps and their probabilities.

    Returns:
        ``(images, masks)``: float32 ``(B, H, W, 3)`` in [0, 1] and bool ``(B, H, W)``.

    Raises:
        ValueError: shapes disagree, or a background step is on without a bank.
    """
    b, h, w = masks.shape
    if images.shape != (b, h, w, 3) or labels.shape != (b, h, w) or circle.shape != (h, w):
        raise ValueError(
            f"recompose: images {images.shape}, masks {masks.shape}, labels {labels.shape} and "
            f"circle {circle.shape} disagree"
        )
    if bank is None and (config.on("background") or config.on("negatives")):
        raise ValueError("recompose: the background and negatives steps need a BackgroundBank")
    names = list(part_names)
    garments = np.array([names.index(p) for p in _GARMENT_PARTS if p in names], np.int64)
    out = np.array(images, dtype=np.float32)
    out_masks = np.array(masks, dtype=bool)
    labels = np.where(out_masks, labels, 0).astype(np.int64)
    for k in range(b):
        if config.on("recolour") and rng.random() < config.recolour_prob:
            out[k] = _recolour(out[k], labels[k], rng)
        if config.on("prints") and len(garments) and rng.random() < config.print_prob:
            out[k] = _prints(out[k], labels[k], garments, rng)
        negative = config.on("negatives") and rng.random() < config.negative_prob
        if negative or (config.on("background") and rng.random() < config.background_prob):
            assert bank is not None
            if negative:
                out_masks[k] = False
            out[k] = np.where(out_masks[k][..., None], out[k], bank.draw(rng))
    if config.on("sensor"):
        out[:, ~circle] = 0.0
        out = np.asarray(photometric_augment(out, rng, SENSOR_AUGMENT), dtype=np.float32)
        centre = (float((w - 1) / 2.0), float((h - 1) / 2.0))
        for k in range(b):
            if rng.random() < config.aberration_prob:
                out[k] = _aberration(out[k], centre, rng)
            if rng.random() < config.jpeg_prob:
                out[k] = _jpeg(out[k], int(rng.integers(25, 91)))
    out[:, ~circle] = 0.0
    return out, out_masks
