"""CLI subcommand groups. Each module exposes ``register(app)``; add new ones to ``_MODULES``.

``egopose demo`` is mounted by :mod:`egopose.cli` from :mod:`egopose.demo` (same rank as this
package, so not imported from here); :mod:`egopose.commands.errors` is the one error style."""

from __future__ import annotations

import importlib

import typer

_MODULES = (
    "bvh",
    "show",
    "motion",
    "synth",
    "check",
    "train",
    "eval",
    "calibrate",
    "export_onnx",
    "bench",
    "infer",
)


def register_all(app: typer.Typer) -> None:
    for name in _MODULES:
        importlib.import_module(f"egopose.commands.{name}").register(app)
