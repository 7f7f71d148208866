"""A "Daz-friendly" CMU-style BVH written by the tests (no toe joints: the feet end in End
Sites), shared by tests/skeleton/test_derived_keypoints.py and the short-clip tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np

Joint = tuple[str, str | None, tuple[float, float, float], tuple[float, float, float] | None]
FOOT_END_CM = (0.0, -6.0, 12.0)  # the Daz-friendly foot's End Site: where the toes begin


def daz_friendly_joints() -> list[Joint]:
    """The 43 joints of the Daz-friendly CMU conversion (cm, T-pose facing +z): hip, abdomen,
    chest, neck, head with two eyes, l/rCollar > Shldr > ForeArm > Hand with two-joint fingers,
    l/rButtock > Thigh > Shin > Foot > End Site (no toe joint)."""
    joints: list[Joint] = [
        ("hip", None, (0, 0, 0), None),
        ("abdomen", "hip", (0, 10, 0), None),
        ("chest", "abdomen", (0, 15, 0), None),
        ("neck", "chest", (0, 15, 0), None),
        ("head", "neck", (0, 10, 0), (0, 12, 0)),
        ("leftEye", "head", (3, 5, 8), (0, 0, 1)),
        ("rightEye", "head", (-3, 5, 8), (0, 0, 1)),
    ]
    for s, x in (("l", 1.0), ("r", -1.0)):
        joints += [
            (f"{s}Collar", "chest", (5 * x, 10, 0), None),
            (f"{s}Shldr", f"{s}Collar", (12 * x, 0, 0), None),
            (f"{s}ForeArm", f"{s}Shldr", (28 * x, 0, 0), None),
            (f"{s}Hand", f"{s}ForeArm", (25 * x, 0, 0), None),
        ]
        for finger in ("Thumb", "Index", "Mid", "Ring", "Pinky"):
            joints += [
                (f"{s}{finger}1", f"{s}Hand", (4 * x, 0, 1), None),
                (f"{s}{finger}2", f"{s}{finger}1", (3 * x, 0, 0), (2 * x, 0, 0)),
            ]
        joints += [
            (f"{s}Buttock", "hip", (0, 0, 0), None),
            (f"{s}Thigh", f"{s}Buttock", (10 * x, -10, 0), None),
            (f"{s}Shin", f"{s}Thigh", (0, -40, 0), None),
            (f"{s}Foot", f"{s}Shin", (0, -40, 0), FOOT_END_CM),
        ]
    return joints


def write_bvh(path: Path, joints: list[Joint], values: dict[str, np.ndarray], frames: int) -> Path:
    """A BVH file (ZXY rotation channels) whose joint ``name`` has the per-frame channel values
    ``values[name]`` (root: 6, others: 3; default all zero, the root at 96 cm, walking 1 cm per
    frame along +z)."""
    children: dict[str | None, list[Joint]] = {}
    for j in joints:
        children.setdefault(j[1], []).append(j)
    lines, order = ["HIERARCHY"], []

    def emit(joint: Joint, depth: int) -> None:
        name, parent, off, end = joint
        pad = "  " * depth
        order.append(name)
        lines.extend([f"{pad}{'ROOT' if parent is None else 'JOINT'} {name}", pad + "{"])
        lines.append(f"{pad}  OFFSET {off[0]} {off[1]} {off[2]}")
        chans = "6 Xposition Yposition Zposition" if parent is None else "3"
        lines.append(f"{pad}  CHANNELS {chans} Zrotation Xrotation Yrotation")
        for kid in children.get(name, []):
            emit(kid, depth + 1)
        if end is not None:
            site = f"{pad}    OFFSET {end[0]} {end[1]} {end[2]}"
            lines.extend([f"{pad}  End Site", pad + "  {", site, pad + "  }"])
        lines.append(pad + "}")

    emit(children[None][0], 0)
    lines += ["MOTION", f"Frames: {frames}", "Frame Time: 0.0333333"]
    root = np.zeros((frames, 6))
    root[:, 1], root[:, 2] = 96.0, np.arange(frames)
    for k in range(frames):
        row = []
        for name in order:
            default = root[k] if name == order[0] else np.zeros(3)
            row += [f"{v:.6f}" for v in values.get(name, default[None].repeat(frames, 0))[k]]
        lines.append(" ".join(row))
    path.write_text("\n".join(lines) + "\n")
    return path
