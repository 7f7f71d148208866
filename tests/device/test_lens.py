"""Lens remap: a scene seen through the source lens and remapped equals the target lens' view."""

from __future__ import annotations

import numpy as np
import pytest

from egopose.camera import FisheyeCamera
from egopose.device import LensRemap


def _sphere_image(camera: FisheyeCamera) -> np.ndarray:
    """An image of a smooth pattern fixed to ray directions (so any lens sees the same scene)."""
    d = camera.pixel_rays()
    img = np.stack([np.sin(2.0 * d[..., 0]), np.cos(3.0 * d[..., 1]), d[..., 2]], -1)
    img = (0.5 + 0.4 * img) * camera.valid_mask()[..., None]
    return (255.0 * img).astype(np.float32)


@pytest.mark.parametrize(
    "source",
    [
        FisheyeCamera.from_fov(384, 384, 200.0),
        FisheyeCamera(640, 480, 150.0, 150.0, 321.0, 238.5, (0.02, -0.01, 0.003, 0.0), 200.0),
        FisheyeCamera.from_fov(1024, 1024, 190.0),  # dense: area-averaged first
    ],
)
def test_remap_shows_the_same_scene_as_the_target_lens(source: FisheyeCamera) -> None:
    target = FisheyeCamera.from_fov(256, 256, 180.0)
    remap = LensRemap.between(source, target)
    assert remap.coverage == pytest.approx(1.0, abs=2e-3)
    assert remap.prescale == (3 if source.width == 1024 else 1)  # floor(308.8 / 81.5)
    got = remap(_sphere_image(source))
    want = _sphere_image(target)
    inner = target.theta_of_pixels() < np.radians(85.0)
    err = np.abs(got - want)[inner]
    assert err.mean() < 1.0 and np.percentile(err, 99) < 4.0  # of 255
    outside = ~target.valid_mask()
    assert np.all(got[outside] == 0)
    with pytest.raises(ValueError, match="source camera is"):
        remap(np.zeros((10, 10, 3), np.uint8))


def test_remap_of_a_narrow_lens_leaves_the_unseen_rim_black() -> None:
    source = FisheyeCamera.from_fov(300, 300, 120.0)
    target = FisheyeCamera.from_fov(128, 128, 180.0)
    remap = LensRemap.between(source, target)
    # The 120 deg lens sees the cap theta <= 60 deg of the target's hemisphere.
    theta = target.theta_of_pixels()[target.valid_mask()]
    assert remap.coverage == pytest.approx(float(np.mean(theta <= np.radians(60.0))), abs=0.01)
    out = remap(np.full((300, 300, 3), 200, np.uint8))
    assert out[64, 64].tolist() == [200, 200, 200] and out[64, 2].tolist() == [0, 0, 0]
