"""The one Matplotlib figure factory of the plots: an Agg figure with constrained layout (no
display, no pyplot state).  Matplotlib is an optional dependency (``pip install '.[plot]'``), so
it is imported inside the function, not at the top of the module."""

from __future__ import annotations

__all__ = ["new_figure"]


# ---------------------------------------------------------------------- drawing
def new_figure(figsize):
    """A Matplotlib Figure of ``figsize`` inches on an Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig
