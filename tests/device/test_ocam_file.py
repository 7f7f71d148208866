"""OCamCalib lenses and mounting rotations in camera files, and the lens remap from an OCamCalib
lens: a file loads as the camera it describes, a bad field is named with its file."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.special import bernoulli

from egopose.camera import FisheyeCamera, OCamCamera
from egopose.device import (
    CameraFileError,
    LensRemap,
    read_camera_file,
    read_camera_json,
    tilt_rotation,
)

OCAM = {"model": "ocamcalib", "width": 848, "height": 800, "cx": 417.520087, "cy": 387.121004,
        "poly": [-2.897359e02, 0.0, 1.773712e-03, -4.779778e-06, 1.018103e-08],
        "invpol": [427.002424, 206.233564, -39.709445, 48.598171, 4.746745, 3.325197, 37.758438,
                   -61.894414, -53.388516, 92.049649, 82.273816, -30.283246, -55.178129,
                   -21.427296, -2.733399],
        "c": 0.997625, "d": -0.000466, "e": -0.000096, "fov_deg": 190.0}  # fmt: skip


def _write(tmp_path: Path, doc: dict, name: str = "cam.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


def test_an_ocamcalib_file_loads_with_its_mounting(tmp_path: Path) -> None:
    got = read_camera_file(_write(tmp_path, OCAM))
    assert isinstance(got.lens, OCamCamera) and not got.mounted
    assert got.lens.to_dict() == OCAM
    np.testing.assert_array_equal(got.R_train_cam, np.eye(3))
    # The centre pixel (column cx, row cy) looks along the optical axis; c=d=e defaults.
    np.testing.assert_allclose(got.lens.unproject([OCAM["cx"], OCAM["cy"]]), [0, 0, 1], atol=1e-15)
    minimal = {k: OCAM[k] for k in ("model", "width", "height", "cx", "cy", "poly")}
    lens = read_camera_json(_write(tmp_path, minimal, "min.json"))
    assert isinstance(lens, OCamCamera) and (lens.c, lens.d, lens.e, lens.fov_deg) == (1, 0, 0, 180)
    # R_train_cam (rows) for any model: a camera pitched 30 degrees down.
    R = tilt_rotation(30.0)
    eq = {"model": "equidistant", "width": 64, "height": 64, "fx": 20.0, "fy": 20.0, "cx": 31.5,
          "cy": 31.5, "R_train_cam": R.tolist()}  # fmt: skip
    got = read_camera_file(_write(tmp_path, eq, "eq.json"))
    assert isinstance(got.lens, FisheyeCamera) and got.mounted
    np.testing.assert_allclose(got.R_train_cam, R, atol=1e-15)
    np.testing.assert_allclose(R[:, 2], [0.0, 0.5, math.sqrt(3) / 2], atol=1e-15)  # looks down


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"poly": None}, r"cam\.json: missing field\(s\) \['poly'\]"),
        ({"poly": "x"}, r"cam\.json: poly must be a list of numbers"),
        ({"poly": [289.7, 0.0, -1.7e-3]}, r"cam\.json: poly\[0\] must be < 0"),
        ({"invpol": [427.0, 150.0]}, r"cam\.json: invpol disagrees with poly by"),
        ({"xc": 387.1}, r"cam\.json: unknown field\(s\) \['xc'\]"),
        ({"width": 848.5}, r"cam\.json: width must be a positive integer"),
        ({"R_train_cam": [[1, 0], [0, 1]]}, r"cam\.json: field 'R_train_cam': .* 3x3"),
        ({"R_train_cam": [[1, 0, 0], [0, 1, 0], [0, 0, -1]]},
         r"cam\.json: field 'R_train_cam': R_train_cam is not a rotation matrix"),
    ],
)  # fmt: skip
def test_bad_fields_name_the_file_and_the_field(tmp_path: Path, change: dict, match: str) -> None:
    doc = {**OCAM, **change}
    doc = {k: v for k, v in doc.items() if v is not None}
    with pytest.raises(CameraFileError, match=match):
        read_camera_file(_write(tmp_path, doc))


def _equidistant_ocam(size: int, fov_deg: float) -> OCamCamera:
    """An OCamCalib lens equal to the equidistant ``r = f θ`` whose circle fills the image:
    ``z(ρ) = −ρ / tan(ρ/f)``, the Taylor series of ``−f · x cot x`` (x = ρ/f, to x¹⁶)."""
    f = (size / 2) / math.radians(fov_deg / 2)
    # x cot x = 1 − x²/3 − x⁴/45 − 2x⁶/945 − x⁸/4725 − ... (Bernoulli numbers)
    B = bernoulli(16)
    series = [(-4) ** n * B[2 * n] / math.factorial(2 * n) for n in range(9)]
    poly = [0.0] * 17
    for n, a in enumerate(series):
        poly[2 * n] = -f * a / f ** (2 * n)
    return OCamCamera(size, size, (size - 1) / 2, (size - 1) / 2, tuple(poly), fov_deg=fov_deg)


def test_remap_from_an_ocamcalib_lens_shows_the_target_view() -> None:
    source = _equidistant_ocam(200, 170.0)
    twin = FisheyeCamera.from_fov(200, 200, 170.0)
    rays = twin.pixel_rays()[twin.valid_mask()]
    assert np.abs(source.project(rays)[0] - twin.project(rays)[0]).max() < 1e-3  # the same lens
    target = FisheyeCamera.from_fov(96, 96, 160.0)
    remap = LensRemap.between(source, target)
    assert remap.prescale == 1 and remap.coverage == pytest.approx(1.0)
    want = LensRemap.between(twin, target)
    assert np.abs(remap.map_x - want.map_x).max() < 1e-3
    assert np.abs(remap.map_y - want.map_y).max() < 1e-3
    img = (np.arange(200 * 200 * 3) % 251).astype(np.uint8).reshape(200, 200, 3)
    assert remap(img).shape == (96, 96, 3)
