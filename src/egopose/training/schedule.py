"""The learning-rate schedule: a pure function of the step.

Linear warmup from 0 then a cosine decay to ``min_lr_ratio · lr`` at ``max_steps`` (as nanoGPT's),
so a resumed run gets exactly the learning rates of an uninterrupted one.
"""

from __future__ import annotations

import math

__all__ = ["learning_rate"]


def learning_rate(
    step: int, *, lr: float, warmup_steps: int, max_steps: int, min_lr_ratio: float
) -> float:
    """The learning rate of optimiser step ``step`` (0-based).

    Linear warmup ``lr · (step + 1) / warmup_steps`` for ``step < warmup_steps``, then a cosine
    from ``lr`` down to ``min_lr_ratio · lr`` at ``step = max_steps - 1``; constant after.

    Example:
        >>> learning_rate(0, lr=1.0, warmup_steps=4, max_steps=10, min_lr_ratio=0.0)
        0.25
        >>> learning_rate(9, lr=1.0, warmup_steps=4, max_steps=10, min_lr_ratio=0.1)
        0.1
    """
    if step < 0:
        raise ValueError(f"step must be >= 0, got {step}")
    if step < warmup_steps:
        return lr * (step + 1) / warmup_steps
    span = max(max_steps - 1 - warmup_steps, 1)
    progress = min((step - warmup_steps) / span, 1.0)
    low = min_lr_ratio * lr
    return low + 0.5 * (lr - low) * (1.0 + math.cos(math.pi * progress))
