"""BVH reader/writer: hand-computed FK, channel orders, units, errors, shared data.

Resampling (and reading at a target rate) is tested in tests/motion/test_resample.py.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from egopose.motion.bvh_loading import load_motion
from egopose.skeleton.bvh_header import BVHError, parse_bvh_header, read_bvh_header
from egopose.skeleton.bvh_reader import load_bvh, parse_bvh
from egopose.skeleton.bvh_units import CMU_UNITS_TO_M
from egopose.skeleton.bvh_writer import write_bvh
from egopose.skeleton.types import Motion, Skeleton


def two_joint_bvh(root_order: str, root_rot_deg: dict[str, float], frame_time: float = 0.5) -> str:
    """Hips (6 ch, root order given) > Chest (offset 0 10 0, 3 ch ZYX) > End Site (0 0 5)."""
    rot = " ".join(str(float(root_rot_deg.get(a, 0.0))) for a in root_order)
    chans = " ".join(f"{a}rotation" for a in root_order)
    return f"""HIERARCHY
ROOT Hips
{{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition {chans}
  JOINT Chest
  {{
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    End Site
    {{
      OFFSET 0 0 5
    }}
  }}
}}
MOTION
Frames: 1
Frame Time: {frame_time}
1 2 3 {rot} 0 0 0
"""


def fk_by_name(m: Motion) -> dict[str, np.ndarray]:
    _, p = m.forward_kinematics()
    return {n: p[:, j] for j, n in enumerate(m.skeleton.names)}


# Hand-computed: Rx(90): (x,y,z)->(x,-z,y); Ry(90): (x,y,z)->(z,y,-x); Rz(90): (x,y,z)->(-y,x,z).
# Chest = root + R (0,10,0), End = Chest + R (0,0,5), in cm; root at (1,2,3) cm.
ORDER_CASES = [
    # ZYX, z=90 y=90: R = Rz Ry. Ry(0,10,0)=(0,10,0) -> Rz -> (-10,0,0);
    # (0,0,5) -> (5,0,0) -> (0,5,0)
    ("ZYX", {"Z": 90, "Y": 90}, (-10, 0, 0), (0, 5, 0)),
    # XYZ, y=90 z=90: R = Ry Rz. Rz(0,10,0)=(-10,0,0) -> Ry -> (0,0,10);
    # (0,0,5) -> (0,0,5) -> (5,0,0)
    ("XYZ", {"Z": 90, "Y": 90}, (0, 0, 10), (5, 0, 0)),
    # XYZ, x=90 y=90: R = Rx Ry. Ry(0,10,0)=(0,10,0) -> Rx -> (0,0,10);
    # (0,0,5) -> (5,0,0) -> (5,0,0)
    ("XYZ", {"X": 90, "Y": 90}, (0, 0, 10), (5, 0, 0)),
    # ZYX, y=90 x=90: R = Ry Rx. Rx(0,10,0)=(0,0,10) -> Ry -> (10,0,0); (0,0,5) -> (0,-5,0) -> same
    ("ZYX", {"X": 90, "Y": 90}, (10, 0, 0), (0, -5, 0)),
    # ZXY (Bandai's order), z=90 x=90: R = Rz Rx. Rx(0,10,0)=(0,0,10) -> Rz -> (0,0,10);
    # (0,0,5) -> (0,-5,0) -> (5,0,0)
    ("ZXY", {"Z": 90, "X": 90}, (0, 0, 10), (5, 0, 0)),
]


@pytest.mark.parametrize(("order", "angles", "chest_rel_cm", "end_rel_cm"), ORDER_CASES)
def test_fk_channel_order_hand_computed(order, angles, chest_rel_cm, end_rel_cm):
    m = parse_bvh(two_joint_bvh(order, angles), units_to_m=0.01)
    p = fk_by_name(m)
    root = np.array([0.01, 0.02, 0.03])
    chest = root + np.array(chest_rel_cm) / 100
    np.testing.assert_allclose(p["Hips"][0], root, atol=1e-12)
    np.testing.assert_allclose(p["Chest"][0], chest, atol=1e-12)
    np.testing.assert_allclose(p["Chest_End"][0], chest + np.array(end_rel_cm) / 100, atol=1e-12)
    assert m.skeleton.names == ("Hips", "Chest", "Chest_End")
    assert m.meta["end_sites"] == ("Chest_End",)
    assert m.meta["units_reason"] == "given by the caller"


def test_six_channel_child_replaces_offset_and_subsets():
    text = """HIERARCHY
ROOT Base
{
  OFFSET 100 200 300
  CHANNELS 1 Yrotation
  JOINT Hips
  {
    OFFSET 5 90 -450
    CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
    JOINT Spine
    {
      OFFSET 1 2 3
      CHANNELS 1 Yposition
      End Site
      {
        OFFSET 0 0 0
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.1
0 10 20 30 90 0 0 7
90 10 20 30 0 0 0 8
"""
    m = parse_bvh(text, units_to_m=0.01)
    p = fk_by_name(m)
    # Base: rotation only, so its translation is its OFFSET; Hips' channels replace its OFFSET.
    np.testing.assert_allclose(p["Base"], [[1, 2, 3]] * 2, atol=1e-12)
    np.testing.assert_allclose(p["Hips"][0], [1.1, 2.2, 3.3], atol=1e-12)
    # frame 1: Base Ry(90) maps (10,20,30) cm -> (30,20,-10) cm
    np.testing.assert_allclose(p["Hips"][1], [1.3, 2.2, 2.9], atol=1e-12)
    # Spine: only Yposition; x, z from its OFFSET. Frame 0: Hips Rz(90) maps (1,7,3) -> (-7,1,3).
    np.testing.assert_allclose(p["Spine"][0], [1.1 - 0.07, 2.21, 3.33], atol=1e-12)
    np.testing.assert_allclose(m.local_translations_m[1, 2], [0.01, 0.08, 0.03], atol=1e-12)
    np.testing.assert_allclose(p["Spine_End"], p["Spine"], atol=1e-12)


def test_end_site_name_collision_made_unique():
    # The End Site of A would be "A_End", which a later JOINT already uses.
    text2 = """HIERARCHY
ROOT A
{
  OFFSET 0 0 0
  CHANNELS 3 Xposition Yposition Zposition
  End Site
  {
    OFFSET 0 1 0
  }
  JOINT A_End
  {
    OFFSET 1 0 0
  }
}
MOTION
Frames: 1
Frame Time: 0.1
0 0 0
"""
    m2 = parse_bvh(text2, units_to_m=1.0)
    assert m2.skeleton.names == ("A", "A_End_2", "A_End")
    np.testing.assert_allclose(fk_by_name(m2)["A_End_2"][0], [0, 1, 0])


def _root_series_bvh(n: int, frame_time: float, x_of_i, yrot_of_i) -> str:
    rows = "\n".join(f"{x_of_i(i)} 0 0 {yrot_of_i(i)}" for i in range(n))
    return f"""HIERARCHY
ROOT R
{{
  OFFSET 0 0 0
  CHANNELS 4 Xposition Yposition Zposition Yrotation
  End Site
  {{
    OFFSET 0 0 1
  }}
}}
MOTION
Frames: {n}
Frame Time: {frame_time}
{rows}
"""


def test_units_guessed_from_body_size():
    def stick(h: float) -> str:
        return f"""HIERARCHY
ROOT Pelvis
{{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Foot
  {{
    OFFSET 0 {-0.5 * h} 0
    End Site
    {{
      OFFSET 0 0 {0.1 * h}
    }}
  }}
  JOINT Head
  {{
    OFFSET 0 {0.5 * h} 0
  }}
}}
MOTION
Frames: 1
Frame Time: 0.1
0 {0.5 * h} 0 0 0 0
"""

    for height_file, factor in [(1.7, 1.0), (30.1, CMU_UNITS_TO_M), (67, 0.0254), (170, 0.01)]:
        m = parse_bvh(stick(height_file))
        assert m.meta["units_to_m"] == factor, m.meta["units_reason"]
        _, p = m.forward_kinematics()
        assert abs(p[0, :, 1].max() - p[0, :, 1].min() - height_file * factor) < 1e-9
    with pytest.raises(BVHError, match="cannot infer units"):
        parse_bvh(stick(0.0))


def test_z_up_file_is_rotated_into_y_up():
    text = two_joint_bvh("ZYX", {"Z": 30, "Y": -50, "X": 20})
    y = parse_bvh(text, units_to_m=0.01)
    z = parse_bvh(text, units_to_m=0.01, up_axis="z")
    C = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]])
    Ry, py = y.forward_kinematics()
    Rz, pz = z.forward_kinematics()
    np.testing.assert_allclose(pz, py @ C.T, atol=1e-12)
    np.testing.assert_allclose(z.skeleton.offsets_m[1], [0, 0, -0.1])  # file +y is our -z
    np.testing.assert_allclose(Rz, C @ Ry @ C.T, atol=1e-12)


def test_root_jump_early_dropped_late_warned():
    def x(i: int) -> float:
        return 0.0 if i < 2 else (3.0 + 0.01 * i if i < 60 else 10.0 + 0.01 * i)

    text = _root_series_bvh(100, 1 / 120, x, lambda i: 0)
    m = parse_bvh(text, units_to_m=1.0)
    assert m.meta["root_jump_dropped_frames"] == 2
    assert m.num_frames == 98
    assert m.local_translations_m[0, 0, 0] == pytest.approx(3.02)
    assert len(m.meta["warnings"]) == 1 and "frames 59 and 60" in m.meta["warnings"][0]
    kept = parse_bvh(text, units_to_m=1.0, drop_root_jumps=False)
    assert kept.num_frames == 100 and len(kept.meta["warnings"]) == 2
    # drop_leading_frames counts first, then the jump search; warnings use file frame numbers.
    m1 = parse_bvh(text, units_to_m=1.0, drop_leading_frames=1)
    assert m1.meta["root_jump_dropped_frames"] == 1 and m1.num_frames == 98
    assert "frames 59 and 60" in m1.meta["warnings"][0]


@pytest.mark.parametrize("order", ["ZYX", "XYZ", "YXZ"])
def test_write_round_trip_fk(tmp_path: Path, order: str):
    text = """HIERARCHY
ROOT joint_Root
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Hips
  {
    OFFSET 1 90 -400
    CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
    JOINT Leg
    {
      OFFSET 10 -40 2
      CHANNELS 3 Xrotation Zrotation Yrotation
      End Site
      {
        OFFSET 0 -45 8
      }
    }
    JOINT Neck
    {
      OFFSET 0 50 0
      CHANNELS 3 Yrotation Xrotation Zrotation
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333
0 0 0 0 0 0 3 91 -5 80 -10 20 35 -170 89.999 5 6 7
0 0 0 0 0 0 4 92 -6 90 90 90 -35 170 -89.999 -5 -60 75
0 0 0 0 0 0 5 93 -7 -179 45 1 0 90 0 120 0 -90
"""
    m = parse_bvh(text, units_to_m=0.01)
    out = tmp_path / "rt.bvh"
    write_bvh(m, out, euler_order=order, units_per_m=100.0)
    back = load_bvh(out, units_to_m=0.01, drop_root_jumps=False)
    assert back.fps == 30.0 and back.num_frames == 3
    assert set(back.skeleton.names) == set(m.skeleton.names)
    a, b = fk_by_name(m), fk_by_name(back)
    for name in a:
        np.testing.assert_allclose(b[name], a[name], atol=1e-6, err_msg=name)
    info = read_bvh_header(out)
    assert info.channels[info.names.index("Hips")][:3] == ("Xposition", "Yposition", "Zposition")
    assert info.channels[info.names.index("Leg")] == tuple(f"{c}rotation" for c in order)
    assert info.is_end_site[info.names.index("Leg_End")]
    assert not list(tmp_path.glob(".*.tmp"))


def test_header_info_and_describe():
    info = parse_bvh_header(two_joint_bvh("ZYX", {}), source="two.bvh")
    assert info.names == ("Hips", "Chest", "Chest_End")
    assert info.parents == (-1, 0, 1)
    assert info.num_channels == 9 and info.num_frames == 1 and info.fps == 2.0
    assert "End Site Chest_End" in info.describe()


BASE = two_joint_bvh("ZYX", {"Z": 10})


@pytest.mark.parametrize(
    ("old", "new", "line", "message"),
    [
        ("1 2 3 10.0 0.0 0.0 0 0 0\n", "1 2 3 10.0 0.0 0.0 0 0\n", 19, "8 values, expected 9"),
        ("1 2 3 10.0", "1 2 x 10.0", 19, "'x' is not a number"),
        ("1 2 3 10.0", "1 nan 3 10.0", 19, "not finite"),
        ("1 2 3 10.0", "1 inf 3 10.0", 19, "not finite"),
        ("Frames: 1", "Frames: 2", 19, "truncated"),
        ("Frames: 1", "Frames: 0", 17, "at least one frame"),
        ("Frames: 1\n", "", 18, "expected 'Frames:'"),
        ("Frame Time: 0.5", "Frame Time: -0.5", 18, "outside"),
        ("Frame Time: 0.5", "Frame Time: 0", 18, "outside"),
        ("Frame Time: 0.5\n", "", 18, "expected 'Frame Time:'"),
        ("Frame Time: 0.5\n1 2 3 10.0 0.0 0.0 0 0 0\n", "", 17, "missing 'Frame Time:'"),
        ("Zrotation Yrotation Xrotation\n    End", "Zrotation Yrot Xrotation\n    End", 9, "Yrot"),
        ("JOINT Chest", "JOINT Hips", 6, "duplicate joint name 'Hips'"),
        ("    }\n  }\n}", "    }\n  }", 15, "unclosed"),
        ("    }\n  }\n}", "    }\n  }\n}\n}", 16, "unexpected '}'"),
        ("OFFSET 0 10 0", "OFFSET 0 ten 0", 8, "OFFSET"),
        ("CHANNELS 3 Z", "CHANNELS 9 Z", 9, "not in 0..6"),
        ("MOTION\n", "", 16, "unexpected 'Frames:'"),
    ],
)
def test_errors_name_file_and_line(old: str, new: str, line: int, message: str):
    assert old in BASE
    with pytest.raises(BVHError) as err:
        parse_bvh(BASE.replace(old, new, 1), source="bad.bvh", units_to_m=0.01)
    assert str(err.value).startswith(f"bad.bvh:{line}: "), str(err.value)
    assert message in str(err.value)
    assert err.value.line == line and err.value.source == "bad.bvh"


@pytest.mark.parametrize("cut", [0, 10, 60, 150, 230, len(BASE) - 5])
def test_truncated_text_raises(cut: int):
    with pytest.raises(BVHError):
        parse_bvh(BASE[:cut], units_to_m=0.01)


def test_load_bvh_error_names_path(tmp_path: Path):
    path = tmp_path / "broken.bvh"
    path.write_text(BASE.replace("Frames: 1", "Frames: 3"))
    with pytest.raises(BVHError, match=rf"^{path}:19: truncated"):
        load_bvh(path)


# ---------------------------------------------------------------------------------------------
# Shared data


def test_cmu_units_and_tpose_height(data_root: Path):
    path = data_root / "cmu_mocap" / "01" / "01_01.bvh"
    m = load_bvh(path, drop_root_jumps=False)
    assert m.meta["units_to_m"] == CMU_UNITS_TO_M
    assert "CMU" in m.meta["units_reason"]
    assert m.meta["added_tpose_detected"] and m.fps == 120.0
    _, p = m.forward_kinematics()
    head_to_floor_m = p[0, m.skeleton.index("Head_End"), 1] - p[0, :, 1].min()
    assert 1.43 <= head_to_floor_m <= 1.54
    d = load_motion(path, drop_leading_frames=1)  # resampled to 30 fps
    assert d.fps == 30.0 and d.num_frames == (m.num_frames - 2) // 4 + 1
    np.testing.assert_allclose(d.local_translations_m[1], m.local_translations_m[5], atol=1e-12)


def test_bandai_units_cm_and_hips_offset_not_added(data_root: Path):
    path = next((data_root / "bandai_namco_1").glob("dataset-1_walk_normal_*.bvh"))
    m = load_bvh(path)
    assert m.meta["units_to_m"] == 0.01 and "cm" in m.meta["units_reason"]
    assert m.fps == 30.0 and not m.meta["added_tpose_detected"]
    _, p = m.forward_kinematics()
    hips = p[:, m.skeleton.index("Hips")]
    assert 0.7 < np.median(hips[:, 1]) < 1.1  # world hip height in metres, OFFSET not added
    feet = p[:, [m.skeleton.index("Toes_L"), m.skeleton.index("Toes_R")], 1]
    assert -0.1 < feet.min() < 0.15


def test_cmu_07_12_root_jump_dropped(data_root: Path):
    path = data_root / "cmu_mocap" / "07" / "07_12.bvh"
    m = load_bvh(path, drop_leading_frames=1)
    assert m.meta["root_jump_dropped_frames"] == 1 and not m.meta["warnings"]
    np.testing.assert_allclose(
        m.local_translations_m[0, 0], np.array([8.0585, 15.9634, -38.9720]) * CMU_UNITS_TO_M
    )
    step = np.linalg.norm(np.diff(m.local_translations_m[:, 0], axis=0), axis=1)
    assert step.max() < 0.1


@pytest.mark.shared_data
def test_all_shared_files_load(data_root: Path):
    paths = sorted((data_root / "cmu_mocap").glob("*/*.bvh"))
    bandai = sorted((data_root / "bandai_namco_1").glob("*.bvh"))
    assert len(paths) == 84 and len(bandai) == 174
    for path in paths + bandai:
        cmu = path.parent.parent.name == "cmu_mocap"
        m = load_motion(path, drop_leading_frames=1 if cmu else 0)  # at 30 fps
        assert m.fps == 30.0 and m.num_frames > 10, path
        assert m.meta["units_to_m"] == (CMU_UNITS_TO_M if cmu else 0.01), path
        assert not m.meta["warnings"], (path, m.meta["warnings"])
        assert np.isfinite(m.local_translations_m).all()
        assert math.isclose(m.meta["source_fps"], 120.0 if cmu else 30.0)


def test_crlf_bom_tabs_and_blank_motion_lines_parse_the_same():
    plain = parse_bvh(BASE, units_to_m=0.01)
    odd = "\ufeff" + BASE.replace("\n", "\r\n").replace("  ", "\t").replace(
        "Frame Time: 0.5\r\n", "Frame Time:\t0.5\r\n\r\n"
    )
    other = parse_bvh(odd, units_to_m=0.01)
    np.testing.assert_array_equal(other.local_rotations, plain.local_rotations)
    np.testing.assert_array_equal(other.local_translations_m, plain.local_translations_m)


@pytest.mark.parametrize(
    ("rel", "first"), [("cmu_mocap/09/09_10.bvh", 1), ("bandai_namco_1/dataset-1_kick_*.bvh", 0)]
)
def test_write_round_trip_real_files(data_root: Path, tmp_path: Path, rel: str, first: int):
    path = next(data_root.glob(rel))
    full = load_bvh(path, drop_leading_frames=first)
    m = Motion(full.skeleton, full.local_rotations[:40], full.local_translations_m[:40], full.fps)
    write_bvh(m, tmp_path / "out.bvh")
    back = load_bvh(tmp_path / "out.bvh", units_to_m=0.01, drop_root_jumps=False)
    assert back.skeleton.names == m.skeleton.names and back.fps == m.fps
    np.testing.assert_allclose(back.forward_kinematics()[1], m.forward_kinematics()[1], atol=1e-6)
    # Auto units on the written cm file: the CMU names match, but ASF units give an implausible
    # size, so the size guess (cm) wins.
    assert load_bvh(tmp_path / "out.bvh").meta["units_to_m"] == 0.01


def test_write_keeps_names_of_leaves_that_are_not_parent_end(tmp_path: Path) -> None:
    """Mixamo's ``HeadTop_End`` is a named leaf; BVH cannot name End Sites, so it stays a JOINT."""
    skel = Skeleton(
        names=("Hips", "Head", "HeadTop_End", "Head_End"),
        parents=(-1, 0, 1, 1),
        offsets_m=np.array([[0, 1, 0], [0, 0.5, 0], [0, 0.2, 0], [0, 0.1, 0.1]], float),
    )
    N = 3
    rots = np.broadcast_to(np.eye(3), (N, 4, 3, 3)).copy()
    trans = np.broadcast_to(skel.offsets_m, (N, 4, 3)).copy()
    motion = Motion(skel, rots, trans, fps=30.0)
    write_bvh(motion, tmp_path / "leaf.bvh")
    back = load_bvh(tmp_path / "leaf.bvh", units_to_m=0.01)
    assert {"HeadTop_End", "Head_End"} <= set(back.skeleton.names)
    _, p0 = motion.forward_kinematics()
    _, p1 = back.forward_kinematics()
    for name in skel.names:
        np.testing.assert_allclose(
            p1[:, back.skeleton.index(name)], p0[:, skel.index(name)], atol=1e-9
        )


def test_fast_motion_parser_gives_the_line_by_line_values(monkeypatch: pytest.MonkeyPatch):
    # Values with many digits, exponents and signs; the fast path (np.loadtxt) and the
    # line-by-line path must read the same float64 bits.
    rng = np.random.default_rng(4)
    vals = rng.normal(0, 300, size=(25, 2))
    text = _root_series_bvh(
        25, 1 / 30, lambda i: repr(float(vals[i, 0])), lambda i: f"{vals[i, 1]:.6e}"
    )
    fast = parse_bvh(text, source="fast.bvh", units_to_m=0.01, drop_root_jumps=False)

    def refuse(*_a, **_k):
        raise ValueError("no fast path")

    monkeypatch.setattr(np, "loadtxt", refuse)
    slow = parse_bvh(text, source="slow.bvh", units_to_m=0.01, drop_root_jumps=False)
    np.testing.assert_array_equal(fast.local_translations_m, slow.local_translations_m)
    np.testing.assert_array_equal(fast.local_rotations, slow.local_rotations)
