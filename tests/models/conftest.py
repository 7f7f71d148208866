"""Model tests run torch single-threaded: the networks are small, and on a shared 2-core machine
intra-op threads mostly spin (a training step of the overfit test is ~5x slower with 2 threads
under load)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import torch


@pytest.fixture(autouse=True)
def _single_thread() -> Iterator[None]:
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
