"""One figure for several Monte Carlo studies (e.g. the filter variants on the same seeds):
ANEES over time per pose block, one line per study, with the chi-square band."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from visslam.eval.consistency import anees_over_time


def anees_comparison_figure(timestamps_s: NDArray, studies: dict[str, NDArray], blocks: dict[str, int],
                            alpha: float = 0.01, title: str = "") -> Figure:
    """ANEES of every study on the same axes, one panel per pose block.

    Parameters
    ----------
    timestamps_s : (N,) frame times shared by the studies
    studies : label -> (R, B, N) NEES (R runs, B blocks in the order of ``blocks``)
    blocks : block name -> dof, e.g. {"pose": 6, "position": 3, "rotation": 3}
    alpha : significance of the pointwise band (drawn for each distinct run count)
    """
    t = np.asarray(timestamps_s, dtype=np.float64) - float(timestamps_s[0])
    fig = Figure(figsize=(10, 2.8 * len(blocks)), layout="constrained")
    axs = fig.subplots(len(blocks), 1, sharex=True, squeeze=False)[:, 0]
    colors = ["tab:red", "tab:orange", "tab:blue", "tab:purple", "tab:brown", "tab:gray"]
    for b, (ax, (name, dof)) in enumerate(zip(axs, blocks.items())):
        banded: set[int] = set()
        for i, (label, nees) in enumerate(studies.items()):
            mean, lo, hi, _ = anees_over_time(nees[:, b, :], dof, alpha)
            if nees.shape[0] not in banded:  # the band depends on the run count only
                banded.add(nees.shape[0])
                ax.fill_between(t, lo, hi, color="tab:green", alpha=0.2, step="mid",
                                label=f"{100 * (1 - alpha):g}% chi-square band ({nees.shape[0]} runs)")
            ax.plot(t, mean, color=colors[i % len(colors)], lw=1.2, label=f"{label} ({nees.shape[0]} runs)")
        ax.axhline(dof, color="k", lw=0.6, ls="--")
        ax.set_yscale("log")
        ax.set_ylabel(f"{name} ANEES (dof {dof})")
        ax.legend(loc="upper left", fontsize=8)
    axs[-1].set_xlabel("time [s]")
    if title:
        fig.suptitle(title)
    return fig
