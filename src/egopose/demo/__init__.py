"""The demos ``make demo`` runs: the shipped model on a fisheye video it has not seen
(:mod:`egopose.demo.pretrained`, the default), and the train-everything demo on procedural
motion (:mod:`egopose.demo.training`, ``egopose demo --train``)."""

from egopose.demo.command import demo_command, register
from egopose.demo.pretrained import PretrainedDemoConfig, run_pretrained_demo
from egopose.demo.training import DemoConfig, run_demo

__all__ = [
    "DemoConfig",
    "PretrainedDemoConfig",
    "demo_command",
    "register",
    "run_demo",
    "run_pretrained_demo",
]
