"""Rig mapping: which joint of a source skeleton is each of the 17 keypoints, and the head axes.

A :class:`RigMapping` names, for one rig (a joint-naming scheme), the joint of every keypoint in
``KEYPOINTS``, the head joint whose orientation gives the head vectors f and u (as the head joint's
local axes ``head_forward_local`` / ``head_up_local``), an optional *trustworthy* head-top joint,
optional end points the body model and the head camera need (hand and toe ends), and which keypoints
the rig has no joint for and were derived (``derived_keypoints``: a toe from the foot's End Site, or
a joint added ahead of the foot, :mod:`egopose.skeleton.derived_keypoints`). It is validated on
construction, checked against a skeleton by :meth:`RigMapping.fit`, and stored as plain JSON
(:meth:`RigMapping.from_json` / :meth:`RigMapping.to_json`, written atomically). The built-in rigs
are in :mod:`egopose.skeleton.builtin_rigs`; choosing one for a skeleton, the name-pattern fallback
and head axes from data in :mod:`egopose.skeleton.rig_detection`.

Which joint each keypoint is, per rig, and how the head axes were verified on the shared data:
docs/skeleton.md. Geometry conventions (+y up, metres, f/u): docs/conventions.md.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from egopose.atomic import atomic_open, json_dumps
from egopose.skeleton.keypoints import KEYPOINTS
from egopose.skeleton.types import Skeleton

__all__ = [
    "DERIVABLE_KEYPOINTS",
    "DERIVED_METHODS",
    "Axis",
    "RigMapping",
    "RigMappingError",
    "derived_joint_name",
]

Axis = tuple[float, float, float]

_OPTIONAL_JOINT_FIELDS = (
    "head_top_joint",
    "left_hand_end",
    "right_hand_end",
    "left_toe_end",
    "right_toe_end",
)

_END_FALLBACKS = {
    "left_hand_end": "left_wrist",
    "right_hand_end": "right_wrist",
    "left_toe_end": "left_toe",
    "right_toe_end": "right_toe",
}


DERIVABLE_KEYPOINTS: Mapping[str, str] = MappingProxyType(
    {"left_toe": "left_ankle", "right_toe": "right_ankle"}
)
"""Keypoints a rig may lack, each with the keypoint it is derived from."""

DERIVED_METHODS: tuple[str, ...] = ("end_site", "foot_forward")
"""How a derived keypoint was made: ``end_site``, its joint is the End Site of the ankle joint;
``foot_forward``, its joint (:func:`derived_joint_name`) is added ahead of the foot
(:func:`egopose.skeleton.derived_keypoints.add_derived_joints`)."""


def derived_joint_name(foot_joint: str) -> str:
    """The name of the toe joint added to a foot without End Site (``lFoot_DerivedToe``)."""
    return f"{foot_joint}_DerivedToe"


class RigMappingError(ValueError):
    """A mapping is invalid or does not fit a skeleton. ``missing`` lists unmapped keypoints."""

    def __init__(self, message: str, missing: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.missing = missing


def _axis_values(value: Any, field_name: str) -> Axis:
    """``value`` as 3 finite floats (not normalised)."""
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise RigMappingError(f"{field_name} must be 3 numbers, got {value!r}") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise RigMappingError(f"{field_name} must be 3 finite numbers, got {value!r}")
    return (float(v[0]), float(v[1]), float(v[2]))


def _axis(value: Any, field_name: str) -> Axis:
    """``value`` as a unit vector of 3 floats."""
    v = np.asarray(_axis_values(value, field_name))
    n = float(np.linalg.norm(v))
    if n < 1e-9:
        raise RigMappingError(f"{field_name} must be non-zero, got {value!r}")
    return (float(v[0] / n), float(v[1] / n), float(v[2] / n))


@dataclass(frozen=True)
class RigMapping:
    """Keypoint-to-joint mapping and head axes for one rig.

    Attributes:
        name: the rig's name (``cmu``, ``bandai``, ``daz``, ``mixamo``, ``pattern``, or a user's).
        keypoints: joint name for every keypoint of ``KEYPOINTS`` (``"head"`` is the head joint,
            the head's pivot at the top of the neck; ``"neck"`` the neck base; ``"spine"`` the
            chest).
        head_joint: the joint whose world rotation carries the head vectors.
        head_forward_local: f in the head joint's local frame, unit; ``None``: estimate from data.
        head_up_local: u in the head joint's local frame, unit; ``None``: estimate from data.
        head_top_joint: a joint at the top of the head that can be trusted (e.g. Mixamo's
            ``HeadTop_End``); ``None``: the head top is estimated (docs/skeleton.md).
        left_hand_end, right_hand_end: a fingertip/hand-end joint, if the rig has one.
        left_toe_end, right_toe_end: the toe-tip joint, if the rig has one.
        leading_frames_to_drop: frames at the start of every file of this rig that are not
            captured data (CMU: 1, the added T-pose).
        head_axes_estimated: True when the head axes were estimated from a motion.
        derived_keypoints: keypoint → how its joint was derived (``DERIVED_METHODS``), for the
            keypoints of ``DERIVABLE_KEYPOINTS`` the rig has no joint for; empty for a rig that
            has them all.
    """

    name: str
    keypoints: Mapping[str, str]
    head_joint: str
    head_forward_local: Axis | None = None
    head_up_local: Axis | None = None
    head_top_joint: str | None = None
    left_hand_end: str | None = None
    right_hand_end: str | None = None
    left_toe_end: str | None = None
    right_toe_end: str | None = None
    leading_frames_to_drop: int = 0
    head_axes_estimated: bool = False
    derived_keypoints: Mapping[str, str] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise RigMappingError(f"name must be a non-empty string, got {self.name!r}")
        if not isinstance(self.keypoints, Mapping):
            raise RigMappingError(
                f"keypoints must be a mapping, got {type(self.keypoints).__name__}"
            )
        unknown = sorted(set(self.keypoints) - set(KEYPOINTS))
        if unknown:
            raise RigMappingError(
                f"keypoints: unknown keypoint names {unknown}; known: {', '.join(KEYPOINTS)}"
            )
        missing = tuple(k for k in KEYPOINTS if k not in self.keypoints)
        if missing:
            raise RigMappingError(
                f"keypoints: no joint given for {', '.join(missing)}", missing=missing
            )
        for k in KEYPOINTS:
            v = self.keypoints[k]
            if not isinstance(v, str) or not v:
                raise RigMappingError(f"keypoints.{k} must be a joint name string, got {v!r}")
        ordered = MappingProxyType({k: self.keypoints[k] for k in KEYPOINTS})
        object.__setattr__(self, "keypoints", ordered)
        if not isinstance(self.head_joint, str) or not self.head_joint:
            raise RigMappingError(
                f"head_joint must be a joint name string, got {self.head_joint!r}"
            )
        for name in _OPTIONAL_JOINT_FIELDS:
            v = getattr(self, name)
            if v is not None and (not isinstance(v, str) or not v):
                raise RigMappingError(f"{name} must be a joint name string or null, got {v!r}")
        if (self.head_forward_local is None) != (self.head_up_local is None):
            raise RigMappingError(
                "head_forward_local and head_up_local must both be given or both null"
            )
        if self.head_forward_local is not None:
            f = _axis(self.head_forward_local, "head_forward_local")
            u = _axis(self.head_up_local, "head_up_local")
            if abs(float(np.dot(f, u))) > 0.5:
                raise RigMappingError(
                    f"head_forward_local {f} and head_up_local {u} are nearly parallel"
                )
            object.__setattr__(self, "head_forward_local", f)
            object.__setattr__(self, "head_up_local", u)
        if not isinstance(self.leading_frames_to_drop, int) or self.leading_frames_to_drop < 0:
            raise RigMappingError(
                "leading_frames_to_drop must be an integer >= 0, "
                f"got {self.leading_frames_to_drop!r}"
            )
        self._check_derived()

    def _check_derived(self) -> None:
        derived = self.derived_keypoints
        if not isinstance(derived, Mapping):
            raise RigMappingError(
                f"derived_keypoints must be a mapping, got {type(derived).__name__}"
            )
        for k, how in derived.items():
            if k not in DERIVABLE_KEYPOINTS:
                raise RigMappingError(
                    f"derived_keypoints: {k!r} cannot be derived; derivable: "
                    f"{', '.join(DERIVABLE_KEYPOINTS)}"
                )
            if how not in DERIVED_METHODS:
                raise RigMappingError(
                    f"derived_keypoints.{k} must be one of {', '.join(DERIVED_METHODS)}, "
                    f"got {how!r}"
                )
            added = derived_joint_name(self.keypoints[DERIVABLE_KEYPOINTS[k]])
            if how == "foot_forward" and self.keypoints[k] != added:
                raise RigMappingError(
                    f"derived_keypoints.{k} is foot_forward, so keypoints.{k} must be {added!r}, "
                    f"got {self.keypoints[k]!r}"
                )
        ordered = MappingProxyType({k: derived[k] for k in DERIVABLE_KEYPOINTS if k in derived})
        object.__setattr__(self, "derived_keypoints", ordered)

    def _added_joints(self) -> set[str]:
        """Joints of keypoints derived ``foot_forward`` (added to the motion, not in a file)."""
        derived = self.derived_keypoints
        return {self.keypoints[k] for k, how in derived.items() if how == "foot_forward"}

    # -- names -------------------------------------------------------------------------------

    def joint_names(self) -> dict[str, str | None]:
        """Every role this mapping names (keypoints, head joint, optional joints) → joint name."""
        out: dict[str, str | None] = {f"keypoints.{k}": v for k, v in self.keypoints.items()}
        out["head_joint"] = self.head_joint
        for name in _OPTIONAL_JOINT_FIELDS:
            out[name] = getattr(self, name)
        return out

    def with_prefix(self, prefix: str) -> RigMapping:
        """The same mapping with every joint name prefixed (e.g. ``"mixamorig:"``)."""
        if not prefix:
            return self
        changes: dict[str, Any] = {
            "keypoints": {k: prefix + v for k, v in self.keypoints.items()},
            "head_joint": prefix + self.head_joint,
        }
        for name in _OPTIONAL_JOINT_FIELDS:
            v = getattr(self, name)
            changes[name] = None if v is None else prefix + v
        return dataclasses.replace(self, **changes)

    def missing_keypoints(self, skeleton: Skeleton) -> tuple[str, ...]:
        """Keypoints whose joint is not in ``skeleton`` (the head joint counts as ``head``; a
        joint added ahead of the foot, ``foot_forward``, counts as present)."""
        names = set(skeleton.names) | self._added_joints()
        missing = [k for k, j in self.keypoints.items() if j not in names]
        if self.head_joint not in names and "head" not in missing:
            missing.insert(0, "head")
        return tuple(missing)

    def fit(self, skeleton: Skeleton) -> RigMapping:
        """This mapping checked against ``skeleton``; optional joints it lacks become ``None``.

        Raises:
            RigMappingError: listing the keypoints whose joints the skeleton does not have.
        """
        missing = self.missing_keypoints(skeleton)
        if missing:
            names = set(skeleton.names)
            joint = {k: self.keypoints[k] for k in missing}
            if "head" in joint and self.keypoints["head"] in names:
                joint["head"] = self.head_joint
            detail = ", ".join(f"{k} ({j})" for k, j in joint.items())
            raise RigMappingError(
                f"rig {self.name!r} does not fit this skeleton; unmapped keypoints: {detail}",
                missing=missing,
            )
        names = set(skeleton.names)
        changes: dict[str, Any] = {
            n: None for n in _OPTIONAL_JOINT_FIELDS if getattr(self, n) not in names | {None}
        }
        # A rig variant without the named fingertip/toe tip often still ends the wrist or toe in
        # an End Site (``LeftHand_End``); use it when it has length (Bandai's are zero-length).
        for field_name, keypoint in _END_FALLBACKS.items():
            if getattr(self, field_name) is None or field_name in changes:
                end = f"{self.keypoints[keypoint]}_End"
                if end in names and np.linalg.norm(skeleton.offsets_m[skeleton.index(end)]) > 1e-6:
                    changes[field_name] = end
        return dataclasses.replace(self, **changes) if changes else self

    # -- JSON --------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """A plain-JSON dictionary (the :meth:`from_dict` format)."""
        return {
            "name": self.name,
            "keypoints": dict(self.keypoints),
            "head_joint": self.head_joint,
            "head_forward_local": None
            if self.head_forward_local is None
            else list(self.head_forward_local),
            "head_up_local": None if self.head_up_local is None else list(self.head_up_local),
            **{n: getattr(self, n) for n in _OPTIONAL_JOINT_FIELDS},
            "leading_frames_to_drop": self.leading_frames_to_drop,
            "head_axes_estimated": self.head_axes_estimated,
            "derived_keypoints": dict(self.derived_keypoints),
        }

    @classmethod
    def from_dict(cls, data: Any, *, source: str = "mapping") -> RigMapping:
        """Build and validate a mapping from plain data; errors name ``source`` and the field."""
        if not isinstance(data, dict):
            raise RigMappingError(
                f"{source}: top level must be an object, got {type(data).__name__}"
            )
        allowed = {f.name for f in dataclasses.fields(cls) if not f.name.startswith("_")}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise RigMappingError(f"{source}: unknown fields {unknown}; allowed: {sorted(allowed)}")
        for required in ("name", "keypoints", "head_joint"):
            if required not in data:
                raise RigMappingError(f"{source}: missing required field {required!r}")
        if not isinstance(data["keypoints"], dict):
            raise RigMappingError(f"{source}: field 'keypoints' must be an object keypoint → joint")
        if "head_axes_estimated" in data and not isinstance(data["head_axes_estimated"], bool):
            raise RigMappingError(f"{source}: field 'head_axes_estimated' must be true or false")
        if not isinstance(data.get("derived_keypoints", {}), dict):
            raise RigMappingError(
                f"{source}: field 'derived_keypoints' must be an object keypoint → method"
            )
        # JSON has no tuples and ints for floats: give the constructor its declared types.
        fields = dict(data)
        try:
            for k, v in fields["keypoints"].items():
                if not isinstance(v, str) or not v:
                    raise RigMappingError(f"keypoints.{k} must be a joint name string, got {v!r}")
            head = fields["head_joint"]
            if not isinstance(head, str) or not head:  # before the typed constructor sees it
                raise RigMappingError(f"head_joint must be a joint name string, got {head!r}")
            axes = ("head_forward_local", "head_up_local")
            if all(fields.get(name) is not None for name in axes):
                for name in axes:
                    fields[name] = _axis_values(fields[name], name)
            return cls(**fields)
        except RigMappingError as exc:
            raise RigMappingError(f"{source}: {exc}", missing=exc.missing) from None
        except TypeError as exc:
            raise RigMappingError(f"{source}: {exc}") from None

    @classmethod
    def from_json(cls, path: str | Path) -> RigMapping:
        """Read a user mapping file (plain JSON, the :meth:`to_dict` format)."""
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise RigMappingError(f"{path}:{exc.lineno}: invalid JSON: {exc.msg}") from None
        except OSError as exc:
            raise RigMappingError(f"{path}: cannot read mapping file: {exc.strerror}") from None
        return cls.from_dict(data, source=str(path))

    def to_json(self, path: str | Path) -> None:
        """Write this mapping as JSON (read it back with :meth:`from_json`)."""
        with atomic_open(path, "w") as fh:
            fh.write(json_dumps(self.to_dict(), indent=2) + "\n")
