"""Top view of a scenario: trajectory, landmarks, buildings and where observations come from."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

from simgen.scenario import Scenario
from visslam.io.atomic import atomic_write

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def draw_preview(scenario: Scenario, seed: int | None = None) -> Figure:
    """Generate ``scenario`` and draw its top view on a new figure (caller closes it).

    Layers, bottom to top: observed-landmark density (hexbin of the true positions of all
    observations, log colour scale), every physical landmark (small dots, observed or not),
    building footprints, the trajectory and its start.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    from simgen.generate import generate

    worlds: list = []
    d = generate(scenario, seed, world_out=worlds)
    world = worlds[0]
    gt = d.ground_truth
    obs = d.observations
    p = gt.world_T_imu[:, :3, 3]
    fig, ax = plt.subplots(figsize=(9, 8), dpi=110)
    ax.set_aspect("equal")
    m_obs = gt.m_world[obs.landmark]
    if m_obs.shape[0]:  # a scenario without observations has no density to show (and no colour scale)
        from mpl_toolkits.axes_grid1 import make_axes_locatable

        hb = ax.hexbin(m_obs[:, 0], m_obs[:, 1], gridsize=60, bins="log", cmap="viridis", mincnt=1, alpha=0.8)
        # an axis made by the divider follows the equal-aspect plot's real height
        cax = make_axes_locatable(ax).append_axes("right", size="3%", pad=0.1)
        fig.colorbar(hb, cax=cax, label="observations per cell (log)")
    ax.scatter(
        world.m_world[:, 0],
        world.m_world[:, 1],
        s=0.8,
        c="0.15",
        lw=0,
        alpha=0.6,
        zorder=2,
        label="landmarks",
    )
    if world.footprints.shape[0]:  # outlines only, so the density underneath stays visible
        ax.add_collection(
            PolyCollection(
                world.footprints, facecolor="none", edgecolor="0.2", lw=0.4, zorder=3, label="buildings"
            )
        )
    ax.plot(p[:, 0], p[:, 1], "r-", lw=1.2, zorder=4, label="trajectory")
    ax.plot(p[0, 0], p[0, 1], "ko", ms=4, zorder=5, label="start")
    ax.plot(p[-1, 0], p[-1, 1], "ks", ms=4, mfc="none", zorder=5, label="end")
    counts = obs.per_frame_counts()
    ax.set_title(
        f"{Path(scenario.source).name}: {d.n_frames} frames, {d.n_landmarks} columns, "
        f"{counts.mean():.0f} obs/frame"
    )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="best", fontsize=7, markerscale=2, framealpha=0.8)
    return fig


def preview(scenario: Scenario, path: str | os.PathLike[str], seed: int | None = None) -> Path:
    """Draw the top view of ``scenario`` (see :func:`draw_preview`) to ``path`` (PNG, atomic)."""
    import matplotlib.pyplot as plt

    fig = draw_preview(scenario, seed)
    try:
        return atomic_write(path, lambda fh: fig.savefig(fh, format="png", bbox_inches="tight"))
    finally:
        plt.close(fig)
