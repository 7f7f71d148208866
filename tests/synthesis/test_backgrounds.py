"""Tests for the backgrounds: procedural backgrounds (egopose.synthesis.procedural_backgrounds),
the ray-traced room (scene_tracing), photos remapped through the fisheye (photo_backgrounds),
and compositing (composite)."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from jaxtyping import TypeCheckError

from egopose.camera import FisheyeCamera
from egopose.synthesis.composite import composite
from egopose.synthesis.photo_backgrounds import (
    ImageFolderBackgrounds,
    photo_to_fisheye_maps,
    remap_photo_to_fisheye,
)
from egopose.synthesis.procedural_backgrounds import (
    BACKGROUND_KINDS,
    procedural_background,
    tileable_noise,
)
from egopose.synthesis.scene_tracing import (
    PLANE_NAMES,
    Room,
    level_R_world_cam,
    room_plane_ids,
    scene_ray_hits,
)

CAM = FisheyeCamera.from_fov(128, 128, 180.0)
VALID = CAM.valid_mask()

# Under the jaxtyping import hook (pytest --jaxtyping-packages) a wrong type or shape is caught at
# the call (TypeCheckError, naming the parameter) before the function's own ValueError.
REJECTED = (ValueError, TypeCheckError)


@pytest.mark.parametrize("kind", BACKGROUND_KINDS)
def test_procedural_background_circle_range_and_determinism(kind: str) -> None:
    imgs = [procedural_background(np.random.default_rng(s), CAM, kind=kind) for s in range(3)]
    again = procedural_background(np.random.default_rng(0), CAM, kind=kind)
    for img in imgs:
        assert img.shape == (128, 128, 3) and img.dtype == np.float32
        assert np.all(img[~VALID] == 0.0)  # exactly black outside the image circle
        assert img.min() >= 0.0 and img.max() <= 1.0
        assert img[VALID].std() > 0.03  # not a flat fill
    np.testing.assert_array_equal(imgs[0], again)
    assert np.abs(imgs[0] - imgs[1]).mean() > 0.02


def test_procedural_background_draws_all_kinds() -> None:
    """With kind=None the generator picks; over seeds the mean colour varies widely."""
    means = [procedural_background(np.random.default_rng(s), CAM)[VALID].mean() for s in range(12)]
    assert np.std(means) > 0.03
    with pytest.raises(ValueError, match="kind"):
        procedural_background(np.random.default_rng(0), CAM, kind="forest")


def test_scene_ray_hits_reference_distances() -> None:
    room = Room(half_x_m=2.0, half_z_m=3.0, height_m=2.5, boxes=((1.0, 0.0, -0.5, 1.5, 0.8, 0.5),))
    o = np.array([0.0, 1.6, 0.0])
    rays = np.array(
        [
            [0.0, -1.0, 0.0],  # straight down: floor at 1.6 m
            [0.0, 1.0, 0.0],  # up: ceiling at 0.9 m
            [-1.0, 0.0, 0.0],  # wall x = -2
            [0.0, 0.0, 1.0],  # wall z = +3
            [0.5, -1.0, 0.0],  # floor at x = 0.8, short of the box (x >= 1)
            [1.0, -0.9, 0.0],  # the box's side x = 1 at y = 0.7
            [1.2, -0.8, 0.0],  # the box's top y = 0.8 at x = 1.2
        ]
    )
    rays = rays / np.linalg.norm(rays, axis=1, keepdims=True)
    pid, t, face_axis, box_index = scene_ray_hits(rays, o, room)
    names = [PLANE_NAMES[i] for i in pid]
    assert names == ["floor", "ceiling", "wall_x_neg", "wall_z_pos", "floor", "box", "box"]
    np.testing.assert_allclose(t[:4], [1.6, 0.9, 2.0, 3.0], rtol=1e-6)
    np.testing.assert_allclose(t[4], math.hypot(0.8, 1.6), rtol=1e-6)
    np.testing.assert_allclose(t[5], math.hypot(1.0, 0.9), rtol=1e-6)
    np.testing.assert_allclose(t[6], math.hypot(1.2, 0.8), rtol=1e-6)
    assert list(face_axis[4:]) == [-1, 0, 1] and list(box_index[4:]) == [-1, 0, 0]
    # An open scene: down hits the ground at 1.6 m, up sees the sky.
    pid_o, t_o, _, _ = scene_ray_hits(rays[:2], o, None)
    assert [PLANE_NAMES[i] for i in pid_o] == ["floor", "sky"]
    assert t_o[0] == pytest.approx(1.6) and np.isinf(t_o[1])
    with pytest.raises(ValueError, match="inside the room"):
        scene_ray_hits(rays, np.array([5.0, 1.0, 0.0]), room)


def test_room_lower_image_sees_the_floor() -> None:
    """A level camera 1.6 m up in a 6 m × 6 m room: looking down is the floor, up never is."""
    room = Room(half_x_m=3.0, half_z_m=3.0, height_m=2.8)
    ids = room_plane_ids(CAM, room, level_R_world_cam(), np.array([0.0, 1.6, 0.0]))
    assert np.all(ids[~VALID] == -1)
    rays_world = CAM.pixel_rays() @ level_R_world_cam().T
    floor, ceiling = PLANE_NAMES.index("floor"), PLANE_NAMES.index("ceiling")
    # Rays more than 45° below the horizon meet the floor within 1.6 m horizontally (< 3 m).
    steep_down = VALID & (rays_world[..., 1] < -math.sin(math.radians(45)))
    steep_up = VALID & (rays_world[..., 1] > math.sin(math.radians(60)))
    assert steep_down.sum() > 500 and np.all(ids[steep_down] == floor)
    assert np.all(ids[steep_up] == ceiling)
    v = np.arange(128)[:, None] * np.ones((1, 128))
    upper, lower = VALID & (v < 63.5), VALID & (v > 63.5)
    assert not np.any(ids[upper] == floor)  # image up = world up for a level camera
    assert (ids[lower] == floor).mean() > 0.5
    # Pitching the head down 60° puts the floor in the image centre.
    ids_down = room_plane_ids(
        CAM, room, level_R_world_cam(pitch_down_rad=math.radians(60)), [0.0, 1.6, 0.0]
    )
    assert ids_down[64, 64] == floor and ids[64, 64] != floor


def test_level_camera_axes() -> None:
    R = level_R_world_cam(yaw_rad=math.pi / 2)
    np.testing.assert_allclose(R @ [0, 0, 1], [1, 0, 0], atol=1e-12)  # looks along +x
    np.testing.assert_allclose(R @ [0, -1, 0], [0, 1, 0], atol=1e-12)  # image up is world up
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_tileable_noise_is_periodic_and_standardised() -> None:
    tex = tileable_noise(np.random.default_rng(0), 64)
    assert tex.mean() == pytest.approx(0.0, abs=1e-5) and tex.std() == pytest.approx(1.0, abs=1e-4)
    # Seamless: the jump across the wrap is no larger than a typical neighbour step.
    inner = np.abs(np.diff(tex, axis=1)).mean()
    wrap = np.abs(tex[:, 0] - tex[:, -1]).mean()
    assert wrap < 2.0 * inner


# --------------------------------------------------------------------------------------------
# photos
# --------------------------------------------------------------------------------------------


def test_photo_maps_centre_and_straight_lines() -> None:
    cam = FisheyeCamera.from_fov(255, 255, 180.0)  # odd size: the centre pixel is the axis
    pw, ph, hfov = 300, 200, 90.0
    map_x, map_y = photo_to_fisheye_maps(cam, pw, ph, hfov)
    assert map_x[127, 127] == pytest.approx((pw - 1) / 2, abs=1e-3)
    assert map_y[127, 127] == pytest.approx((ph - 1) / 2, abs=1e-3)
    # A horizontal line in the photo (row 160) is a plane through the camera centre: the
    # fisheye pixels that show it have rays on that plane, and in the image they form a curve.
    photo = np.zeros((ph, pw, 3), np.float32)
    photo[159:162] = 1.0
    img = remap_photo_to_fisheye(photo, cam, hfov)
    f_p = (pw / 2) / math.tan(math.radians(hfov) / 2)
    on_line = img[..., 0] > 0.9
    rays = cam.pixel_rays()
    inside_photo = (np.abs(map_x - (pw - 1) / 2) < pw / 2 - 2) & (
        np.abs(map_y - (ph - 1) / 2) < ph / 2 - 2
    )
    sel = on_line & inside_photo & cam.valid_mask()
    assert sel.sum() > 40
    r = rays[sel]
    y_photo = f_p * r[:, 1] / r[:, 2] + (ph - 1) / 2
    np.testing.assert_allclose(y_photo, 160.0, atol=1.6)
    normal = np.array([0.0, 1.0, -(160.0 - (ph - 1) / 2) / f_p])
    normal /= np.linalg.norm(normal)
    assert np.abs(r @ normal).max() < 0.01  # coplanar rays: a great circle
    v, u = np.nonzero(sel)
    residual = v - np.polyval(np.polyfit(u, v, 1), u)
    assert np.abs(residual).max() > 3.0  # ...which the fisheye bends (not a straight line)
    # Row curvature: the line bows towards the image centre (barrel): its ends are higher.
    assert v[u == u.min()].mean() < v[np.abs(u - 127) <= 1].mean()


def test_photo_orientation_moves_the_photo() -> None:
    cam = FisheyeCamera.from_fov(255, 255, 180.0)
    R = cv2.Rodrigues(np.array([0.0, math.radians(30.0), 0.0]))[0]  # photo axis yawed 30°
    map_x, map_y = photo_to_fisheye_maps(cam, 300, 200, 90.0, R)
    uv, _ = cam.project(R @ np.array([0.0, 0.0, 1.0]))
    j, i = (int(round(c)) for c in uv)
    assert map_x[i, j] == pytest.approx(149.5, abs=1.0) and map_y[i, j] == pytest.approx(
        99.5, abs=1.0
    )


def _write_photos(folder: Path) -> None:
    rng = np.random.default_rng(0)
    for k in range(2):
        img = (rng.uniform(size=(60, 80, 3)) * 255).astype(np.uint8)
        img = cv2.resize(img, (240, 180), interpolation=cv2.INTER_CUBIC)
        cv2.imwrite(str(folder / f"photo_{k}.png"), img)


def test_image_folder_backgrounds(tmp_path: Path) -> None:
    _write_photos(tmp_path)
    (tmp_path / "notes.txt").write_text("not an image")
    bank = ImageFolderBackgrounds(tmp_path, CAM, seed=0)
    assert len(bank) == 2
    a = bank.sample(np.random.default_rng(3))
    b = bank.sample(np.random.default_rng(3))
    c = bank.sample(np.random.default_rng(4))
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).mean() > 0.01
    assert a.shape == (128, 128, 3) and a.dtype == np.float32
    assert np.all(a[~VALID] == 0.0) and a[VALID].std() > 0.05
    assert a.min() >= 0.0 and a.max() <= 1.0
    # The default generator (seeded in the constructor) is reproducible across instances.
    np.testing.assert_array_equal(
        ImageFolderBackgrounds(tmp_path, CAM, seed=7).sample(),
        ImageFolderBackgrounds(tmp_path, CAM, seed=7).sample(),
    )


def test_image_folder_errors_and_unreadable_files(tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FileNotFoundError, match="empty"):
        ImageFolderBackgrounds(empty, CAM)
    with pytest.raises(FileNotFoundError, match="missing"):
        ImageFolderBackgrounds(tmp_path / "missing", CAM)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "bad.png").write_bytes(b"this is not a png")
    with pytest.warns(UserWarning, match="bad.png"), pytest.raises(RuntimeError, match="broken"):
        ImageFolderBackgrounds(broken, CAM).sample(np.random.default_rng(0))
    _write_photos(broken)
    bank = ImageFolderBackgrounds(broken, CAM)
    with pytest.warns(UserWarning, match="bad.png"):
        rng = np.random.default_rng(0)
        imgs = [bank.sample(rng) for _ in range(12)]
    assert all(img[VALID].std() > 0.05 for img in imgs)


# --------------------------------------------------------------------------------------------
# compositing
# --------------------------------------------------------------------------------------------


def _layers(b: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    fg = rng.uniform(size=(b, 128, 128, 3)).astype(np.float32)
    yy, xx = np.mgrid[0:128, 0:128]
    mask = np.stack([(xx - 50 - 10 * k) ** 2 + (yy - 70) ** 2 < 30**2 for k in range(b)])
    mask[:, 120:, :] = True  # part of the mask falls outside the image circle
    bg = rng.uniform(size=(b, 128, 128, 3)).astype(np.float32)
    return fg, mask, bg


def test_composite_is_exact() -> None:
    fg, mask, bg = _layers()
    out = composite(fg, mask, bg, camera=CAM)
    assert isinstance(out, np.ndarray) and out.dtype == np.float32
    inside = VALID[None] & mask
    np.testing.assert_array_equal(out[inside], fg[inside])
    np.testing.assert_array_equal(out[VALID[None] & ~mask], bg[VALID[None] & ~mask])
    assert np.all(out[:, ~VALID] == 0.0)
    out_t = composite(
        torch.from_numpy(fg), torch.from_numpy(mask), torch.from_numpy(bg), camera=CAM
    )
    assert isinstance(out_t, torch.Tensor)
    np.testing.assert_array_equal(out_t.numpy(), out)
    shared = composite(fg, mask, bg[0], camera=CAM)  # one background for the batch
    np.testing.assert_array_equal(shared[0], out[0])


def test_composite_soft_edge_only_blends_the_inner_rim() -> None:
    fg, mask, bg = _layers()
    out = composite(fg, mask, bg, camera=CAM, soft_edge=True)
    eroded = (
        cv2.erode(
            mask[0].astype(np.uint8), np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE
        )
        > 0
    )
    rim = mask[0] & ~eroded & VALID
    np.testing.assert_array_equal(out[0][eroded & VALID], fg[0][eroded & VALID])
    np.testing.assert_array_equal(out[0][~mask[0] & VALID], bg[0][~mask[0] & VALID])
    # On the rim: a convex blend with alpha = fraction of the 3x3 neighbourhood in the mask.
    alpha = cv2.blur(mask[0].astype(np.float32), (3, 3), borderType=cv2.BORDER_REPLICATE)[..., None]
    expected = bg[0] + alpha * (fg[0] - bg[0])
    np.testing.assert_allclose(out[0][rim], expected[rim], atol=1e-6)
    assert np.all((alpha[rim] > 0.3) & (alpha[rim] < 1.0))


def test_composite_validates_shapes() -> None:
    fg, mask, bg = _layers()
    with pytest.raises(REJECTED, match="mask"):
        composite(fg, mask[:, :64], bg, camera=CAM)
    with pytest.raises(ValueError, match="camera"):
        composite(fg, mask, bg, camera=FisheyeCamera.from_fov(64, 64, 180.0))
