"""ASF/AMC files written by the tests: a CMU/VICON-named skeleton with HDM05-like ``axis`` values
(so the ``acclaim`` rig maps it) and its AMC frames, as text or files."""

from __future__ import annotations

import math
from pathlib import Path

# (name, parent, direction, length, (ax, ay, az, order), dof): HDM05's bd, lengths rounded.
_LEFT = [
    ("lhipjoint", "root", (0.567, -0.783, 0.255), 2.28, (0, 0, 0, "XYZ"), ()),
    ("lfemur", "lhipjoint", (0.342, -0.940, 0.0), 7.34, (0, 0, 20, "XYZ"), ("rx", "ry", "rz")),
    ("ltibia", "lfemur", (0.342, -0.940, 0.0), 6.98, (0, 0, 20, "XYZ"), ("rx",)),
    ("lfoot", "ltibia", (0.136, -0.375, 0.917), 2.34, (-90, 0, 20, "XYZ"), ("rx", "rz")),
    ("ltoes", "lfoot", (0.0, 0.0, 1.0), 1.15, (-90, 0, 20, "XYZ"), ("rx",)),
    ("lclavicle", "thorax", (0.946, 0.242, -0.216), 3.81, (0, 0, 0, "XYZ"), ("ry", "rz")),
    ("lhumerus", "lclavicle", (1.0, 0.0, 0.0), 4.83, (180, -30, -90, "XYZ"), ("rx", "ry", "rz")),
    ("lradius", "lhumerus", (1.0, 0.0, 0.0), 3.00, (180, -30, -90, "XYZ"), ("rx",)),
    ("lwrist", "lradius", (1.0, 0.0, 0.0), 1.50, (0, 90, 90, "XYZ"), ("ry",)),
    ("lhand", "lwrist", (1.0, 0.0, 0.0), 1.27, (0, 90, 90, "XYZ"), ("rx", "rz")),
    ("lfingers", "lhand", (1.0, 0.0, 0.0), 1.03, (0, 90, 90, "XYZ"), ("rx",)),
]
_SPINE = [
    ("lowerback", "root", (0.024, 0.999, -0.037), 2.22, (0, 0, 0, "XYZ"), ("rx", "ry", "rz")),
    ("upperback", "lowerback", (0.030, 0.997, -0.074), 2.20, (0, 0, 0, "XYZ"), ("rx", "ry", "rz")),
    ("thorax", "upperback", (0.019, 0.998, -0.056), 2.22, (0, 0, 0, "XYZ"), ("rx", "ry", "rz")),
    ("lowerneck", "thorax", (-0.120, 0.987, 0.103), 1.73, (0, 0, 0, "XYZ"), ("rx", "ry", "rz")),
    ("upperneck", "lowerneck", (0.248, 0.963, -0.104), 1.75, (0, 0, 0, "XYZ"), ("rx", "ry", "rz")),
    ("head", "upperneck", (0.090, 0.994, -0.057), 1.78, (0, 0, 0, "XYZ"), ("rx", "ry", "rz")),
]


def _mirror(bone: tuple) -> tuple:
    name, parent, d, length, axis, dof = bone
    parent = parent if parent in ("root", "thorax") else "r" + parent[1:]
    ax, ay, az, order = axis
    return ("r" + name[1:], parent, (-d[0], d[1], d[2]), length, (ax, -ay, -az, order), dof)


ACCLAIM_BONES: list[tuple] = [*_LEFT[:5], *[_mirror(b) for b in _LEFT[:5]], *_SPINE]
ACCLAIM_BONES += [*_LEFT[5:], *[_mirror(b) for b in _LEFT[5:]]]


def asf_text(bones: list[tuple] = ACCLAIM_BONES, *, length: float = 0.45, angle: str = "deg",
             root_order: str = "TX TY TZ RX RY RZ", header: str = "") -> str:  # fmt: skip
    """An ASF of ``bones`` (``(name, parent, direction, length, (ax, ay, az, order), dof)``);
    ``angle="rad"`` writes the axis angles in radians."""
    out = [f"# ASF written by the egopose tests{header}", ":version 1.10", ":name VICON"]
    out += [":units", "  mass 1.0", f"  length {length}", f"  angle {angle}"]
    out += [":documentation", "   a test skeleton", ":root", f"   order {root_order}"]
    out += ["   axis XYZ", "   position 0 0 0", "   orientation 0 0 0", ":bonedata"]
    for k, (name, _, d, bone_length, (ax, ay, az, order), dof) in enumerate(bones):
        a = [math.radians(v) if angle == "rad" else v for v in (ax, ay, az)]
        out += ["  begin", f"     id {k + 1}", f"     name {name}"]
        out += [f"     direction {d[0]} {d[1]} {d[2]}", f"     length {bone_length}"]
        out += [f"     axis {a[0]!r} {a[1]!r} {a[2]!r}  {order}"]
        if dof:
            out += [f"    dof {' '.join(dof)}"]
            out += ["    limits (-180.0 180.0)" if i == 0 else "           (-180.0 180.0)"
                    for i in range(len(dof))]  # fmt: skip
        out += ["  end"]
    children: dict[str, list[str]] = {}
    for name, parent, *_ in bones:
        children.setdefault(parent, []).append(name)
    out += [":hierarchy", "  begin"]
    out += [f"    {p} {' '.join(kids)}" for p, kids in children.items()]
    out += ["  end"]
    return "\n".join(out) + "\n"


def amc_text(bones: list[tuple], frames: list[dict[str, tuple[float, ...]]], *,
             unit: str = ":DEGREES", first: int = 1, comment: str = "") -> str:  # fmt: skip
    """An AMC: each frame's ``{bone: values}`` (``root``: its 6 values); bones not given get
    zeros, bones without a dof get no line."""
    out = [f"#!OML:ASF {comment or 'test.asf'}", ":FULLY-SPECIFIED", unit]
    for f, pose in enumerate(frames):
        out.append(str(first + f))
        out.append("root " + " ".join(repr(float(v)) for v in pose.get("root", (0,) * 6)))
        for name, *_, dof in bones:
            if dof:
                values = pose.get(name, (0.0,) * len(dof))
                out.append(name + " " + " ".join(repr(float(v)) for v in values))
    return "\r\n".join(out) + "\r\n"


def walking_frames(n: int, *, step_units: float = 0.4) -> list[dict[str, tuple[float, ...]]]:
    """``n`` frames of a stylised walk along +z: the root moves ``step_units`` per frame at a
    standing height, the legs (turned from their 20° rest splay to vertical) swing and the knees
    bend, the arms swing."""
    frames = []
    for f in range(n):
        s = math.sin(2 * math.pi * f / 24)
        frames.append(
            {
                "root": (0.0, 16.5, step_units * f, 0.0, 0.0, 0.0),
                "lfemur": (-25 * s, 0.0, -20.0),
                "rfemur": (25 * s, 0.0, 20.0),
                "ltibia": (20 + 20 * s,),
                "rtibia": (20 - 20 * s,),
                "lhumerus": (10 * s, 0.0, 0.0),
                "rhumerus": (-10 * s, 0.0, 0.0),
                "lradius": (30.0,),
                "rradius": (30.0,),
            }
        )
    return frames


def write_actor(folder: Path, actor: str, clips: dict[str, int], *, fps_suffix: str = "_120",
                comment: bytes = b"X:\\f\xfcr Bonn\\test.ASF") -> list[Path]:  # fmt: skip
    """``folder/<actor>/HDM_<actor>.asf`` and one walking clip per ``{name: frames}``, whose
    header comment holds Latin-1 bytes (``für``); returns the AMC paths."""
    (folder / actor).mkdir(parents=True, exist_ok=True)
    (folder / actor / f"HDM_{actor}.asf").write_text(asf_text(), encoding="ascii")
    paths = []
    for name, n in clips.items():
        text = amc_text(ACCLAIM_BONES, walking_frames(n), comment="@COMMENT@")
        data = text.encode("ascii").replace(b"@COMMENT@", comment)
        path = folder / actor / f"HDM_{actor}_{name}{fps_suffix}.amc"
        path.write_bytes(data)
        paths.append(path)
    return paths
