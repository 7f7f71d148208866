"""ASF reading: an Acclaim skeleton file (CMU, HDM05, VICON) as a joint tree in our conventions.

The ASF gives bones, each with a rest ``direction`` (a unit vector in the file's global axes), a
``length``, an ``axis`` (the bone's own frame, three Euler angles and their order) and the
``dof`` its AMC lines animate; ``:root`` gives the root's AMC value ``order``, its ``axis`` order,
``position`` and ``orientation``; ``:hierarchy`` the tree. The motion is read by
:mod:`egopose.skeleton.amc_reader`; both produce the :class:`~egopose.skeleton.types.Skeleton`
/ :class:`~egopose.skeleton.types.Motion` types the BVH reader produces.

The maths (column vectors, ``p_a = R_a_b p_b``; docs/conventions.md):

- **Euler angles** ``a1 a2 a3`` with order letters ``XYZ`` (the ``axis`` of a bone, the
  root's ``orientation``): the values are the x, y and z angles and the order is the order of
  application, first letter first, about fixed axes: ``XYZ`` → ``C = Rz(z) · Ry(y) · Rx(x)``
  (the CMU viewer's ``glRotatef`` z, y, x sequence). The same rule holds for a ``dof`` line and
  the root's ``order``: ``rx ry rz`` → ``M = Rz(rz) · Ry(ry) · Rx(rx)``; every CMU/HDM05 file
  lists x before y before z, so this is also the CMU viewer's fixed order for them.
- **Acclaim's kinematics**: bone ``b`` with parent ``p`` has the world rotation
  ``W_b = W_p · C_b · M_b · C_b⁻¹`` (``M_b`` its AMC rotation, expressed in its axis frame
  ``C_b``; ``W_root = C_root · M_root · C_root⁻¹``) and runs from its start, the end of ``p``
  (the root position for the root's children), to ``start + length_b · W_b · direction_b``.
- **Our joints** sit at bone starts: joint ``b`` is the start of bone ``b`` and turns bone ``b``;
  the root joint is the root; each leaf bone's end is a joint ``<bone>_End`` (the head top is
  ``head_End``). A joint's local frame is the file's global frame at rest (as a BVH rest pose
  with no joint orients), so ``R_parent_joint = L_b = C_b · M_b · C_b⁻¹`` and the offset of
  joint ``b`` in its parent joint's frame is the parent bone's ``length_p · direction_p`` (zero
  for the root's children), a constant. Then ``forward_kinematics`` gives
  ``R_world_b = W_b`` and every joint at its Acclaim bone start (tests/skeleton/test_asf_amc.py
  checks both against an independent implementation of the formulas above).
- **Units**: ``:units length L`` means one file unit is ``1/L`` inch (CMU, HDM05: ``0.45``), so
  ``units_to_m = 0.0254 / L``; no ``:units length`` means ``L = 1`` (inches). ``angle deg|rad``
  is the unit of the ASF's angles (``axis``, ``orientation``); ``mass`` is checked and unused.
  The file's axes are ours (+y up, the CMU/HDM05 actors face +z at rest, +x their left).
- **Tolerated**: ``limits`` (ignored: AMC angles far past ±360° wrap as rotations, no range
  check), ``bodymass``/``cofmass``, the text of ``:version``, ``:name``, ``:documentation`` and
  any other section; ``#`` starts a comment. Bytes are decoded as Latin-1, so no byte fails.
  **Not supported**: translation or length dofs on bones (``tx ty tz l``). Every problem raises
  :class:`AsfAmcError` with ``path:line: message``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np
from jaxtyping import Float

from egopose.geometry import rot_x, rot_y, rot_z
from egopose.skeleton.mocap_errors import MocapFileError
from egopose.skeleton.types import Skeleton

__all__ = [
    "INCH_M",
    "ROTATION_DOFS",
    "AsfAmcError",
    "AsfBone",
    "AsfInfo",
    "decode_mocap_bytes",
    "euler_matrices",
    "parse_asf",
    "read_asf",
]

INCH_M = 0.0254
"""One inch in metres (ASF lengths are ``1 / (:units length)`` inch)."""

ROTATION_DOFS = ("rx", "ry", "rz")  # the bone dofs the reader supports

_ROOT_DOFS = ("tx", "ty", "tz", "rx", "ry", "rz")
_ANGLE_UNITS = {"deg": "deg", "degree": "deg", "degrees": "deg"}
_ANGLE_UNITS |= {"rad": "rad", "radian": "rad", "radians": "rad"}
_IGNORED_BONE_KEYS = ("id", "limits", "bodymass", "cofmass")
_BASIC = {"x": rot_x, "y": rot_y, "z": rot_z}


class AsfAmcError(MocapFileError):
    """A malformed or unsupported ASF or AMC file; the message reads ``path:line: message``."""


def decode_mocap_bytes(data: bytes) -> str:
    """File bytes as text: Latin-1 (every byte decodes; HDM05 comments hold Latin-1 ``für``),
    a leading UTF-8 byte-order mark dropped."""
    return data.removeprefix(b"\xef\xbb\xbf").decode("latin-1")


def euler_matrices(axes: str, angles: np.ndarray, *, degrees: bool) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of Euler ``angles`` ``(..., k)`` about the fixed axes
    ``axes`` (``"xyz"``: x first), ``k = len(axes)``: ``"xyz"`` → ``Rz @ Ry @ Rx``."""
    angles = np.asarray(angles, dtype=np.float64)
    if degrees:
        angles = np.deg2rad(angles)
    R = np.broadcast_to(np.eye(3), (*angles.shape[:-1], 3, 3))
    for k, axis in enumerate(axes):
        R = _BASIC[axis](angles[..., k]) @ R
    return np.ascontiguousarray(R)


def _axis_matrix(angles_xyz: list[float], order: str, degrees: bool) -> np.ndarray:
    """``C`` of the x, y, z angles applied in ``order`` (``"XYZ"``: ``Rz · Ry · Rx``)."""
    seq = order.lower()
    return euler_matrices(seq, np.array([angles_xyz["xyz".index(c)] for c in seq]), degrees=degrees)


@dataclass(frozen=True, eq=False)
class AsfBone:
    """One ``:bonedata`` block, in file units and file axes.

    Attributes:
        name: the bone's name.
        line: the line of its ``begin``.
        direction: ``(3,)`` unit rest direction in the file's global axes (zero for length 0).
        length: file units.
        axis: ``(3,)`` the x, y, z angles of ``axis`` (the ASF's angle unit).
        axis_order: the order letters of ``axis`` (``"XYZ"``).
        C: ``(3, 3)`` the bone's axis frame in the global frame (module docstring).
        dof: its AMC values in order, each of :data:`ROTATION_DOFS`.
    """

    name: str
    line: int
    direction: np.ndarray
    length: float
    axis: np.ndarray
    axis_order: str
    C: Float[np.ndarray, "3 3"]
    dof: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class AsfInfo:
    """A parsed ASF: units, root, bones and the joint tree built from them (module docstring).

    Attributes:
        source: the file path (or the ``source`` given to :func:`parse_asf`).
        name: the ``:name`` value (``""`` if none).
        length_unit: the ``:units length`` value (1/L inch per file unit).
        angle_unit: ``"deg"`` or ``"rad"``, the unit of the ASF's own angles.
        root_order: the root's AMC values, lower case (``("tx", ..., "rz")``).
        root_position: ``(3,)`` the root's ``position`` (file units).
        root_C: ``(3, 3)`` the root's ``orientation`` with the root ``axis`` order.
        bones: the bones in file order.
        names: joint names: ``root``, then a depth-first walk of the hierarchy with each leaf
            bone followed by its ``<bone>_End``.
        parents: parent joint per joint (-1 for the root).
        offsets: ``(J, 3)`` rest offset of each joint in its parent's frame, file units (the
            root's: ``position``).
        joint_bone: the bone index (into ``bones``) a joint turns; -1 for the root and ends.
        is_end_site: whether each joint is a bone end.
    """

    source: str
    name: str
    length_unit: float
    angle_unit: str
    root_order: tuple[str, ...]
    root_position: np.ndarray
    root_C: Float[np.ndarray, "3 3"]
    bones: tuple[AsfBone, ...]
    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: Float[np.ndarray, "j 3"]
    joint_bone: tuple[int, ...]
    is_end_site: tuple[bool, ...]

    @property
    def units_to_m(self) -> float:
        """Metres per file unit: ``0.0254 / length_unit``."""
        return INCH_M / self.length_unit

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @property
    def num_values(self) -> int:
        """AMC values per frame (root and bone dofs)."""
        return len(self.root_order) + sum(len(b.dof) for b in self.bones)

    def bone(self, name: str) -> AsfBone | None:
        return next((b for b in self.bones if b.name == name), None)

    def skeleton(self, units_to_m: float | None = None) -> Skeleton:
        """The joint tree with offsets in metres (``units_to_m`` defaults to :attr:`units_to_m`)."""
        scale = self.units_to_m if units_to_m is None else units_to_m
        return Skeleton(self.names, self.parents, self.offsets * scale)


class _Parser:
    """State of one :func:`parse_asf` pass (fields filled by the sections)."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.units: dict[str, tuple[Any, int]] = {}
        self.root: dict[str, tuple[Any, int]] = {}
        self.bones: list[dict[str, Any]] = []
        self.bone: dict[str, Any] | None = None
        self.hierarchy: list[tuple[list[str], int]] = []
        self.name = ""

    def error(self, line: int | None, message: str) -> AsfAmcError:
        return AsfAmcError(self.source, line, message)

    def floats(self, toks: list[str], ln: int, what: str) -> list[float]:
        out = []
        for tok in toks:
            try:
                value = float(tok)
            except ValueError:
                raise self.error(ln, f"{what}: {tok!r} is not a number") from None
            if not math.isfinite(value):
                raise self.error(ln, f"{what}: {tok!r} is not finite")
            out.append(value)
        return out

    def order(self, tok: str, ln: int, what: str) -> str:
        order = tok.upper()
        if len(order) != 3 or set(order) != set("XYZ"):
            raise self.error(ln, f"{what}: order {tok!r} is not a permutation of XYZ")
        return order

    def unit_entry(self, toks: list[str], ln: int) -> None:
        key = toks[0].lower()
        if key not in ("mass", "length", "angle"):
            raise self.error(ln, f"unknown :units entry {toks[0]!r} (known: mass, length, angle)")
        if key in self.units:
            raise self.error(ln, f"second :units {key} (first at line {self.units[key][1]})")
        if len(toks) != 2:
            raise self.error(ln, f":units {key} needs one value, got {len(toks) - 1}")
        if key == "angle":
            unit = _ANGLE_UNITS.get(toks[1].lower())
            if unit is None:
                raise self.error(ln, f"unknown :units angle {toks[1]!r} (deg or rad)")
            self.units[key] = (unit, ln)
            return
        (value,) = self.floats(toks[1:], ln, f":units {key}")
        if not value > 0:
            raise self.error(ln, f":units {key} must be positive, got {value:g}")
        self.units[key] = (value, ln)

    def root_entry(self, toks: list[str], ln: int) -> None:
        key = toks[0].lower()
        if key in self.root:
            raise self.error(ln, f"second :root {key} (first at line {self.root[key][1]})")
        args = toks[1:]
        if key == "order":
            dofs = [t.lower() for t in args]
            bad = [t for t in dofs if t not in _ROOT_DOFS]
            if bad or len(set(dofs)) != len(dofs):
                raise self.error(
                    ln, f":root order {' '.join(args)!r}: want distinct TX TY TZ RX RY RZ"
                )
            self.root[key] = (tuple(dofs), ln)
        elif key == "axis":
            if len(args) != 1:
                raise self.error(ln, ":root axis needs one order such as XYZ")
            self.root[key] = (self.order(args[0], ln, ":root axis"), ln)
        elif key in ("position", "orientation"):
            if len(args) != 3:
                raise self.error(ln, f":root {key} needs 3 numbers, got {len(args)}")
            self.root[key] = (self.floats(args, ln, f":root {key}"), ln)
        else:
            raise self.error(
                ln, f"unknown :root entry {toks[0]!r} (order, axis, position, orientation)"
            )

    def bone_entry(self, toks: list[str], ln: int) -> None:
        key = toks[0].lower()
        bone = self.bone
        if bone is None:
            if key != "begin" or len(toks) != 1:
                raise self.error(ln, f"expected 'begin' of a bone, found {' '.join(toks)[:40]!r}")
            self.bone = {"line": ln}
            return
        if key == "end":
            for need in ("name", "direction", "length", "axis"):
                if need not in bone:
                    raise self.error(ln, f"the bone opened at line {bone['line']} has no {need!r}")
            self.bones.append(bone)
            self.bone = None
            return
        if key in _IGNORED_BONE_KEYS or toks[0].startswith("("):
            return
        if key == "begin":
            raise self.error(ln, f"'begin' inside the bone opened at line {bone['line']}")
        if key in bone:
            raise self.error(ln, f"second {key!r} in the bone opened at line {bone['line']}")
        args = toks[1:]
        if key == "name":
            if len(args) != 1:
                raise self.error(ln, f"bone name must be one word, got {' '.join(args)[:40]!r}")
            bone[key] = args[0]
        elif key == "direction":
            if len(args) != 3:
                raise self.error(ln, f"direction needs 3 numbers, got {len(args)}")
            bone[key] = self.floats(args, ln, "direction")
        elif key == "length":
            if len(args) != 1:
                raise self.error(ln, f"length needs 1 number, got {len(args)}")
            (bone[key],) = self.floats(args, ln, "length")
            if bone[key] < 0:
                raise self.error(ln, f"length {bone[key]:g} is negative")
        elif key == "axis":
            if len(args) != 4:
                raise self.error(ln, "axis needs 3 angles and an order, e.g. 'axis 0 0 20 XYZ'")
            bone[key] = (self.floats(args[:3], ln, "axis"), self.order(args[3], ln, "axis"))
        elif key == "dof":
            dofs = tuple(t.lower() for t in args)
            for t in dofs:
                if t in ("tx", "ty", "tz", "l"):
                    raise self.error(ln, f"dof {t!r}: translation and length dofs of bones are "
                                         "not supported (only rx ry rz)")  # fmt: skip
                if t not in ROTATION_DOFS:
                    raise self.error(ln, f"unknown dof {t!r} (rx, ry, rz)")
            if len(set(dofs)) != len(dofs):
                raise self.error(ln, f"dof {' '.join(args)!r} repeats an axis")
            bone[key] = dofs
        else:
            raise self.error(ln, f"unknown bone entry {toks[0]!r}")
        bone[f"{key}_line"] = ln


def _build_tree(
    p: _Parser, bones: list[AsfBone], root_position: np.ndarray
) -> tuple[list[Any], ...]:
    """Joint names, parents, offsets, joint→bone and end flags from the hierarchy."""
    index = {b.name: i for i, b in enumerate(bones)}
    parent_of: dict[str, tuple[str, int]] = {}
    children: dict[str, list[str]] = {}
    for toks, ln in p.hierarchy:
        parent, kids = toks[0], toks[1:]
        if parent != "root" and parent not in index:
            raise p.error(ln, f"unknown bone {parent!r} in :hierarchy (not in :bonedata)")
        if not kids:
            raise p.error(ln, f":hierarchy line for {parent!r} names no children")
        for kid in kids:
            if kid == "root" or kid not in index:
                raise p.error(ln, f"{kid!r} in :hierarchy is not a bone of :bonedata")
            if kid in parent_of:
                first, first_ln = parent_of[kid]
                raise p.error(
                    ln, f"bone {kid!r} has a second parent {parent!r} "
                        f"(first {first!r} at line {first_ln})"
                )  # fmt: skip
            parent_of[kid] = (parent, ln)
            children.setdefault(parent, []).append(kid)
    for b in bones:
        if b.name not in parent_of:
            raise p.error(b.line, f"bone {b.name!r} is not in :hierarchy")
    used = {"root", *index}
    joints: list[tuple[str, int, np.ndarray, int, bool]] = [("root", -1, root_position, -1, False)]
    stack = [(kid, 0, -1) for kid in reversed(children.get("root", []))]
    while stack:
        name, pj, pb = stack.pop()
        bi = index[name]
        prev = bones[pb] if pb >= 0 else None
        joints.append((name, pj, np.zeros(3) if prev is None else prev.length * prev.direction,
                       bi, False))  # fmt: skip
        j = len(joints) - 1
        kids = children.get(name, [])
        if kids:
            stack.extend((kid, j, bi) for kid in reversed(kids))
            continue
        end, k = f"{name}_End", 1
        while end in used:
            k += 1
            end = f"{name}_End_{k}"
        used.add(end)
        joints.append((end, j, bones[bi].length * bones[bi].direction, -1, True))
    visited = {joint[0] for joint in joints}
    lost = [b for b in bones if b.name not in visited]
    if lost:
        raise p.error(
            parent_of[lost[0].name][1],
            f"bone {lost[0].name!r} does not hang from root (a cycle in :hierarchy)",
        )
    return tuple(list(column) for column in zip(*joints, strict=True))


def parse_asf(text: str, source: str = "<string>") -> AsfInfo:
    """Parse ASF ``text`` (pure, no file access); ``source`` names it in errors.

    Raises:
        AsfAmcError: the text is malformed or unsupported (the message names the line).
    """
    p = _Parser(source)
    lines = text.lstrip("\ufeff").splitlines()
    section: str | None = None
    seen: dict[str, int] = {}
    for idx, raw in enumerate(lines):
        ln = idx + 1
        toks = raw.split("#", 1)[0].split()
        if not toks:
            continue
        if toks[0].startswith(":"):
            key = toks[0][1:].lower()
            if p.bone is not None:
                raise p.error(ln, f"{toks[0]} inside the bone opened at line {p.bone['line']}")
            if key in seen:
                raise p.error(ln, f"second {toks[0]} section (first at line {seen[key]})")
            seen[key] = ln
            section = key
            if key == "units" and len(toks) > 1:
                p.unit_entry(toks[1:], ln)
            elif key == "name":
                p.name = " ".join(toks[1:])
            elif key in ("root", "bonedata", "hierarchy") and len(toks) > 1:
                raise p.error(ln, f"unexpected text after {toks[0]}: {toks[1][:40]!r}")
            continue
        if section is None:
            raise p.error(ln, f"expected a ':' section such as :units, found {toks[0][:40]!r}")
        if section == "units":
            p.unit_entry(toks, ln)
        elif section == "root":
            p.root_entry(toks, ln)
        elif section == "bonedata":
            p.bone_entry(toks, ln)
        elif section == "hierarchy":
            if toks[0].lower() not in ("begin", "end") or len(toks) > 1:
                p.hierarchy.append((toks, ln))
    last = len(lines)
    if p.bone is not None:
        raise p.error(last, f"the bone opened at line {p.bone['line']} has no 'end'")
    for key in ("root", "bonedata", "hierarchy"):
        if key not in seen:
            raise p.error(last, f"missing :{key} section")
    for key in ("order", "axis"):
        if key not in p.root:
            raise p.error(seen["root"], f":root has no {key!r}")
    if not p.bones:
        raise p.error(seen["bonedata"], ":bonedata has no bones")

    degrees = p.units.get("angle", ("deg", 0))[0] == "deg"
    length_unit = float(p.units.get("length", (1.0, 0))[0])
    bones: list[AsfBone] = []
    for b in p.bones:
        if b["name"] == "root" or any(o.name == b["name"] for o in bones):
            first = next((o.line for o in bones if o.name == b["name"]), None)
            where = f" (first at line {first})" if first else ""
            raise p.error(b["name_line"], f"bone name {b['name']!r} is used twice{where}")
        direction = np.asarray(b["direction"], dtype=np.float64)
        norm = float(np.linalg.norm(direction))
        if b["length"] > 0 and not (norm > 1e-12 and math.isfinite(norm)):
            raise p.error(b["direction_line"], f"direction of {b['name']!r} is not a direction")
        direction = direction / norm if b["length"] > 0 else np.zeros(3)
        angles, order = b["axis"]
        C = _axis_matrix(angles, order, degrees)
        if not np.isfinite(C).all():
            raise p.error(b["axis_line"], f"axis of {b['name']!r} gives no rotation")
        bones.append(
            AsfBone(
                name=b["name"],
                line=b["line"],
                direction=direction,
                length=float(b["length"]),
                axis=np.asarray(angles, dtype=np.float64),
                axis_order=order,
                C=C,
                dof=tuple(b.get("dof", ())),
            )
        )
    root_position = np.asarray(p.root.get("position", ([0.0] * 3, 0))[0], dtype=np.float64)
    orientation = p.root.get("orientation", ([0.0] * 3, 0))[0]
    root_C = _axis_matrix(orientation, p.root["axis"][0], degrees)
    names, parents, offsets, joint_bone, is_end = _build_tree(p, bones, root_position)
    joint_offsets = np.asarray(offsets, dtype=np.float64).reshape(-1, 3)
    if not (np.isfinite(joint_offsets).all() and np.isfinite(root_C).all()):
        raise p.error(None, "bone lengths or directions overflow")
    return AsfInfo(
        source=source,
        name=p.name,
        length_unit=length_unit,
        angle_unit="deg" if degrees else "rad",
        root_order=tuple(p.root["order"][0]),
        root_position=root_position,
        root_C=root_C,
        bones=tuple(bones),
        names=tuple(names),
        parents=tuple(parents),
        offsets=joint_offsets,
        joint_bone=tuple(joint_bone),
        is_end_site=tuple(is_end),
    )


def read_asf(path: str | os.PathLike[str]) -> AsfInfo:
    """:func:`parse_asf` of a file (bytes decoded as Latin-1).

    Raises:
        AsfAmcError: the file is malformed or unsupported (the message names file and line).
        OSError: the file cannot be read.
    """
    with open(path, "rb") as fh:
        text = decode_mocap_bytes(fh.read())
    return parse_asf(text, str(path))
