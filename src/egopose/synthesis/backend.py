"""The renderer and appearance functions a dataset build calls, bundled as one value.

Design. :class:`SynthBackend` names every step of rendering one frame batch (body shapes,
primitives, the self-view render, appearance and shading, backgrounds, compositing, photometric
augmentation) and the procedural motion generator. :func:`default_backend` binds them to
:mod:`~egopose.synthesis.body_shape`, :mod:`~egopose.synthesis.body_model`,
:mod:`~egopose.synthesis.render`, :mod:`~egopose.synthesis.appearance`,
:mod:`~egopose.synthesis.shading`, :mod:`~egopose.synthesis.procedural_backgrounds`,
:mod:`~egopose.synthesis.photo_backgrounds`, :mod:`~egopose.synthesis.composite`,
:mod:`~egopose.synthesis.augment` and :mod:`egopose.motion`; tests inject small ones. Every
field is a module-level function, so a spawn pool can pickle the backend; the default wrappers
import their modules when first called, so a worker process pays only for what it uses.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from egopose.camera import FisheyeCamera
from egopose.skeleton.types import BodyPoses

__all__ = ["SynthBackend", "backend_array", "default_backend"]


def backend_array(x: Any) -> np.ndarray:
    """A backend function's output (a numpy array, or a torch tensor on any device) as a numpy
    array (detached, on the CPU)."""
    return x.detach().cpu().numpy() if hasattr(x, "detach") else np.asarray(x)


@dataclass(frozen=True)
class SynthBackend:
    """The renderer and appearance functions a build uses.

    The default (:func:`default_backend`) binds the body model, the renderer, appearance and
    shading, the backgrounds, compositing and augmentation of ``egopose.synthesis``. Tests
    inject small ones. Every field must be a module-level function so that a spawn pool can
    pickle it.

    Attributes:
        part_names: label names, index = label id (0 = background).
        body_shape_bank: ``(n, seed) -> list of shapes``.
        build_primitives: ``(body, shape) -> primitives``.
        render_self_view: ``(prims, Ts_world_cam (B,4,4), camera, frames=idx) -> RenderOutput``
            with ``mask (B,H,W)``, ``depth_m (B,H,W)`` (along the ray, inf on background),
            ``labels (B,H,W)``, ``normals_cam``.
        sample_appearance: ``rng -> appearance``.
        shade: ``(render, appearance, rng, camera) -> (B,H,W,3)`` foreground RGB in [0, 1].
        background: ``(rng, camera, folder | None) -> (H,W,3)`` in [0, 1].
        composite: ``(fg, mask, backgrounds, camera=camera) -> (B,H,W,3)``.
        photometric_augment: ``(images, rng) -> images``.
        generate_motion: ``(seed, duration_s, fps) -> Motion | BodyPoses``. A speed variant
            resamples a returned Motion; a BodyPoses cannot be resampled, so the variant asks
            again at ``fps / speed`` and relabels it ``fps`` (right for a generator that samples
            a continuous-time motion, like the test backend's).
        name: recorded in the manifest and hashed into the content config.
    """

    part_names: tuple[str, ...]
    body_shape_bank: Callable[[int, int], Sequence[Any]]
    build_primitives: Callable[[BodyPoses, Any], Any]
    render_self_view: Callable[..., Any]
    sample_appearance: Callable[[np.random.Generator], Any]
    shade: Callable[[Any, Any, np.random.Generator, FisheyeCamera], Any]
    background: Callable[[np.random.Generator, FisheyeCamera, str | None], Any]
    composite: Callable[..., Any]
    photometric_augment: Callable[[Any, np.random.Generator], Any]
    generate_motion: Callable[[int, float, float], Any]
    name: str = "default"


# ---- the default backend: module-level wrappers (picklable), importing on first call ----------


def _default_body_shape_bank(n: int, seed: int) -> Sequence[Any]:
    from egopose.synthesis.body_shape import body_shape_bank

    return body_shape_bank(n=n, seed=seed)


def _default_build_primitives(body: BodyPoses, shape: Any) -> Any:
    from egopose.synthesis.body_model import build_primitives

    return build_primitives(body, shape)


def _default_render(prims: Any, Ts_world_cam: np.ndarray, camera: FisheyeCamera, **kw: Any) -> Any:
    from egopose.synthesis.render import render_self_view

    return render_self_view(prims, Ts_world_cam, camera, **kw)


def _default_sample_appearance(rng: np.random.Generator) -> Any:
    from egopose.synthesis.appearance import sample_appearance

    return sample_appearance(rng)


def _default_shade(
    render: Any, appearance: Any, rng: np.random.Generator, camera: FisheyeCamera
) -> Any:
    from egopose.synthesis.shading import shade

    return shade(render, appearance, rng, camera=camera)


@functools.lru_cache(maxsize=4)
def _image_folder(folder: str, camera: FisheyeCamera) -> Any:
    from egopose.synthesis.photo_backgrounds import ImageFolderBackgrounds

    return ImageFolderBackgrounds(folder, camera, 0)


def _default_background(rng: np.random.Generator, camera: FisheyeCamera, folder: str | None) -> Any:
    if folder is not None:
        return _image_folder(folder, camera).sample(rng)
    from egopose.synthesis.procedural_backgrounds import procedural_background

    return procedural_background(rng, camera)


def _default_composite(fg: Any, mask: Any, backgrounds: Any, *, camera: FisheyeCamera) -> Any:
    from egopose.synthesis.composite import composite as _composite

    return _composite(fg, mask, backgrounds, camera=camera)


def _default_augment(images: Any, rng: np.random.Generator) -> Any:
    from egopose.synthesis.augment import photometric_augment

    return photometric_augment(images, rng)


def _default_generate_motion(seed: int, duration_s: float, fps: float) -> Any:
    from egopose.motion import generate_sequence

    return generate_sequence(seed, duration_s, fps=fps)


def default_backend() -> SynthBackend:
    """The backend of ``egopose synth``: the package's own renderer and appearance functions."""
    from egopose.synthesis.primitives import PART_NAMES

    return SynthBackend(
        part_names=tuple(PART_NAMES),
        body_shape_bank=_default_body_shape_bank,
        build_primitives=_default_build_primitives,
        render_self_view=_default_render,
        sample_appearance=_default_sample_appearance,
        shade=_default_shade,
        background=_default_background,
        composite=_default_composite,
        photometric_augment=_default_augment,
        generate_motion=_default_generate_motion,
        name="default",
    )
