"""Plot helpers (matplotlib, Agg backend; no pyplot state). Figures are written atomically."""

from egopose.viz.io import save_figure
from egopose.viz.mhi import (
    SideViewSnapshot,
    draw_mhi,
    draw_side_view,
    mhi_figure,
    mhi_window_figure,
    side_view_snapshot,
)

__all__ = [
    "SideViewSnapshot",
    "draw_mhi",
    "draw_side_view",
    "mhi_figure",
    "mhi_window_figure",
    "save_figure",
    "side_view_snapshot",
]
