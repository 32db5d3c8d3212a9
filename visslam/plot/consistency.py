"""NEES/ANEES against time with the chi-square band, and the NIS histogram against its pdf."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray
from scipy.stats import chi2

from visslam.eval.consistency import anees_over_time


def nees_figure(timestamps_s: NDArray, nees_by_quantity: dict[str, tuple[NDArray, int]],
                alpha: float = 0.01, title: str = "") -> Figure:
    """One panel per quantity: (A)NEES over runs at each frame with its ``1 - alpha`` band.

    Parameters
    ----------
    timestamps_s : (N,)
    nees_by_quantity : name -> ((R, N) or (N,) NEES, dof); R = 1 gives the single-run band
    alpha : significance of the pointwise band
    """
    t = np.asarray(timestamps_s, dtype=np.float64) - float(timestamps_s[0])
    fig = Figure(figsize=(10, 2.6 * max(len(nees_by_quantity), 1)), layout="constrained")
    axs = np.atleast_1d(fig.subplots(len(nees_by_quantity), 1, sharex=True, squeeze=False)[:, 0])
    series = {name: (np.atleast_2d(a), dof, anees_over_time(np.atleast_2d(a), dof, alpha)) for name, (a, dof) in
              nees_by_quantity.items()}
    # one scale for every panel (log when any panel leaves its band by more than 20x dof)
    log = any(np.nanmax(s[2][0], initial=0.0) > 20 * s[1] for s in series.values())
    for ax, (name, (a, dof, (mean, lo, hi, _))) in zip(axs, series.items()):
        label = "NEES" if a.shape[0] == 1 else f"ANEES ({a.shape[0]} runs)"
        ax.fill_between(t, lo, hi, color="tab:green", alpha=0.25, step="mid",
                        label=f"{100 * (1 - alpha):g}% chi-square band")
        ax.plot(t, mean, color="tab:blue", lw=1.0, label=label)
        ax.axhline(dof, color="k", lw=0.6, ls="--", label=f"dof = {dof}")
        ax.set_ylabel(f"{name}")
        if log:
            ax.set_yscale("log")
        ax.legend(loc="upper left", fontsize=8)
    axs[-1].set_xlabel("time [s]")
    if title:
        fig.suptitle(title)
    return fig


def nis_figure(nis: NDArray, dof: int = 4, gate_probability: float | None = None, title: str = "") -> Figure:
    """Histogram (density) of NIS values against the chi-square pdf (truncated at the gate).

    Parameters
    ----------
    nis : (Q,) NIS of the accepted updates (NaN ignored)
    dof : dof of one NIS value (4 per stereo observation)
    gate_probability : the filter's gate, None when it did not gate
    """
    x = np.asarray(nis, dtype=np.float64)
    x = x[np.isfinite(x)]
    fig = Figure(figsize=(7, 4.5), layout="constrained")
    ax = fig.subplots()
    top = chi2.ppf(gate_probability, dof) if gate_probability else chi2.ppf(0.999, dof)
    top = max(top, float(np.percentile(x, 99.5))) if x.size else top
    bins = np.linspace(0.0, top, 60)
    if x.size:
        ax.hist(x, bins=bins, density=True, color="tab:blue", alpha=0.6, label=f"NIS ({x.size} updates)")
    g = np.linspace(1e-3, top, 400)
    pdf = chi2.pdf(g, dof)
    if gate_probability:
        pdf = np.where(g <= chi2.ppf(gate_probability, dof), pdf / gate_probability, 0.0)
    ax.plot(g, pdf, color="k", lw=1.5, label=f"chi-square pdf, {dof} dof" + (" (gated)" if gate_probability else ""))
    ax.set_xlabel("NIS")
    ax.set_ylabel("density")
    ax.legend()
    if title:
        ax.set_title(title)
    return fig
