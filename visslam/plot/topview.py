"""Top view (world x-y) of a run: estimated trajectory and landmarks, with dead reckoning
and ground truth beside it when available."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from visslam.filter.result import FilterResult
from visslam.plot.save import save_png


def topview_figure(result: FilterResult, dead_reckoning_world_T_imu: NDArray | None = None,
                   gt_world_T_imu: NDArray | None = None, gt_m_world: NDArray | None = None,
                   title: str = "") -> Figure:
    """Build the figure (no pyplot state, safe in threads and without a display).

    Parameters
    ----------
    result : FilterResult
    dead_reckoning_world_T_imu : (N, 4, 4) optional
    gt_world_T_imu : (N, 4, 4) optional, gt_m_world : (M, 3) optional
    title : figure title
    """
    fig = Figure(figsize=(8, 7), layout="constrained")  # no empty margins
    ax = fig.add_subplot(1, 1, 1)
    m = result.m_world[result.landmark_initialized]
    if gt_m_world is not None:
        ax.scatter(gt_m_world[:, 0], gt_m_world[:, 1], s=2, c="0.75", label="true landmarks", linewidths=0)
    if m.size:
        ax.scatter(m[:, 0], m[:, 1], s=2, c="tab:green", label=f"landmarks ({m.shape[0]})", linewidths=0)
    gt_line = None
    if gt_world_T_imu is not None:
        (gt_line,) = ax.plot(gt_world_T_imu[:, 0, 3], gt_world_T_imu[:, 1, 3], "k-", lw=1.5, label="ground truth")
    if dead_reckoning_world_T_imu is not None and result.mode != "predict":
        ax.plot(dead_reckoning_world_T_imu[:, 0, 3], dead_reckoning_world_T_imu[:, 1, 3], "--", c="tab:orange",
                lw=1.2, label="dead reckoning")
    p = result.positions_xyz
    ax.plot(p[:, 0], p[:, 1], "-", c="tab:blue", lw=1.5, label=f"estimate ({result.mode})", zorder=4)
    if gt_line is not None:  # say that the estimate hides the truth beneath it where they agree
        gap = float(np.max(np.linalg.norm(p[:, :2] - gt_world_T_imu[:, :2, 3], axis=1)))
        gt_line.set_label(f"ground truth (under the estimate where they agree; max gap {gap:.2f} m)")
    ax.plot(p[:1, 0], p[:1, 1], "o", c="tab:blue", ms=6, label="start", zorder=5)
    ax.plot(p[-1:, 0], p[-1:, 1], "s", c="tab:blue", ms=6, label="end", zorder=5)
    # Keep the trajectory in view: far, badly triangulated landmarks must not shrink it.
    xy = np.concatenate([p[:, :2]] + ([gt_world_T_imu[:, :2, 3]] if gt_world_T_imu is not None else []))
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    if dead_reckoning_world_T_imu is not None:  # show dead reckoning, up to twice the estimate's extent
        size = max(float(np.max(hi - lo)), 10.0)
        dr = dead_reckoning_world_T_imu[:, :2, 3]
        lo = np.maximum(np.minimum(lo, dr.min(axis=0)), lo - size / 2)
        hi = np.minimum(np.maximum(hi, dr.max(axis=0)), hi + size / 2)
    pad = 0.06 * max(float(np.max(hi - lo)), 10.0)
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x world (m)")
    ax.set_ylabel("y world (m)")
    ax.set_title(title or f"top view: {result.mode}")
    ax.grid(True, alpha=0.3)
    leg = ax.legend(loc="best", fontsize=8)
    for h in leg.legend_handles:  # landmark dots readable in the legend, markers at their size
        if hasattr(h, "set_sizes"):
            h.set_sizes([12.0])
    # the figure takes the view's aspect, so an equal-aspect plot leaves no empty band
    dx, dy = hi[0] - lo[0] + 2 * pad, hi[1] - lo[1] + 2 * pad
    fig.set_size_inches(8.0, float(np.clip(8.0 * dy / max(dx, 1e-9), 3.5, 9.0)) + 0.8)
    return fig


def save_topview(path: str | os.PathLike[str], result: FilterResult, **kwargs: object) -> Path:
    """Write :func:`topview_figure` to a PNG atomically; returns the path."""
    return save_png(topview_figure(result, **kwargs), path)  # type: ignore[arg-type]
