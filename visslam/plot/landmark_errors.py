"""Top view of estimated landmarks with their 3-sigma error ellipses, true landmarks and paths."""

from __future__ import annotations

import numpy as np
from matplotlib.collections import EllipseCollection
from matplotlib.figure import Figure
from numpy.typing import NDArray


def ellipse_axes(cov_xy: NDArray, n_sigma: float = 3.0) -> tuple[NDArray, NDArray, NDArray]:
    """Full widths, heights and angles (deg) of the ``n_sigma`` ellipses of (M, 2, 2) covariances."""
    w, V = np.linalg.eigh(0.5 * (cov_xy + np.swapaxes(cov_xy, 1, 2)))
    w = np.clip(w, 0.0, None)
    major = V[:, :, 1]
    angle = np.degrees(np.arctan2(major[:, 1], major[:, 0]))
    return 2 * n_sigma * np.sqrt(w[:, 1]), 2 * n_sigma * np.sqrt(w[:, 0]), angle


def landmark_error_figure(m_world_est: NDArray, landmark_covariance: NDArray, initialized: NDArray,
                          est_world_T_imu: NDArray, m_world_true: NDArray | None = None,
                          gt_world_T_imu: NDArray | None = None, title: str = "") -> Figure:
    """Two panels. Left, the x-y top view: trajectory, estimated landmarks, the 3-sigma ellipses
    (x-y marginal) of the landmarks whose ellipse fits the view (far, low-disparity points have
    ellipses of hundreds of metres that would cover everything; they are counted, not drawn),
    and the truth when given; the view is the trajectory's extent plus most landmarks. Right,
    each landmark's position error (with the truth) and 3-sigma against its distance from the
    trajectory, log-log: where the map is good and where the stereo depth gives out.

    Parameters
    ----------
    m_world_est : (M, 3)
    landmark_covariance : (M, 3, 3)
    initialized : (M,) bool
    est_world_T_imu : (N, 4, 4)
    m_world_true : (M, 3) or None
    gt_world_T_imu : (N, 4, 4) or None
    """
    ok = np.asarray(initialized, dtype=bool) & np.all(np.isfinite(m_world_est), axis=1)
    ok &= np.all(np.isfinite(landmark_covariance), axis=(1, 2))
    m = np.asarray(m_world_est)[ok]
    cov3 = np.asarray(landmark_covariance)[ok]
    cov = cov3[:, :2, :2]
    path = np.asarray(est_world_T_imu)[:, :3, 3]
    fig = Figure(figsize=(13, 6.5), layout="constrained")
    ax, ax2 = fig.subplots(1, 2, width_ratios=[1.3, 1])
    if gt_world_T_imu is not None:
        ax.plot(gt_world_T_imu[:, 0, 3], gt_world_T_imu[:, 1, 3], color="k", lw=1.0, label="ground truth")
    ax.plot(path[:, 0], path[:, 1], color="tab:red", lw=1.0, label="estimate")
    # the view: the trajectory and the central 98 % of the landmarks, with a margin
    pts = np.vstack([path[:, :2], np.percentile(m[:, :2], [1, 99], axis=0)]) if m.size else path[:, :2]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.05 * max(float(np.max(hi - lo)), 1.0)
    lo, hi = lo - pad, hi + pad
    if m_world_true is not None:
        mt = np.asarray(m_world_true)[ok]
        ax.scatter(mt[:, 0], mt[:, 1], s=3, color="k", marker="x", lw=0.5, label="true landmarks")
    if m.size:
        wdt, hgt, ang = ellipse_axes(cov)
        fits = wdt < 0.05 * float(np.max(hi - lo))
        if np.any(fits):
            ax.add_collection(EllipseCollection(wdt[fits], hgt[fits], ang[fits], units="xy", offsets=m[fits, :2],
                                                offset_transform=ax.transData, facecolors="none",
                                                edgecolors="tab:blue", linewidths=0.5, alpha=0.7))
        ax.scatter(m[:, 0], m[:, 1], s=2, color="tab:blue",
                   label=f"landmarks; 3σ ellipses of {int(fits.sum())} (the other {int((~fits).sum())} are "
                         "wider than 5 % of the view)")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal", adjustable="box")  # both limits are fixed: the box adapts
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="best", fontsize=8)
    if m.size:
        dist = np.array([np.min(np.linalg.norm(path - x, axis=1)) for x in m])  # from the trajectory
        sigma3 = 3 * np.sqrt(np.clip(np.trace(cov3, axis1=1, axis2=2), 0, None))
        ax2.scatter(dist, sigma3, s=2, color="tab:blue", alpha=0.5, label="3σ (3 sqrt(trace P))")
        if m_world_true is not None:
            err = np.linalg.norm(m - np.asarray(m_world_true)[ok], axis=1)
            ax2.scatter(dist, err, s=2, color="k", alpha=0.5, label="error |m - m_true|")
        ax2.set_xscale("log")
        ax2.set_yscale("log")
        ax2.legend(loc="upper left", fontsize=8, markerscale=4)
    ax2.set_xlabel("distance from the trajectory [m]")
    ax2.set_ylabel("landmark position [m]")
    ax2.grid(True, which="both", alpha=0.3)
    if title:
        fig.suptitle(title)
    return fig
