"""Validation helpers shared by the training tasks (and the baselines'): per-frame pose errors
and evenly spaced validation frames."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

__all__ = ["VAL_BATCH", "evenly", "pose_metrics"]

VAL_BATCH = 64
"""Frames per validation forward pass."""


def evenly(n: int, k: int) -> np.ndarray:
    """``min(n, k)`` evenly spaced indices of ``range(n)``."""
    if n <= k:
        return np.arange(n)
    return np.linspace(0, n - 1, k).round().astype(np.int64)


def pose_metrics(
    kp: torch.Tensor, kp_gt: torch.Tensor, f=None, u=None, f_gt=None, u_gt=None
) -> dict[str, torch.Tensor]:
    """Per-frame errors: ``mpjpe_cm`` (mean keypoint distance) and, with head vectors, the
    angles ``f_deg``/``u_deg`` between predicted and true ``f``/``u``."""
    out = {"mpjpe_cm": 100.0 * (kp - kp_gt).norm(dim=-1).mean(-1)}
    for name, a, b in (("f_deg", f, f_gt), ("u_deg", u, u_gt)):
        if a is not None and b is not None:
            cos = F.cosine_similarity(a, b.to(a), dim=-1).clamp(-1.0, 1.0)
            out[name] = torch.rad2deg(torch.acos(cos))
    return out
