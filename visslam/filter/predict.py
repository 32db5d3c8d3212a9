"""EKF prediction on SE(3) from IMU twists: ``mu <- mu exp(tau u^)``, ``P <- F P F' + W``.

Right-perturbation error ``T_true = mu exp(xi^)`` with ``F = exp(-tau ad(u))`` from
:func:`visslam.core.se3.transition` (closed form, no matrix exponential).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from visslam.core import se3
from visslam.filter.layout import POSE


def predict_mean(mu: NDArray[np.float64], u: NDArray[np.float64], tau: float) -> NDArray[np.float64]:
    """Pose mean after one step: ``mu exp(tau u^)``; mu (4, 4), u (6,) ``[v; w]``."""
    return mu @ se3.exp(tau * np.asarray(u))


def predict_joint_covariance(
    P: NDArray[np.float64], u: NDArray[np.float64], tau: float, W: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Covariance of a joint state ``[pose (6); landmarks (3L)]`` after one step.

    Landmarks are static, so only the pose rows and columns change:
    ``P_pp <- F P_pp F' + W`` and ``P_pl <- F P_pl``.

    Parameters
    ----------
    P : (n, n), laid out as :class:`visslam.filter.layout.Layout`
    u : (6,) twist, tau : step (s), W : (6, 6) process noise

    Returns
    -------
    (n, n) new array
    """
    return propagate_pose_rows(P, se3.transition(u, tau), W)


def propagate_pose_rows(P: NDArray[np.float64], F: NDArray[np.float64], W: NDArray[np.float64]) -> NDArray[np.float64]:
    """``P_pp <- F P_pp F' + W``, ``P_pl <- F P_pl`` (new array) for any pose transition F (6, 6);
    P (n, n) with the pose block first, W (6, 6)."""
    out = P.copy()
    FP = F @ P[POSE]  # (6, n): F P_pp and F P_pl
    out[POSE] = FP
    out[:, POSE] = FP.T
    out[POSE, POSE] = FP[:, POSE] @ F.T + W  # P_pp = F P_pp F' + W
    out[POSE, POSE] = 0.5 * (out[POSE, POSE] + out[POSE, POSE].T)
    return out


def dead_reckoning(
    world_T_imu0: NDArray[np.float64], twists: NDArray[np.float64], tau_s: NDArray[np.float64],
    velocity_frame: str = "body",
) -> NDArray[np.float64]:
    """Integrate twists from ``world_T_imu0``: ``T[k+1] = T[k] exp(tau_k u_k^)``.

    Parameters
    ----------
    world_T_imu0 : (4, 4) first pose
    twists : (N, 6) measured twists ``[v; w]``
    tau_s : (N,) step of each twist column (the last is unused)
    velocity_frame : frame of the linear velocities (:mod:`visslam.filter.velocity_frame`);
        "level" converts each to the body frame at the pose it starts from

    Returns
    -------
    (N, 4, 4) poses
    """
    if velocity_frame != "body":
        from visslam.filter import velocity_frame as vf

        return vf.dead_reckoning(velocity_frame, world_T_imu0, twists, tau_s)
    n = twists.shape[0]
    steps = se3.exp(tau_s[:, None] * twists)  # batched closed-form exponentials
    T = np.empty((n, 4, 4))
    T[0] = world_T_imu0
    for k in range(1, n):  # a cumulative product; 4x4 matmuls are cheap
        T[k] = T[k - 1] @ steps[k - 1]
    return T


def predict_covariances(
    P0: NDArray[np.float64], twists: NDArray[np.float64], tau_s: NDArray[np.float64], W: NDArray[np.float64],
    velocity_frame: str = "body", poses: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Pose covariances of dead reckoning, (N, 6, 6).

    Parameters
    ----------
    P0 : (6, 6) initial covariance
    twists : (N, 6), tau_s : (N,)
    W : (N, 6, 6) process noise of each step
    velocity_frame : frame of the linear velocities; other than "body" the transition carries
        the body twist's dependence on the pose (:mod:`visslam.filter.velocity_frame`) and needs
    poses : (N, 4, 4) the dead-reckoned poses it is linearized at
    """
    if velocity_frame != "body":
        from visslam.filter import velocity_frame as vf

        if poses is None:
            raise ValueError(f"predict_covariances: velocity frame {velocity_frame!r} needs the poses")
        return vf.predict_covariances(velocity_frame, P0, poses, twists, tau_s, W)
    n = twists.shape[0]
    F = se3.transition(twists, tau_s)  # (N, 6, 6)
    P = np.empty((n, 6, 6))
    P[0] = P0
    for k in range(1, n):
        Pk = F[k - 1] @ P[k - 1] @ F[k - 1].T + W[k - 1]  # P = F P F' + W
        P[k] = 0.5 * (Pk + Pk.T)
    return P


def propagate_twist_error(P: NDArray[np.float64], F: NDArray[np.float64], G: NDArray[np.float64],
                          U: NDArray[np.float64], W: NDArray[np.float64]) -> NDArray[np.float64]:
    """``P <- Phi P Phi' + G W G'`` (new array) with ``Phi = blockdiag(F, I) + G U S``.

    The prediction of a state whose twist error depends on its pose error (a velocity frame
    other than the body's, :mod:`visslam.filter.velocity_frame`):
    ``x_{k+1} = blockdiag(F, I) x_k + G (U S x_k + w)``, with ``S x`` the variant's pose error,
    G its noise columns and ``w ~ N(0, W)``.

    Parameters
    ----------
    P : (n, n) joint covariance, pose first
    F : (6, 6) pose transition without the twist error
    G : (n, 6) how a body twist error moves every error coordinate
    U : (6, 6) that twist error (times the step) per unit of the variant's pose error
    W : (6, 6) process noise

    Returns
    -------
    (n, n) new array
    """
    K = G @ U  # Phi = E + K S with E = blockdiag(F, I)
    C = P[:, POSE].copy()
    C[POSE] = F @ P[POSE, POSE]  # E P S'
    KC = K @ C.T
    out = propagate_pose_rows(P, F, np.zeros((6, 6)))  # E P E'
    out += KC + KC.T + K @ P[POSE, POSE] @ K.T + G @ W @ G.T
    return 0.5 * (out + out.T)
