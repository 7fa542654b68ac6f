"""Figures, drawn headless with matplotlib's object API (no pyplot, no GUI backend).

The simulation never imports this module; only the commands that write
figures do.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import NDArray

from agents.reconstruct import normalise_axes


def plot_path(path: NDArray[np.float64], out: str | Path, title: str, unit: str) -> None:
    """Draw one reconstructed path with its start and end marked."""
    fig = Figure(figsize=(6, 5), layout="constrained")
    ax = fig.add_subplot()
    _draw(ax, path, "reconstruction", "C0")
    ax.plot(*path[0], "go", label="start")
    ax.plot(*path[-1], "rs", label="end")
    _style(ax, title, unit)
    fig.savefig(out, dpi=120)


def plot_reproduction(
    name: str,
    truth: NDArray[np.float64],
    velocity: NDArray[np.float64],
    paper: NDArray[np.float64],
    ours: NDArray[np.float64],
    out: str | Path,
    ours_label: str = "ours (shaped)",
) -> None:
    """One pattern as the paper's Figs. 4–7 show it, plus what Algorithm 1 really draws.

    Panels: the ideal path; ours over it; the paper's reconstruction over it;
    the paper's reconstruction over the normalised velocity curve (hodograph).
    """
    fig = Figure(figsize=(16, 4.2), layout="constrained")
    axes = fig.subplots(1, 4)
    draw_reproduction_row(axes, name, truth, velocity, paper, ours, ours_label)
    fig.savefig(out, dpi=110)


def plot_reproduction_grid(rows: list[dict], out: str | Path) -> None:
    """All patterns, one row each, for the README."""
    fig = Figure(figsize=(16, 4.0 * len(rows)), layout="constrained")
    axes = fig.subplots(len(rows), 4, squeeze=False)
    for ax_row, row in zip(axes, rows, strict=True):
        draw_reproduction_row(ax_row, **row)
    fig.savefig(out, dpi=80)


def draw_reproduction_row(axes, name, truth, velocity, paper, ours, ours_label="ours (shaped)") -> None:
    """Fill four axes with one pattern's comparison (see :func:`plot_reproduction`)."""
    ideal = normalise_axes(truth - truth[0])
    hodo = normalise_axes(velocity - velocity[0])
    _draw(axes[0], ideal, "ideal path", "k")
    _style(axes[0], f"{name}: ideal path", "normalised")
    _draw(axes[1], ideal, "ideal path", "0.7")
    _draw(axes[1], normalise_axes(ours - ours[0]), ours_label, "C0")
    _style(axes[1], f"{name}: {ours_label}", "normalised")
    _draw(axes[2], ideal, "ideal path", "0.7")
    _draw(axes[2], paper, "paper (Algorithm 1)", "C3")
    _style(axes[2], f"{name}: paper vs path", "normalised")
    _draw(axes[3], hodo, "velocity curve", "0.7")
    _draw(axes[3], paper, "paper (Algorithm 1)", "C3")
    _style(axes[3], f"{name}: paper vs velocity", "normalised")


def _draw(ax: Axes, path: NDArray[np.float64], label: str, color: str) -> None:
    ax.plot(path[:, 0], path[:, 1], color=color, lw=1.4, label=label)


def _style(ax: Axes, title: str, unit: str) -> None:
    ax.set_title(title, fontsize=10)
    ax.set_xlabel(f"x [{unit}]")
    ax.set_ylabel(f"y [{unit}]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7, loc="lower right")
