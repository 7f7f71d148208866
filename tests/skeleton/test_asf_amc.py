"""ASF/AMC reading: forward kinematics against an independent Acclaim implementation, hand-computed
axes, units, frame rates, errors naming file and line, and the HDM05 files."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

from acclaim_files import ACCLAIM_BONES, amc_text, asf_text, walking_frames  # noqa: E402

from egopose.motion.bvh_loading import load_body_poses, load_motion  # noqa: E402
from egopose.skeleton.amc_reader import amc_fps, load_amc, parse_amc, read_amc_info  # noqa: E402
from egopose.skeleton.asf_reader import AsfAmcError, parse_asf, read_asf  # noqa: E402
from egopose.skeleton.mocap_errors import MocapFileError  # noqa: E402
from egopose.skeleton.rig_detection import detect_rig  # noqa: E402

UNIT_M = 0.0254 / 0.45

# A small tree with non-trivial axes (and orders), a dof line out of x-y-z order and a bone
# without dofs: (name, parent, direction, length, (ax, ay, az, order), dof).
SMALL = [
    ("spine", "root", (0.1, 1.0, 0.05), 10.0, (5, -10, 15, "XYZ"), ("rx", "ry", "rz")),
    ("head", "spine", (0.0, 1.0, 0.2), 5.0, (10, -20, 30, "ZYX"), ("rx", "ry", "rz")),
    ("larm", "spine", (1.0, 0.0, 0.0), 8.0, (0, 0, 90, "XYZ"), ("rx",)),
    ("lforearm", "larm", (1.0, 0.1, 0.0), 6.0, (180, -30, -90, "YZX"), ("rz", "rx")),
    ("lhip", "root", (0.6, -0.8, 0.2), 2.0, (0, 0, 0, "XYZ"), ()),
    ("lleg", "lhip", (0.342, -0.94, 0.0), 12.0, (0, 0, 20, "XYZ"), ("rx", "ry", "rz")),
]
POSE = {
    "root": (1.5, 16.0, -2.0, 20.0, -35.0, 50.0),
    "spine": (12.0, -7.0, 4.0),
    "head": (-30.0, 45.0, 10.0),
    "larm": (-1291.0,),  # far past -360 degrees, as HDM05's lhumerus
    "lforearm": (70.0, -25.0),
    "lleg": (-40.0, 15.0, -8.0),
}


def _basic(axis: str, deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return {
        "x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


def _euler(order: str, deg: dict[str, float]) -> np.ndarray:
    """Fixed-axis Euler angles applied in ``order``, first letter first."""
    R = np.eye(3)
    for axis in order.lower():
        R = _basic(axis, deg[axis]) @ R
    return R


def acclaim_fk(bones: list[tuple], pose: dict[str, tuple]) -> dict[str, tuple[np.ndarray, ...]]:
    """The Acclaim formulas written out: ``W_b = W_p C_b M_b C_b^-1``, a bone runs from its
    parent's end to ``+ length W_b direction``; ``{bone: (start, end, W)}`` in metres."""
    tx, ty, tz, rx, ry, rz = pose["root"]
    out = {
        "root": (np.array([tx, ty, tz]) * UNIT_M,) * 2 + (_euler("XYZ", dict(x=rx, y=ry, z=rz)),)
    }
    for name, parent, d, length, (ax, ay, az, order), dof in bones:  # parents come first
        C = _euler(order, dict(x=ax, y=ay, z=az))
        values = dict(zip([a[1] for a in dof], pose.get(name, (0.0,) * len(dof)), strict=True))
        M = _euler("".join(a[1] for a in dof), values)
        W = out[parent][2] @ C @ M @ np.linalg.inv(C)
        start = out[parent][1]
        u = np.asarray(d, dtype=float) / np.linalg.norm(d)
        out[name] = (start, start + length * UNIT_M * (W @ u), W)
    return out


def test_fk_matches_an_independent_acclaim_implementation(tmp_path: Path) -> None:
    (tmp_path / "small.asf").write_text(asf_text(SMALL))
    (tmp_path / "clip.amc").write_text(amc_text(SMALL, [POSE, {}]))
    m = load_amc(tmp_path / "clip.amc", drop_root_jumps=False)  # the root jumps to the origin
    Rs, ps = m.forward_kinematics()
    want = acclaim_fk(SMALL, POSE)
    names = m.skeleton.names
    assert names == ("root", "spine", "head", "head_End", "larm", "lforearm", "lforearm_End",
                     "lhip", "lleg", "lleg_End")  # fmt: skip
    for name, (start, end, W) in want.items():
        np.testing.assert_allclose(ps[0, names.index(name)], start, atol=1e-6)
        np.testing.assert_allclose(Rs[0, names.index(name)], W, atol=1e-9)
        if f"{name}_End" in names:
            np.testing.assert_allclose(ps[0, names.index(f"{name}_End")], end, atol=1e-6)
    # the second frame is the rest pose: every joint at the sum of direction x length
    np.testing.assert_allclose(ps[1, names.index("lleg_End")], acclaim_fk(SMALL, {"root": (0,) * 6})
                               ["lleg"][1], atol=1e-6)  # fmt: skip
    assert m.fps == 120.0 and m.meta["fps_reason"].startswith("the AMC default")


@pytest.mark.parametrize(
    ("rx", "order", "end"),
    [
        # C = Rz(90) puts the bone's x axis on the world y axis: rx = 90 turns +x to -z.
        (90.0, "XYZ", (0.0, 10.0, -8.0)),
        (90.0 + 3 * 360.0, "XYZ", (0.0, 10.0, -8.0)),  # angles wrap, no range check
        (-270.0, "XYZ", (0.0, 10.0, -8.0)),
        (180.0, "XYZ", (-8.0, 10.0, 0.0)),
    ],
)
def test_a_bone_axis_turns_its_dof_hand_computed(rx: float, order: str, end: tuple) -> None:
    bones = [
        ("spine", "root", (0.0, 1.0, 0.0), 10.0, (0, 0, 0, "XYZ"), ()),
        ("larm", "spine", (1.0, 0.0, 0.0), 8.0, (0, 0, 90, order), ("rx",)),
    ]
    m = parse_amc(amc_text(bones, [{"larm": (rx,)}]), parse_asf(asf_text(bones)))
    _, ps = m.forward_kinematics()
    np.testing.assert_allclose(ps[0, m.skeleton.index("larm_End")], np.array(end) * UNIT_M,
                               atol=1e-9)  # fmt: skip


def test_units_radians_and_the_skeleton() -> None:
    asf = parse_asf(asf_text(length=0.45))
    assert math.isclose(asf.units_to_m, 0.056444444, rel_tol=1e-7)
    assert math.isclose(parse_asf(asf_text(length=1.0)).units_to_m, 0.0254)
    frames = walking_frames(3)
    deg = parse_amc(amc_text(ACCLAIM_BONES, frames), asf)
    rad_frames = [{k: tuple(math.radians(v) if k != "root" or i > 2 else v for i, v in
                            enumerate(vals)) for k, vals in f.items()} for f in frames]  # fmt: skip
    rad = parse_amc(
        amc_text(ACCLAIM_BONES, rad_frames, unit=":RADIANS"), parse_asf(asf_text(angle="rad"))
    )
    np.testing.assert_allclose(rad.forward_kinematics()[1], deg.forward_kinematics()[1], atol=1e-9)
    sk = asf.skeleton()
    head = next(b for b in ACCLAIM_BONES if b[0] == "head")
    np.testing.assert_allclose(
        np.linalg.norm(sk.offsets_m[sk.index("head_End")]), head[3] * UNIT_M, rtol=1e-6
    )
    assert sk.parents[sk.index("lfemur")] == sk.index("lhipjoint")
    rig = detect_rig(sk)
    assert rig.name == "acclaim" and rig.head_top_joint == "head_End"
    assert rig.keypoints["left_wrist"] == "lhand" and rig.left_toe_end == "ltoes_End"


def test_rate_from_the_name_default_and_override(tmp_path: Path) -> None:
    assert amc_fps("HDM_bd_squat1Reps_001_120.amc")[0] == 120.0
    assert amc_fps("clip_007_60.amc")[0] == 60.0
    assert amc_fps("01_01.amc") == (120.0, "the AMC default 120 (the name gives no rate)")
    (tmp_path / "a.asf").write_text(asf_text())
    path = tmp_path / "walk_001_60.amc"
    path.write_text(amc_text(ACCLAIM_BONES, walking_frames(41)))
    assert load_amc(path).fps == 60.0 and load_amc(path, fps=100.0).fps == 100.0
    m = load_motion(path, target_fps=30.0, source_fps=120.0)  # resampled where BVH is
    assert (m.num_frames, m.fps, m.meta["resampled_from_fps"]) == (11, 30.0, 120.0)
    info = read_amc_info(path)
    assert (info.num_frames, info.first_frame, info.fps, info.fully_specified) == (
        41,
        1,
        60.0,
        True,
    )
    with pytest.raises(ValueError, match="apply to .amc files only"):
        load_motion(tmp_path / "x.bvh", asf=tmp_path / "a.asf")


def test_any_bone_order_comments_and_blank_lines_read_the_same() -> None:
    asf = parse_asf(asf_text())
    frames = walking_frames(4)
    plain = parse_amc(amc_text(ACCLAIM_BONES, frames), asf)
    lines = amc_text(ACCLAIM_BONES, frames).split("\r\n")
    k = lines.index("2")  # reverse frame 1's bone lines, add a comment and a blank line
    shuffled = lines[:4] + lines[4:k][::-1] + ["# a comment", ""] + lines[k:]
    odd = parse_amc("\n".join(shuffled), asf)
    np.testing.assert_array_equal(odd.local_rotations, plain.local_rotations)
    np.testing.assert_array_equal(odd.local_translations_m, plain.local_translations_m)


def test_latin1_bytes_read(tmp_path: Path) -> None:
    (tmp_path / "a.asf").write_bytes(asf_text(header=" f\xfcr Bonn").encode("latin-1"))
    text = amc_text(ACCLAIM_BONES, walking_frames(2), comment="X:\\f\xfcr Bonn\\\xff.ASF")
    (tmp_path / "b.amc").write_bytes(text.encode("latin-1"))
    with pytest.raises(UnicodeDecodeError):
        (tmp_path / "b.amc").read_bytes().decode("utf-8")
    assert load_amc(tmp_path / "b.amc").num_frames == 2


def _frame_lines() -> list[str]:
    return amc_text(ACCLAIM_BONES, walking_frames(3)).split("\r\n")


def _asf_lines() -> list[str]:
    return asf_text().split("\n")


def _edit(lines: list[str], old: str, new: str, nth: int = 0) -> tuple[list[str], int]:
    hits = [i for i, line in enumerate(lines) if line.strip() == old]
    i = hits[nth]
    return lines[:i] + ([new] if new is not None else []) + lines[i + 1 :], i + 1


@pytest.mark.parametrize(
    ("which", "old", "new", "nth", "message"),
    [
        ("amc", "ltoes 0.0", "lelbow 0.0", 1, "bone 'lelbow' is not in the skeleton"),
        ("amc", "ltibia 20.0", "ltibia 20.0 3.0", 0, "has 2 values; its dof in"),
        ("amc", "3", "4", 0, "frame number 4 after 2 (want 3)"),
        ("amc", "ltoes 0.0", "ltoes nan", 2, "value 'nan' of bone 'ltoes' is not finite"),
        ("amc", "ltoes 0.0", "ltoes 1..5", 0, "value '1..5' of bone 'ltoes' is not a number"),
        ("amc", "ltoes 0.0", "ltoes 1e999", 0, "is not finite"),
        ("amc", ":DEGREES", ":FRAMES-PER-SECOND", 0, "unknown AMC keyword"),
        ("asf", "length 0.45", "time 0.45", 0, "unknown :units entry 'time'"),
        ("asf", "angle deg", "angle grad", 0, "unknown :units angle 'grad' (deg or rad)"),
        ("asf", "length 0.45", "length -1", 0, ":units length must be positive"),
        ("asf", "dof rx", "dof rx l", 0, "translation and length dofs of bones are not supp"),
        ("asf", "lhand lfingers", "lhand lpinky", 0, "'lpinky' in :hierarchy is not a bone"),
        ("asf", "lhand lfingers", "lfingers lhand", 0, "bone 'lhand' has a second parent"),
        ("asf", "direction 0.0 0.0 1.0", "direction 0 nan 1", 0, "direction: 'nan' is not fin"),
        ("asf", "axis 0 0 20  XYZ", "axis 0 0 20 XYY", 0, "order 'XYY' is not a permutation"),
    ],
)
def test_errors_name_file_and_line(
    tmp_path: Path, which: str, old: str, new: str, nth: int, message: str
) -> None:
    asf, amc = _asf_lines(), _frame_lines()
    if which == "amc":
        amc, line = _edit(amc, old, new, nth)
        where = tmp_path / "clip.amc"
    else:
        asf, line = _edit(asf, old, new, nth)
        where = tmp_path / "skel.asf"
    (tmp_path / "skel.asf").write_text("\n".join(asf))
    (tmp_path / "clip.amc").write_text("\r\n".join(amc))
    with pytest.raises(AsfAmcError) as info:
        load_amc(tmp_path / "clip.amc")
    assert isinstance(info.value, MocapFileError) and isinstance(info.value, ValueError)
    assert str(info.value).startswith(f"{where}:{line}: "), str(info.value)
    assert message in str(info.value)


def test_missing_bone_names_its_frame_and_no_asf_is_an_error(tmp_path: Path) -> None:
    amc = [line for line in _frame_lines() if line != "rtoes 0.0"]  # gone from every frame
    (tmp_path / "skel.asf").write_text(asf_text())
    (tmp_path / "clip.amc").write_text("\n".join(amc))
    with pytest.raises(AsfAmcError, match=r"clip\.amc:4: frame 1 has no line for bone 'rtoes'"):
        load_amc(tmp_path / "clip.amc")
    (tmp_path / "skel.asf").unlink()
    with pytest.raises(AsfAmcError, match=r"clip\.amc: no \.asf skeleton beside it"):
        load_body_poses(tmp_path / "clip.amc")


def _hdm05(data_root: Path) -> Path:
    root = data_root / "hdm05"
    if not root.is_dir():
        pytest.skip(f"HDM05 not found at {root}")
    return root


# Original standing heights (docs/skeleton.md): chain lengths of each actor's ASF.
HDM05_HEIGHTS_M = {"bd": 1.658, "bk": 1.850, "dg": 1.708}


@pytest.mark.shared_data
def test_hdm05_heights_rate_keypoints_and_latin1_header(data_root: Path) -> None:
    root = _hdm05(data_root)
    for actor, height in HDM05_HEIGHTS_M.items():
        path = sorted((root / actor).glob("*grabHighR*.amc"))[0]
        with pytest.raises(UnicodeDecodeError):
            path.read_bytes()[:400].decode("utf-8")  # "für" in Latin-1
        raw = load_motion(path, target_fps=None)  # metres, before height normalisation
        _, p = raw.forward_kinematics()
        names = raw.skeleton.names
        feet = [names.index(n) for n in ("lfoot", "ltoes", "ltoes_End", "rfoot", "rtoes_End")]
        standing = p[0, names.index("head_End"), 1] - p[0, feet, 1].min()
        assert 1.5 <= standing <= 2.0, (actor, standing)
        assert raw.fps == 120.0 and raw.meta["units_to_m"] == pytest.approx(0.0254 / 0.45)
        body = load_body_poses(path)
        assert body.meta["rig"] == "acclaim" and body.fps == 30.0
        assert body.meta["original_height_m"] == pytest.approx(height, abs=5e-4)
        assert abs(standing - height) < 0.1
        assert body.keypoints_world_m.shape == (body.num_frames, 17, 3)
        assert np.isfinite(body.keypoints_world_m).all() and body.num_frames >= 14
        assert body.p_world_head_top_m[:, 1].max() == pytest.approx(1.70, abs=0.06)


@pytest.mark.shared_data
def test_every_hdm05_clip_parses(data_root: Path) -> None:
    root = _hdm05(data_root)
    rows = (root / "MANIFEST.tsv").read_text().splitlines()[1:]
    paths = sorted(root.glob("*/*.amc"))
    assert sorted(r.split("\t")[0] for r in rows) == [p.relative_to(root).as_posix() for p in paths]
    infos = [read_amc_info(p) for p in paths]  # the header and frame count of every clip
    assert len(infos) == 188 and sum(i.num_frames for i in infos) == 44740
    assert min(i.num_frames for i in infos) == 56 and {i.fps for i in infos} == {120.0}
    skeletons = {a: read_asf(root / a / f"HDM_{a}.asf") for a in HDM05_HEIGHTS_M}
    for path, info in list(zip(paths, infos, strict=True))[::24]:  # and every 24th fully
        m = load_amc(path, skeletons[path.parent.name])
        assert m.num_frames == info.num_frames and np.isfinite(m.local_rotations).all()
