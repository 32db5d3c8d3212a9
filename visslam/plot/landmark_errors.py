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
    """x-y top view: trajectory, estimated landmarks with 3-sigma ellipses (x-y marginal),
    and the truth when given.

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
    cov = np.asarray(landmark_covariance)[ok][:, :2, :2]
    fig = Figure(figsize=(8, 8), layout="constrained")
    ax = fig.subplots()
    if gt_world_T_imu is not None:
        ax.plot(gt_world_T_imu[:, 0, 3], gt_world_T_imu[:, 1, 3], color="k", lw=1.0, label="ground truth")
    ax.plot(est_world_T_imu[:, 0, 3], est_world_T_imu[:, 1, 3], color="tab:red", lw=1.0, label="estimate")
    if m_world_true is not None:
        mt = np.asarray(m_world_true)[ok]
        ax.scatter(mt[:, 0], mt[:, 1], s=3, color="k", marker="x", lw=0.5, label="true landmarks")
    if m.size:
        wdt, hgt, ang = ellipse_axes(cov)
        ax.add_collection(EllipseCollection(wdt, hgt, ang, units="xy", offsets=m[:, :2],
                                            offset_transform=ax.transData, facecolors="none",
                                            edgecolors="tab:blue", linewidths=0.5, alpha=0.7))
        ax.scatter(m[:, 0], m[:, 1], s=2, color="tab:blue", label="landmarks (3σ ellipses)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="best", fontsize=8)
    if title:
        ax.set_title(title)
    return fig
