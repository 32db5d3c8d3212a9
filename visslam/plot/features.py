"""Figures of stereo feature tracks: pixel errors against the truth with their fitted Gaussian,
track lengths and disparities of several files side by side, and one image with its tracks."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from visslam.eval.pixel_errors import CHANNELS, MISMATCH_PX, robust_sigma

_COLORS = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown"]


def pixel_error_figure(errors: dict[str, NDArray[np.float64]], title: str = "") -> Figure:
    """Histogram of the error of each channel, one outline per file, with the Gaussian of the
    file's robust sigma drawn over it (log count axis, so the tails show).

    Parameters
    ----------
    errors : label -> (P, 4) observed minus true pixel (NaN rows are left out)
    """
    fig = Figure(figsize=(12, 6.5), layout="constrained")
    axs = fig.subplots(2, 2).ravel()
    edges = np.linspace(-2 * MISMATCH_PX, 2 * MISMATCH_PX, 121)
    width = edges[1] - edges[0]
    x = 0.5 * (edges[1:] + edges[:-1])
    for c, (ax, name) in enumerate(zip(axs, CHANNELS)):
        for i, (label, e) in enumerate(errors.items()):
            ec = e[:, c][np.isfinite(e[:, c])]
            if ec.size == 0:
                continue
            color = _COLORS[i % len(_COLORS)]
            counts, _ = np.histogram(np.clip(ec, edges[0], edges[-1]), bins=edges)
            sigma = robust_sigma(ec)
            ax.stairs(counts, edges, color=color, lw=1.2,
                      label=f"{label}: robust sigma (all) {sigma:.2f} px, |e| > {MISMATCH_PX:g} px "
                            f"{100 * np.mean(np.abs(ec) > MISMATCH_PX):.1f} %")
            if sigma > 0:
                mu = float(np.median(ec))
                gauss = ec.size * width * np.exp(-0.5 * ((x - mu) / sigma) ** 2) / (sigma * np.sqrt(2 * np.pi))
                ax.plot(x, gauss, color=color, lw=0.8, ls="--")
        ax.set_yscale("log")
        ax.set_ylim(bottom=0.5)
        ax.set_xlabel(f"{name} error [px] (clipped to +-{2 * MISMATCH_PX:g}; dashed: Gaussian of the robust sigma)")
        ax.set_ylabel("observations")
        ax.legend(loc="upper left", fontsize=7)
    fig.suptitle(title or "pixel error against the truth")
    return fig


def track_figure(track_length: dict[str, NDArray[np.int64]], disparity_px: dict[str, NDArray[np.float64]],
                 title: str = "") -> Figure:
    """Track-length and disparity distributions of several files (densities, so files of
    different sizes compare).

    Parameters
    ----------
    track_length : label -> (M,) frames per column (0 = never observed, left out)
    disparity_px : label -> (P,) ``uL - uR`` per observation
    """
    fig = Figure(figsize=(12, 4), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    longest = max([int(t.max()) for t in track_length.values() if t.size] + [1])
    len_edges = np.arange(0.5, min(longest, 200) + 1.5)
    disp_edges = np.logspace(-1, np.log10(max([float(np.max(d)) for d in disparity_px.values() if d.size] + [10.0])),
                             80)
    for i, label in enumerate(track_length):
        color = _COLORS[i % len(_COLORS)]
        t = track_length[label][track_length[label] > 0]
        if t.size:
            ax1.hist(np.minimum(t, len_edges[-1] - 0.5), bins=len_edges, density=True, histtype="step", color=color,
                     lw=1.2, label=f"{label}: mean {t.mean():.1f}, median {np.median(t):g}, max {t.max()}")
        d = disparity_px.get(label, np.zeros(0))
        if d.size:  # shares per (log-spaced) bin; disparities below the axis are counted in the label only
            shown = d[d >= disp_edges[0]]
            ax2.hist(np.minimum(shown, disp_edges[-1]), bins=disp_edges, weights=np.full(shown.size, 1 / d.size),
                     histtype="step", color=color, lw=1.2,
                     label=f"{label}: median {np.median(d):.2f} px, < {disp_edges[0]:g} px: "
                           f"{100 * np.mean(d < disp_edges[0]):.1f} % (<= 0: {100 * np.mean(d <= 0):.1f} %)")
    ax1.set_xlabel("track length [frames]")
    ax1.set_ylabel("share of tracks")
    ax1.set_yscale("log")
    ax1.legend(fontsize=7)
    ax2.set_xscale("log")
    ax2.set_xlabel("disparity uL - uR [px]")
    ax2.set_ylabel("share of observations")
    ax2.legend(fontsize=7)
    fig.suptitle(title or "tracks")
    return fig


def tracks_on_image_figure(image: NDArray[np.uint8], history: list[NDArray[np.float64]],
                           mismatch: NDArray[np.bool_] | None = None, title: str = "") -> Figure:
    """The left image of one frame with the tracks seen in it: each track's path over the frames
    before (``history``), its current point marked, mismatches (against the truth) in red.

    Parameters
    ----------
    image : (H, W) grey image
    history : per track observed in this frame, (T, 2) its ``uL, vL`` from its first frame to this one
    mismatch : (n_tracks,) this frame's observation is a mismatch, or None without truth
    """
    h, w = image.shape[:2]
    fig = Figure(figsize=(12, 12 * h / w + 0.6), layout="constrained")
    ax = fig.subplots()
    ax.imshow(image, cmap="gray", vmin=0, vmax=255, interpolation="nearest")
    bad = np.zeros(len(history), bool) if mismatch is None else np.asarray(mismatch, bool)
    for path, is_bad in zip(history, bad):
        color = "tab:red" if is_bad else "yellow"
        ax.plot(path[:, 0], path[:, 1], color=color, lw=0.8)
        ax.plot(path[-1, 0], path[-1, 1], "o", ms=2.5, color=color)
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_axis_off()
    n_bad = int(bad.sum())
    ax.set_title((title + ": " if title else "") + f"{len(history)} tracks"
                 + (f", {n_bad} mismatched (> {MISMATCH_PX:g} px from the truth, red)" if mismatch is not None else ""))
    return fig
