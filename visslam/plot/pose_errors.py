"""Per-axis pose errors against time with the filter's +-3 sigma envelopes."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from visslam.eval.consistency import pose_error

AXES_POS = ("x", "y", "z")
AXES_ROT = ("roll", "pitch", "yaw")


def error_envelopes(est_world_T_imu: NDArray, pose_covariance: NDArray) -> tuple[NDArray, NDArray]:
    """1-sigma envelopes of the world position error and of the body rotation error.

    The world position error ``p_true - p_est`` is ``R_est v`` to first order (``v``, ``w``:
    parts of ``xi = log(mu^-1 T_true)``), so its covariance is ``R_est P_vv R_est'``; the
    rotation error is ``w`` itself, with the diagonal of ``P_ww``.

    Parameters
    ----------
    est_world_T_imu : (N, 4, 4)
    pose_covariance : (N, 6, 6) covariance of ``xi`` (``[v; w]``)

    Returns
    -------
    sigma_position_world_m : (N, 3), sigma_rotation_rad : (N, 3)
    """
    R = np.asarray(est_world_T_imu, dtype=np.float64)[:, :3, :3]
    P = np.asarray(pose_covariance, dtype=np.float64)
    P_world = R @ P[:, :3, :3] @ np.swapaxes(R, 1, 2)  # Cov(R v) = R P_vv R'
    sig_p = np.sqrt(np.clip(np.diagonal(P_world, axis1=1, axis2=2), 0.0, None))
    sig_w = np.sqrt(np.clip(np.diagonal(P[:, 3:, 3:], axis1=1, axis2=2), 0.0, None))
    return sig_p, sig_w


def pose_error_figure(timestamps_s: NDArray, est_world_T_imu: NDArray, gt_world_T_imu: NDArray,
                      pose_covariance: NDArray, title: str = "") -> Figure:
    """Position error ``p_true - p_est`` in the world frame and rotation error ``w`` of
    ``xi = log(mu^-1 T_true)`` about the body axes (roll, pitch, yaw), with +-3 sigma
    envelopes from :func:`error_envelopes`.

    Parameters
    ----------
    timestamps_s : (N,)
    est_world_T_imu, gt_world_T_imu : (N, 4, 4)
    pose_covariance : (N, 6, 6) covariance of ``xi`` (``[v; w]``)
    """
    t = np.asarray(timestamps_s, dtype=np.float64) - float(timestamps_s[0])
    est = np.asarray(est_world_T_imu)
    gt = np.asarray(gt_world_T_imu)
    dp = gt[:, :3, 3] - est[:, :3, 3]
    w = np.degrees(pose_error(est, gt)[:, 3:])
    sig_p, sig_w = error_envelopes(est, pose_covariance)
    sig_w = np.degrees(sig_w)

    fig = Figure(figsize=(11, 8), layout="constrained")
    axs = fig.subplots(3, 2, sharex=True)
    for i in range(3):
        for col, (err, sig, name, unit) in enumerate(((dp, sig_p, AXES_POS, "m"), (w, sig_w, AXES_ROT, "deg"))):
            ax = axs[i, col]
            ax.fill_between(t, -3 * sig[:, i], 3 * sig[:, i], color="tab:blue", alpha=0.2, label="±3σ")
            ax.plot(t, err[:, i], color="tab:red", lw=1.0, label="error")
            ax.axhline(0.0, color="k", lw=0.5)
            ax.set_ylabel(f"{name[i]} [{unit}]")
            if i == 0:
                ax.set_title("position error (world)" if col == 0 else "rotation error (body axes)")
    axs[0, 0].legend(loc="upper left", fontsize=8)
    for ax in axs[-1]:
        ax.set_xlabel("time [s]")
    if title:
        fig.suptitle(title)
    return fig
