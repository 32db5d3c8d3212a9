"""Top view of ``visslam benchmark``: every row's trajectory over the ground truth (bold black)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from visslam.plot.save import save_png


def benchmark_topview_figure(truth_xy: NDArray, rows: Sequence[tuple[str, NDArray]], title: str = "",
                             axis_note: str = "") -> Figure:
    """Build the figure (no pyplot state).

    Parameters
    ----------
    truth_xy : (K, 2) or (K, 3) truth positions (x and y are drawn)
    rows : (label, (K, 2) or (K, 3) positions) per row, drawn in order over the truth
    title : figure title
    axis_note : appended to the axis labels (e.g. the frame compared)
    """
    truth_xy = np.asarray(truth_xy, dtype=np.float64)[:, :2]
    rows = [(label, np.asarray(xy, dtype=np.float64)[:, :2]) for label, xy in rows]
    fig = Figure(figsize=(9, 7), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(truth_xy[:, 0], truth_xy[:, 1], "-", c="k", lw=3.5, label="ground truth", zorder=2)
    colours = [f"C{i}" for i in range(10)]
    for i, (label, xy) in enumerate(rows):
        style = "-" if i < 10 else "--"  # more rows than colours: the second ten dashed
        ax.plot(xy[:, 0], xy[:, 1], style, c=colours[i % 10], lw=1.3, label=label, zorder=3)
    if truth_xy.shape[0]:
        ax.plot(truth_xy[:1, 0], truth_xy[:1, 1], "o", c="k", ms=7, label="start", zorder=4)
    # keep the truth in view: a row that runs away must not shrink it to a dot
    lo, hi = truth_xy.min(axis=0), truth_xy.max(axis=0)
    size = max(float(np.max(hi - lo)), 10.0)
    for _, xy in rows:
        lo = np.maximum(np.minimum(lo, xy.min(axis=0)), lo - size / 2)
        hi = np.minimum(np.maximum(hi, xy.max(axis=0)), hi + size / 2)
    pad = 0.05 * max(float(np.max(hi - lo)), 10.0)
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(f"x world (m){axis_note}")
    ax.set_ylabel(f"y world (m){axis_note}")
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    dx, dy = hi[0] - lo[0] + 2 * pad, hi[1] - lo[1] + 2 * pad  # the figure takes the view's aspect
    fig.set_size_inches(9.0, float(np.clip(9.0 * dy / max(dx, 1e-9), 4.0, 10.0)) + 0.8)
    return fig


def save_benchmark_topview(path: str | os.PathLike[str], truth_xy: NDArray, rows: Sequence[tuple[str, NDArray]],
                           **kwargs: str) -> Path:
    """Write :func:`benchmark_topview_figure` to a PNG atomically; returns the path."""
    return save_png(benchmark_topview_figure(truth_xy, rows, **kwargs), path)
