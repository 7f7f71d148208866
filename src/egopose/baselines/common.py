"""What the three baselines share: the config base, output heads, the output type, clip / window
indexing (:func:`window_frame_indices`, the rule of :mod:`egopose.features.motion_history` for
frames before a sequence's start, re-exported).

Every baseline ends like the paper's stage 1 (:mod:`egopose.models.stage1`): fully connected heads
for the 17 keypoints in the body-local frame (m) and the head's forward / up vectors ``f``, ``u``
in the body-local frame, trained with :func:`egopose.losses.total_loss` (stage 1 terms: ``L_d``,
``L_o``, ``L_s``; no ``L_c``). ``f`` and ``u`` are returned unnormalised, as stage 1's are (``L_o``
pulls them to unit, orthogonal vectors; angle metrics do not depend on the norm). Geometry:
docs/conventions.md.

A baseline's network config is a frozen dataclass deriving :class:`BaselineConfig`, which gives
the ``to_dict``/``from_dict`` pair of the run folder's ``config.json`` and the int checks of
``__post_init__``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from typing import Any, ClassVar, NamedTuple, TypeVar

from jaxtyping import Float
from torch import Tensor, nn

from egopose.features.motion_history import window_frame_indices
from egopose.models.blocks import mlp
from egopose.skeleton.keypoints import NUM_KEYPOINTS

__all__ = ["BaselineConfig", "BaselineOutput", "PoseHeads", "window_frame_indices"]

# A TypeVar, not typing.Self: beartype (the test suite's hook) checks Self only inside a class
# it decorates as a whole.
_Config = TypeVar("_Config", bound="BaselineConfig")


class BaselineConfig:
    """Base of the baselines' frozen dataclass configs: JSON round trip and validation helpers."""

    __dataclass_fields__: ClassVar[dict[str, dataclasses.Field[Any]]]  # a dataclass subclass's

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls: type[_Config], data: Mapping[str, Any]) -> _Config:
        """The config saved by :meth:`to_dict`; unknown keys are an error (named)."""
        unknown = sorted(set(data) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ValueError(f"unknown {cls.__name__} fields {unknown}")
        return cls(**data)

    def _check_positive_ints(self, names: Iterable[str]) -> None:
        for name in names:
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"{type(self).__name__}.{name} must be an int >= 1, got {v!r}")


class BaselineOutput(NamedTuple):
    """What a baseline network returns (fits :class:`egopose.losses.PoseOutput`).

    Attributes:
        keypoints: ``(*b, 17, 3)`` body-local keypoints (m).
        f, u: ``(*b, 3)`` head forward / up vectors in the body-local frame (unnormalised).
        heatmaps: xr-egopose's reconstructed heat maps ``(B, 17, S, S)``, else ``None``.
    """

    keypoints: Tensor
    f: Tensor
    u: Tensor
    heatmaps: Tensor | None = None


class PoseHeads(nn.Module):
    """Three two-layer heads on one feature vector: keypoints, ``f``, ``u``."""

    def __init__(self, d_in: int, hidden: int) -> None:
        super().__init__()
        self.keypoints = mlp(d_in, hidden, NUM_KEYPOINTS * 3)
        self.f = mlp(d_in, hidden // 2, 3)
        self.u = mlp(d_in, hidden // 2, 3)

    def forward(self, x: Float[Tensor, "*b d"]) -> tuple[Tensor, Tensor, Tensor]:
        kp = self.keypoints(x)
        return kp.reshape(*kp.shape[:-1], NUM_KEYPOINTS, 3), self.f(x), self.u(x)
