"""How the demos run an ``egopose`` command: as a user would type it, printed first, in a
subprocess of this interpreter (tests replace :func:`run_egopose` to run it in-process)."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from typing import Any

__all__ = ["run_egopose"]


def run_egopose(args: list[str], log: Callable[[str], Any]) -> None:
    """Print ``$ egopose ARGS`` and run it; a failing command raises ``CalledProcessError``."""
    log("$ egopose " + " ".join(args))
    subprocess.run([sys.executable, "-m", "egopose.cli", *args], check=True)
