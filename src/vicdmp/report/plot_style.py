"""One style for every figure of the project: fonts, sizes, colours, labels, legends, saving.

Every figure module (:mod:`vicdmp.report.plots`, :mod:`vicdmp.report.plots_experiments`)
builds its figures with :func:`new_figure` inside :func:`styled` and saves them
with :func:`save_figure`, so that

- fonts and sizes are the same everywhere (:data:`RC`),
- a stiffness mode and a goal scaling have one colour / line style in every
  figure (:func:`mode_colour`, :data:`SCALING_STYLE`),
- time axes read ``time (s)`` (:data:`TIME_LABEL`),
- legends sit outside the data (:func:`legend_right`, :func:`legend_below`),
- the same inputs give the same bytes (no date or software metadata).

Figures use :class:`matplotlib.figure.Figure` with an Agg canvas (no pyplot, no
global state, no display needed).
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from vicdmp.fileio import atomic_path

__all__ = [
    "RC", "DPI", "TIME_LABEL", "MODE_COLOURS", "MODE_NAMES", "SCALING_STYLE", "SCALING_NAMES", "AXIS_COLOURS",
    "PHASE_COLOUR", "styled", "new_figure", "save_figure", "legend_right", "legend_below", "mode_colour",
    "mode_name", "shade_phases",
]

#: Font sizes and line widths of every figure (matplotlib rcParams).
RC: dict[str, Any] = {
    "font.size": 9.0,
    "axes.titlesize": 10.0,
    "axes.labelsize": 9.0,
    "xtick.labelsize": 8.0,
    "ytick.labelsize": 8.0,
    "legend.fontsize": 8.0,
    "legend.title_fontsize": 8.5,
    "figure.titlesize": 11.0,
    "lines.linewidth": 1.4,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.5,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "legend.frameon": False,
}
#: dots per inch of the saved PNGs.
DPI = 120
#: The label of every time axis.
TIME_LABEL = "time (s)"

#: Colour of each stiffness mode (``stiffness.mode`` of a scenario), the same in every figure.
MODE_COLOURS: dict[str, str] = {
    "learned": "#1f77b4",       # blue
    "generalized": "#2ca02c",   # green
    "payload": "#9467bd",       # purple
    "constant": "#7f7f7f",      # grey (E1 picks shades by value, see mode_colour)
}
#: What a reader sees for a stiffness mode.
MODE_NAMES: dict[str, str] = {
    "learned": "learned (water demos)",
    "generalized": "generalized (authors' start/goal)",
    "payload": "payload-derived",
    "constant": "constant",
}
#: Line style, marker fill and hatch of each goal scaling of the DMP (``goal_scaling`` of a scenario).
SCALING_STYLE: dict[str, dict[str, Any]] = {
    "goal": {"ls": "-", "hatch": "", "colour": "#d62728"},     # the paper's G = diag(g - y0)
    "none": {"ls": "--", "hatch": "//", "colour": "#17becf"},  # forcing terms not rescaled
    "spatial": {"ls": "-.", "hatch": "xx", "colour": "#9467bd"},  # one rotation and uniform scale
}
SCALING_NAMES: dict[str, str] = {
    "goal": "goal scaling G = g − y₀ (paper)",
    "none": "no goal scaling (learned shape)",
    "spatial": "spatial scaling (rotation and uniform scale)",
}
#: Colours of the x, y, z components of a vector.
AXIS_COLOURS = ("tab:red", "tab:green", "tab:blue")
#: Shading of the metric phases (reach, pour).
PHASE_COLOUR = "0.5"

_CONSTANT_SHADES = ("#fdae6b", "#e6550d", "#a63603")  # compliant -> stiff


def styled(fn: Callable) -> Callable:
    """Run a figure function with the project's rcParams (:data:`RC`)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with matplotlib.rc_context(RC):
            return fn(*args, **kwargs)

    return wrapper


def new_figure(figsize: tuple[float, float]) -> Figure:
    """A Figure with constrained layout on an Agg canvas (call inside :func:`styled`)."""
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, path: str | os.PathLike) -> None:
    """Save ``fig`` atomically with reproducible bytes (no software/date metadata).

    The format comes from the suffix of ``path`` (png, pdf or svg).
    """
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    metadata = {"png": {"Software": None}, "pdf": {"Creator": None, "Producer": None, "CreationDate": None},
                "svg": {"Date": None, "Creator": None}}.get(fmt)
    if metadata is None:
        raise ValueError(f"path: expected a .png, .pdf or .svg file, got {path.name!r}")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt, dpi=DPI, metadata=metadata)


def legend_right(ax, title: str | None = None, **kwargs):
    """The axes' legend outside the data, to the right of the axes (constrained layout makes room)."""
    handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return None
    return ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                     title=title, **kwargs)


def legend_below(fig: Figure, handles: Sequence, labels: Sequence[str], ncol: int = 4, **kwargs):
    """One legend for the whole figure, below every axes."""
    if not handles:
        return None
    return fig.legend(handles, labels, loc="outside lower center", ncol=ncol, **kwargs)


def mode_colour(mode: str, value: float | None = None, bounds: tuple[float, float] | None = None) -> str:
    """Colour of a stiffness mode; a constant stiffness gets a shade from compliant to stiff by ``value``."""
    if mode == "constant" and value is not None and bounds is not None and bounds[1] > bounds[0]:
        f = min(max((float(value) - bounds[0]) / (bounds[1] - bounds[0]), 0.0), 1.0)
        return _CONSTANT_SHADES[int(round(f * (len(_CONSTANT_SHADES) - 1)))]
    return MODE_COLOURS.get(mode, "0.3")


def mode_name(mode: str) -> str:
    """Reader's name of a stiffness mode."""
    return MODE_NAMES.get(mode, mode)


def shade_phases(ax, phases: Mapping[str, Sequence[float | None]] | None, t_end: float) -> None:
    """Shade each metric phase and name it with its time span above the axes (outside the data)."""
    for name, (a, b) in (phases or {}).items():
        a = 0.0 if a is None else float(a)
        b = t_end if b is None else min(float(b), t_end)
        if a >= b:
            continue
        ax.axvspan(a, b, color=PHASE_COLOUR, alpha=0.10, lw=0, zorder=0)
        span = f"{a:g}–{b:g} s"
        ax.annotate(f"{name} phase ({span})", ((a + b) / 2.0, 1.0), xycoords=("data", "axes fraction"),
                    xytext=(0, 2), textcoords="offset points", ha="center", va="bottom", fontsize=7.5,
                    color="0.35")
