"""egopose: egocentric body and head pose from a front-facing head-mounted fisheye camera.

An open implementation of Jiang & Ithapu, "Egocentric Pose Estimation from Human Vision Span"
(ICCV 2021). Geometry conventions: docs/conventions.md.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("egopose")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+local"

__all__ = ["__version__"]
