"""The Agg canvas every figure is drawn on (no pyplot state), and the shared colours."""

from __future__ import annotations

from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = ["ROUTE_COLOUR", "WALL_COLOUR", "figure"]

WALL_COLOUR = "0.55"
ROUTE_COLOUR = "tab:blue"


def figure(size=(6, 4), dpi: int = 110) -> tuple[Figure, Axes]:
    """A figure of `size` inches on its own Agg canvas, with one axes."""
    fig = Figure(figsize=size, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot()
