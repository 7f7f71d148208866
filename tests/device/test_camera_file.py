"""Camera calibration files: three spellings read alike; errors name the file and the field."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from egopose.camera import FisheyeCamera
from egopose.device import CameraFileError, read_camera_json


def test_camera_json_in_three_spellings(tmp_path: Path) -> None:
    cam = FisheyeCamera(640, 480, 200.0, 201.0, 319.5, 239.0, (0.01, -0.002, 0.0, 0.0), 190.0)
    ours = tmp_path / "ours.json"
    ours.write_text(json.dumps(cam.to_dict()))
    K, D = cam.to_opencv()
    ocv = tmp_path / "opencv.json"
    ocv.write_text(json.dumps({"model": "opencv_fisheye", "width": 640, "height": 480,
                               "K": K.tolist(), "D": D.tolist(), "fov_deg": 190.0}))  # fmt: skip
    for path in (ours, ocv):
        got = read_camera_json(path)
        assert got.to_dict() == cam.to_dict()
    eq = tmp_path / "eq.json"
    eq.write_text(json.dumps({"model": "equidistant", "width": 256, "height": 256, "fx": 81.5,
                              "fy": 81.5, "cx": 127.5, "cy": 127.5}))  # fmt: skip
    got = read_camera_json(eq)
    assert got.k == (0.0, 0.0, 0.0, 0.0) and got.fov_deg == 180.0 and got.fx == 81.5


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("{not json", r"bad\.json:1: not JSON"),
        ('{"model": "pinhole"}', r"bad\.json: field 'model' is 'pinhole'"),
        ('{"model": "opencv_fisheye", "width": 4, "height": 4, "K": [[1,0,0],[0,1,0],[0,0,1]]}',
         r"bad\.json: missing field\(s\) \['D'\]"),
        ('{"model": "equidistant", "width": 4, "height": 4, "fx": 1, "fy": 1, "cx": 1, "cy": 1,'
         ' "skew": 0}', r"bad\.json: unknown field\(s\) \['skew'\]"),
    ],
)  # fmt: skip
def test_camera_json_errors_name_the_file_and_field(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(CameraFileError, match=match):
        read_camera_json(path)
