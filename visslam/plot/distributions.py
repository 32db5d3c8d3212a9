"""Box or violin plots of per-run values (ATE, ANEES) across estimators x scenarios, as
evo_res and rpg_trajectory_evaluation draw them: scenarios along x, one box per estimator."""

from __future__ import annotations

from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, NullFormatter
from numpy.typing import NDArray

COLORS = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:gray"]


def _panel(ax, data: dict[str, dict[str, NDArray]], estimators: list[str], kind: str, ylabel: str,
           reference: float | None, log: bool) -> None:
    scenarios = list(data)
    k = len(estimators)
    width = 0.8 / max(k, 1)
    for j, est in enumerate(estimators):
        pos, vals = [], []
        for i, scen in enumerate(scenarios):
            x = data[scen].get(est)
            if x is not None and x.size:
                pos.append(i + (j - (k - 1) / 2) * width)
                vals.append(x)
        if not vals:
            continue
        color = COLORS[j % len(COLORS)]
        if kind == "violin":
            parts = ax.violinplot(vals, positions=pos, widths=0.9 * width, showmedians=True)
            for body in parts["bodies"]:
                body.set_facecolor(color)
                body.set_alpha(0.5)
            for key in ("cbars", "cmins", "cmaxes", "cmedians"):
                if key in parts:
                    parts[key].set_color(color)
        else:
            bp = ax.boxplot(vals, positions=pos, widths=0.9 * width, patch_artist=True, manage_ticks=False)
            for box in bp["boxes"]:
                box.set_facecolor(color)
                box.set_alpha(0.5)
            for key in ("medians",):
                for line in bp[key]:
                    line.set_color("k")
        ax.plot([], [], color=color, lw=6, alpha=0.5, label=est)  # legend entry
    if reference is not None:
        ax.axhline(reference, color="k", lw=0.8, ls="--", label=f"expected ({reference:g})")
    ax.set_xticks(range(len(scenarios)))
    ax.set_xticklabels(scenarios, rotation=0)
    if log:
        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(FuncFormatter(lambda y, _: f"{y:g}"))  # 4, 10, 1e-16: not 4 x 10^0
        ax.yaxis.set_minor_formatter(NullFormatter())
    ax.set_ylabel(ylabel)
    ax.grid(axis="y", alpha=0.3)


def distributions_figure(panels: list[tuple[str, dict[str, dict[str, NDArray]], float | None, bool]],
                         kind: str = "box", title: str = "") -> Figure:
    """One panel per quantity, stacked.

    Parameters
    ----------
    panels : (ylabel, scenario -> estimator -> (R,) values, reference line or None, log y) per panel
    kind : "box" or "violin"
    title : figure title
    """
    if kind not in ("box", "violin"):
        raise ValueError(f"kind must be box or violin, got {kind!r}")
    estimators: list[str] = []
    n_scen = 1
    for _, data, _, _ in panels:
        n_scen = max(n_scen, len(data))
        for d in data.values():
            estimators += [e for e in d if e not in estimators]
    fig = Figure(figsize=(max(6.0, 1.2 + 1.6 * n_scen * max(1, len(estimators)) ** 0.5), 3.2 * len(panels)),
                 layout="constrained")
    axs = fig.subplots(len(panels), 1, squeeze=False)[:, 0]
    for ax, (ylabel, data, ref, log) in zip(axs, panels):
        _panel(ax, data, estimators, kind, ylabel, ref, log)
    axs[0].legend(loc="best", fontsize=8)
    if title:
        fig.suptitle(title)
    return fig

