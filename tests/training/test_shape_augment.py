"""Fresh composites for the shape net (egopose.training.shape_augment): what each step changes."""

from __future__ import annotations

import numpy as np
import pytest

from egopose.camera import FisheyeCamera
from egopose.runs.train_config import SHAPE_AUGMENTS, TrainConfig
from egopose.training.shape_augment import BackgroundBank, ShapeAugment, recompose

PARTS = ["background", "head", "torso", "left_hand", "left_forearm", "right_thigh"]
N = 32


@pytest.fixture(scope="module")
def scene():
    camera = FisheyeCamera.from_fov(N, N)
    circle = np.asarray(camera.valid_mask(), bool)
    rng = np.random.default_rng(0)
    images = rng.uniform(0.2, 0.8, size=(6, N, N, 3)).astype(np.float32)
    images[:, ~circle] = 0.0
    masks = np.zeros((6, N, N), bool)
    masks[:, 20:, 8:24] = True
    masks &= circle
    labels = np.zeros((6, N, N), np.uint8)
    labels[:, 20:26, 8:24] = 2  # torso
    labels[:, 26:, 8:16] = 4  # left forearm
    labels[:, 26:, 16:24] = 3  # left hand
    bank = BackgroundBank(camera, 4, seed=3)
    return images, masks, labels, circle, bank


def _run(scene, enabled, seed=1, **probs):
    images, masks, labels, circle, bank = scene
    cfg = ShapeAugment(enabled=enabled, **probs)
    rng = np.random.default_rng(seed)
    return recompose(
        images, masks, labels, part_names=PARTS, circle=circle, bank=bank, rng=rng, config=cfg
    )


def test_nothing_enabled_is_the_identity(scene):
    out, masks = _run(scene, ())
    assert np.array_equal(out, scene[0]) and np.array_equal(masks, scene[1])


def test_background_keeps_the_body_and_replaces_the_rest(scene):
    images, masks0, _, circle, _ = scene
    out, masks = _run(scene, ("background",), background_prob=1.0)
    assert np.array_equal(masks, masks0)
    body = np.broadcast_to(masks0[..., None], out.shape)
    assert np.array_equal(out[body], images[body])
    outside = np.broadcast_to(~circle[None, ..., None], out.shape)
    assert np.all(out[outside] == 0.0)
    rest = np.broadcast_to((~masks0 & circle)[..., None], out.shape)
    assert np.mean(np.abs(out[rest] - images[rest])) > 0.05


def test_negatives_empty_the_mask(scene):
    out, masks = _run(scene, ("negatives",), negative_prob=1.0)
    assert masks.sum() == 0
    assert np.mean(np.abs(out - scene[0])[scene[1]]) > 0.05  # the body is gone


def test_recolour_and_prints_touch_only_body_pixels(scene):
    images, masks0, *_ = scene
    out, masks = _run(scene, ("recolour", "prints"), recolour_prob=1.0, print_prob=1.0)
    assert np.array_equal(masks, masks0)
    changed = np.abs(out - images).max(-1) > 1e-6
    assert changed.sum() > 0.5 * masks0.sum()
    assert not (changed & ~masks0).any()


def test_sensor_keeps_the_mask_and_the_black_outside(scene):
    _, masks0, _, circle, _ = scene
    out, masks = _run(scene, ("sensor",), aberration_prob=1.0, jpeg_prob=1.0)
    assert np.array_equal(masks, masks0)
    assert out.dtype == np.float32 and 0.0 <= out.min() and out.max() <= 1.0
    assert np.all(out[:, ~circle] == 0.0)


def test_same_generator_state_same_batch(scene):
    a, ma = _run(scene, SHAPE_AUGMENTS, seed=5)
    b, mb = _run(scene, SHAPE_AUGMENTS, seed=5)
    c, _ = _run(scene, SHAPE_AUGMENTS, seed=6)
    assert np.array_equal(a, b) and np.array_equal(ma, mb)
    assert not np.array_equal(a, c)


def test_bank_is_lazy_and_seeded():
    camera = FisheyeCamera.from_fov(N, N)
    a, b = BackgroundBank(camera, 100, seed=2), BackgroundBank(camera, 100, seed=2)
    assert np.array_equal(a.image(7), b.image(7))
    assert len(a._images) == 1
    assert not np.array_equal(a.image(7), a.image(8))


def test_bad_names_and_missing_bank_are_refused(scene):
    with pytest.raises(ValueError, match="colour"):
        ShapeAugment(enabled=("colour",))
    with pytest.raises(ValueError, match="TrainConfig.shape_augment"):
        TrainConfig(stage="shape", shape_augment=("colour",))
    images, masks, labels, circle, _ = scene
    with pytest.raises(ValueError, match="BackgroundBank"):
        recompose(
            images, masks, labels, part_names=PARTS, circle=circle, bank=None,
            rng=np.random.default_rng(0), config=ShapeAugment(enabled=("background",)),
        )  # fmt: skip


def test_train_config_orders_names_and_presets_turn_them_on():
    cfg = TrainConfig(stage="shape", shape_augment=("sensor", "background"))
    assert cfg.shape_augment == ("background", "sensor")
    assert TrainConfig.preset("shape", "cpu").shape_augment == SHAPE_AUGMENTS
    assert TrainConfig.from_dict({"stage": "shape"}).shape_augment == ()
