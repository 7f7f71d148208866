"""CLI subcommand groups. Each module exposes ``register(app)``; add new ones to ``_MODULES``."""

from __future__ import annotations

import importlib

import typer

_MODULES = (
    "bvh",
    "show",
    "motion",
    "demo",
    "synth",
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
