"""Tests for egopose.synthesis.appearance and .shading: materials, garment rules and Lambertian
shading, on an analytic sphere render (a RenderOutput look-alike, so the renderer is not needed)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pytest
import torch

from egopose.camera import FisheyeCamera
from egopose.synthesis.appearance import MATERIAL_SLOTS, Appearance, Material, sample_appearance
from egopose.synthesis.primitives import PART_NAMES
from egopose.synthesis.shading import ShadingConfig, sample_light_dirs, shade

CAM = FisheyeCamera.from_fov(96, 96, 180.0)


@dataclass
class SphereRender:
    """RenderOutput's fields for a sphere in front of the camera (duck-typed)."""

    mask: torch.Tensor
    depth_m: torch.Tensor
    labels: torch.Tensor
    normals_cam: torch.Tensor


def sphere_render(
    camera: FisheyeCamera = CAM,
    centre_cam: tuple[float, float, float] = (0.0, 0.0, 1.0),
    radius_m: float = 0.5,
    label: str = "torso",
    batch: int = 1,
) -> SphereRender:
    """Ray-sphere intersection per pixel: depth, outward normals, one part label."""
    d = camera.pixel_rays()
    c = np.asarray(centre_cam)
    b = d @ c
    disc = b * b - (c @ c - radius_m**2)
    hit = (disc >= 0) & (b > 0) & camera.valid_mask()
    t = np.where(hit, b - np.sqrt(np.maximum(disc, 0.0)), np.inf)
    p = d * np.where(hit, t, 0.0)[..., None]
    n = np.where(hit[..., None], (p - c) / radius_m, 0.0)
    labels = np.where(hit, PART_NAMES.index(label), 0).astype(np.uint8)

    def rep(x: np.ndarray, dtype: torch.dtype) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(x)).to(dtype).expand(batch, *x.shape).clone()

    return SphereRender(
        mask=rep(hit, torch.bool),
        depth_m=rep(t, torch.float32),
        labels=rep(labels, torch.uint8),
        normals_cam=rep(n, torch.float32),
    )


def solid(rgb: tuple[float, float, float]) -> Material:
    return Material("solid", rgb)


def plain_appearance(rgb=(0.8, 0.6, 0.4)) -> Appearance:
    m = solid(rgb)
    return Appearance(m, m, m, m)


def test_sphere_lit_from_camera_is_brighter_at_centre_and_follows_cosine() -> None:
    render = sphere_render(centre_cam=(0.0, 0.0, 1.5))  # silhouette at n·l = sin(19.5°) = 0.33
    cfg = ShadingConfig(ambient=(0.2, 0.2), intensity=(1.0, 1.0), tint=0.0)
    toward_camera = np.array([[0.0, 0.0, -1.0]])
    img = shade(
        render,
        plain_appearance(),
        np.random.default_rng(0),
        config=cfg,
        light_dirs_cam=toward_camera,
    )
    img = img[0].numpy()
    mask = render.mask[0].numpy()
    n = render.normals_cam[0].numpy()
    assert img.dtype == np.float32 and img.shape == (96, 96, 3)
    assert img.min() >= 0.0 and img.max() <= 1.0
    # Expected: albedo · (a + (1 - a) · max(0, n·l)), with n·l = -n_z.
    expected = np.array([0.8, 0.6, 0.4]) * (0.2 + 0.8 * np.clip(-n[..., 2], 0, 1))[..., None]
    np.testing.assert_allclose(img[mask], expected[mask], atol=1e-5)
    ncos = -n[..., 2]
    centre = img[mask & (ncos > 0.95)].mean()
    rim_ring = mask & (ncos < np.quantile(ncos[mask], 0.15))
    rim = img[rim_ring].mean()
    assert ncos[rim_ring].max() < 0.7
    assert centre > 1.3 * rim
    assert np.all(img[~mask] == 0.0)


def test_shade_is_seeded_and_per_frame_lights_differ() -> None:
    render = sphere_render(batch=3)
    app = sample_appearance(np.random.default_rng(5))
    a = shade(render, app, np.random.default_rng(1), camera=CAM)
    b = shade(render, app, np.random.default_rng(1), camera=CAM)
    c = shade(render, app, np.random.default_rng(2), camera=CAM)
    assert torch.equal(a, b)
    assert (a - c).abs().max() > 0.05
    # The three frames of one call see three different lights.
    assert (a[0] - a[1]).abs().max() > 0.01 and (a[1] - a[2]).abs().max() > 0.01


def test_sample_appearance_is_deterministic_and_varied() -> None:
    apps = [sample_appearance(np.random.default_rng(s)) for s in range(60)]
    assert sample_appearance(np.random.default_rng(3)) == apps[3]
    assert apps[0] != apps[1]
    assert {a.sleeves for a in apps} == {"sleeveless", "short", "long"}
    assert {a.legwear for a in apps} == {"shorts", "trousers"}
    patterns = {a.top.pattern for a in apps}
    assert {"solid", "stripes", "checks", "noise"} <= patterns
    skin_luma = [
        0.299 * a.skin.rgb[0] + 0.587 * a.skin.rgb[1] + 0.114 * a.skin.rgb[2] for a in apps
    ]
    assert max(skin_luma) - min(skin_luma) > 0.3  # light and dark skin tones


@pytest.mark.parametrize(
    ("sleeves", "legwear", "barefoot", "skin_parts"),
    [
        ("long", "trousers", False, {"head", "neck", "left_hand", "right_hand"}),
        (
            "short",
            "shorts",
            False,
            {
                "head",
                "neck",
                "left_hand",
                "right_hand",
                "left_forearm",
                "right_forearm",
                "left_shin",
                "right_shin",
            },
        ),
        (
            "sleeveless",
            "trousers",
            True,
            {"head", "neck", "left_hand", "right_hand", "left_forearm", "right_forearm"}
            | {"left_upper_arm", "right_upper_arm", "left_foot", "right_foot"},
        ),
    ],
)
def test_part_material_rules(
    sleeves: str, legwear: str, barefoot: bool, skin_parts: set[str]
) -> None:
    m = solid((0.5, 0.5, 0.5))
    ids = Appearance(m, m, m, m, sleeves, legwear, barefoot).part_material_ids()
    assert len(ids) == len(PART_NAMES) and ids[0] == -1
    by_name = dict(zip(PART_NAMES, ids, strict=True))
    assert {p for p, i in by_name.items() if i == MATERIAL_SLOTS.index("skin")} == skin_parts
    assert by_name["torso"] == MATERIAL_SLOTS.index("top")
    assert by_name["left_thigh"] == MATERIAL_SLOTS.index("bottom")
    assert (by_name["left_foot"] == MATERIAL_SLOTS.index("shoes")) == (not barefoot)


def test_each_part_gets_its_material_colour() -> None:
    """Unit albedo per slot, light from the camera: a part's colour is its slot's colour."""
    colours = {
        "skin": (0.9, 0.7, 0.6),
        "top": (0.1, 0.2, 0.9),
        "bottom": (0.2, 0.8, 0.1),
        "shoes": (0.5, 0.5, 0.5),
    }
    app = Appearance(
        *(solid(colours[s]) for s in MATERIAL_SLOTS), sleeves="short", legwear="shorts"
    )
    cfg = ShadingConfig(ambient=(1.0, 1.0), intensity=(0.0, 0.0), tint=0.0)
    for part, slot in [
        ("torso", "top"),
        ("left_forearm", "skin"),
        ("right_thigh", "bottom"),
        ("left_shin", "skin"),
    ]:
        render = sphere_render(label=part)
        img = shade(render, app, np.random.default_rng(0), config=cfg)[0]
        np.testing.assert_allclose(
            img[render.mask[0]].numpy(),
            np.tile(colours[slot], (int(render.mask.sum()), 1)),
            atol=1e-6,
        )


@pytest.mark.parametrize("pattern", ["stripes", "checks", "noise"])
def test_patterns_mix_the_two_colours(pattern: str) -> None:
    m = Material(
        pattern,
        (0.9, 0.9, 0.9),
        (0.1, 0.1, 0.1),
        period_m=0.05,
        axis=(1.0, 0.0, 0.0),
        axis2=(0.0, 1.0, 0.0),
    )
    app = Appearance(m, m, m, m)
    cfg = ShadingConfig(ambient=(1.0, 1.0), intensity=(0.0, 0.0), tint=0.0)
    render = sphere_render()
    img = shade(render, app, np.random.default_rng(0), camera=CAM, config=cfg)[0, ..., 0]
    vals = img[render.mask[0]].numpy()
    assert vals.min() >= 0.1 - 1e-6 and vals.max() <= 0.9 + 1e-6
    assert vals.std() > 0.1  # both colours present, not a flat blend
    if pattern != "noise":  # sharpened: most pixels near one of the two colours
        near = (np.abs(vals - 0.9) < 0.15) | (np.abs(vals - 0.1) < 0.15)
        assert near.mean() > 0.6


def test_stripe_period_in_metres_on_a_plane() -> None:
    """A plane at z = 1 m with stripes across x, period 0.1 m: the pattern repeats every 0.1 m."""
    d = CAM.pixel_rays()
    hit = (d[..., 2] > 0.2) & CAM.valid_mask()
    t = np.where(hit, 1.0 / np.where(hit, d[..., 2], 1.0), np.inf)
    render = SphereRender(
        mask=torch.from_numpy(hit)[None],
        depth_m=torch.from_numpy(t.astype(np.float32))[None],
        labels=torch.from_numpy(np.where(hit, 3, 0).astype(np.uint8))[None],
        normals_cam=torch.from_numpy(
            np.where(hit[..., None], [0.0, 0.0, -1.0], 0.0).astype(np.float32)
        )[None],
    )
    m = Material(
        "stripes",
        (1.0, 1.0, 1.0),
        (0.0, 0.0, 0.0),
        period_m=0.1,
        axis=(1.0, 0.0, 0.0),
        axis2=(0.0, 1.0, 0.0),
    )
    cfg = ShadingConfig(ambient=(1.0, 1.0), intensity=(0.0, 0.0), tint=0.0)
    img = shade(render, Appearance(m, m, m, m), np.random.default_rng(0), camera=CAM, config=cfg)[
        0, ..., 0
    ].numpy()
    x_m = (d[..., 0] * t)[hit]
    alt_weight = np.clip(0.5 + 0.5 * 4.0 * np.sin(2 * math.pi * x_m / 0.1), 0, 1)
    expected = 1.0 - alt_weight  # lerp(rgb = 1, alt_rgb = 0, weight)
    np.testing.assert_allclose(img[hit], expected, atol=2e-3)


def test_light_dirs_are_unit_and_lean_up() -> None:
    dirs = sample_light_dirs(np.random.default_rng(0), 2000)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-12)
    assert dirs[:, 1].mean() < -0.4  # image-up is -y in the camera frame


def test_empty_render_and_validation() -> None:
    render = sphere_render(centre_cam=(0.0, 0.0, -3.0))  # behind the camera: nothing visible
    assert not render.mask.any()
    out = shade(render, plain_appearance(), np.random.default_rng(0))
    assert out.shape == (1, 96, 96, 3) and not out.any()
    with pytest.raises(ValueError, match="pattern"):
        Material("zigzag", (0.1, 0.2, 0.3))
    with pytest.raises(ValueError, match="rgb"):
        Material("solid", (0.1, 1.2, 0.3))
    with pytest.raises(ValueError, match="sleeves"):
        replace(plain_appearance(), sleeves="elbow")
    with pytest.raises(ValueError, match="ambient"):
        ShadingConfig(ambient=(0.6, 0.2))
    bad = sphere_render()
    bad.labels = bad.labels[:, :10]
    with pytest.raises(ValueError, match="labels"):
        shade(bad, plain_appearance(), np.random.default_rng(0))


def test_shades_the_renderers_render_output() -> None:
    """The real RenderOutput type (fields only, no rendering) goes through shade unchanged."""
    from egopose.synthesis.render import RenderOutput

    s = sphere_render(batch=2)
    render = RenderOutput(
        mask=s.mask, depth_m=s.depth_m, labels=s.labels, normals_cam=s.normals_cam
    )
    app = sample_appearance(np.random.default_rng(0))
    out = shade(render, app, np.random.default_rng(1), camera=CAM)
    np.testing.assert_array_equal(
        out.numpy(), shade(s, app, np.random.default_rng(1), camera=CAM).numpy()
    )
    assert out[render.mask].min() > 0.0
    with pytest.raises(ValueError, match="normals_cam"):
        shade(
            RenderOutput(mask=s.mask, depth_m=s.depth_m, labels=s.labels),
            app,
            np.random.default_rng(1),
        )
