"""Synthetic data engine: volumetric body, fisheye self-view rendering, appearance, datasets.

Import from the submodules directly (``from egopose.synthesis.render import render_self_view``);
this package file intentionally re-exports nothing.
"""
