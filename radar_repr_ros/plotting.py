"""Figure helpers shared by every module that writes a PNG (tasks.report, models.train, ...).

matplotlib's object API with the Agg canvas (``matplotlib.figure.Figure`` + ``FigureCanvasAgg``):
no pyplot global state and no backend switch, so it is safe inside a ROS node or a test process.
matplotlib is imported on the first call, not with this module.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["new_figure", "save_figure"]


def new_figure(width_in: float, height_in: float) -> Figure:
    """A ``width_in`` x ``height_in`` inch figure at 100 dpi on its own Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, path_png: str) -> str:
    """Lay ``fig`` out tightly and write it as PNG to ``path_png`` (creating its folder);
    returns ``path_png``."""
    directory = os.path.dirname(os.path.abspath(path_png))
    os.makedirs(directory, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path_png, format="png")
    return path_png
