"""Headless figure creation shared by the :mod:`dodge.viz` plotting functions.

Why this module exists: the pictures must work in tests, in CI and in batch
jobs without a display, and must never open a window or touch pyplot's
global figure list (a batch job that draws thousands of figures would leak
them).  Every figure is a bare :class:`matplotlib.figure.Figure` on an Agg
canvas; Jupyter still shows it inline (its formatter takes any Figure).
matplotlib is imported here only, when a picture is first asked for, so
``import dodge.viz`` stays cheap and matplotlib stays an optional
dependency (the ``notebooks`` / ``dev`` extras).
"""
from __future__ import annotations

import numpy as np

#: colours used across the pictures (RGB 0..1)
COLOURS = {
    "body": (0.25, 0.27, 0.30),       # body-always region
    "avoid": (0.55, 0.75, 0.95),      # avoid region
    "attack": (0.96, 0.60, 0.20),     # attack region
    "hit": (0.85, 0.10, 0.10),        # attack ∩ body-always
    "good": (0.20, 0.65, 0.30),       # attack ∩ avoid
    "skeleton": (0.17, 0.24, 0.31),
    "highlight": (0.75, 0.22, 0.17),
}


def _mpl():
    try:
        import matplotlib
    except ImportError as exc:  # pragma: no cover - matplotlib is in the dev extra
        raise ImportError("dodge.viz needs matplotlib: pip install 'dodge[notebooks]'") from exc
    return matplotlib


def new_figure(nrows: int = 1, ncols: int = 1, size=None, **subplot_kw):
    """A constrained-layout Figure on an Agg canvas and its ``(nrows, ncols)`` axes array."""
    _mpl()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False, subplot_kw=subplot_kw or None)
    return fig, axes


def figure_for(ax, size=None):
    """``(fig, ax)``: the figure of a given axes, or a new one-axes figure when ``ax`` is None."""
    if ax is not None:
        return ax.figure, ax
    fig, axes = new_figure(1, 1, size=size)
    return fig, axes[0, 0]


def as_float_array(name: str, values, ndim: int | None = None) -> np.ndarray:
    """``values`` as float64, with a clear error naming ``name`` when it is not numeric."""
    try:
        arr = np.asarray(values, np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric, got {type(values).__name__}") from exc
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must be {ndim}-D, got shape {arr.shape}")
    return arr
