"""The frame the file's linear velocities are expressed in: a component chosen by name.

==========  ===============================================================================
``body``    the course's convention (and the seed formulation): ``u = [v; w]`` is the body
            twist as it stands
``level``   KITTI's OXTS convention (``vf, vl, vu`` parallel to the earth's surface): the
            velocity is in the pose's heading-only frame ``world_R_level = Rz(yaw)``, so the
            body twist is ``u = [R_tilt' v_level; w]`` (:mod:`visslam.core.level`)
==========  ===============================================================================

World z is up: simgen's world is level and the filter starts at the true first pose; on real
files the world is the first IMU frame, taken as level, so a drive that starts tilted carries
that tilt as an error of the model (documented in docs/consistency.md, "Level-frame velocities").

The prediction keeps the seed formulation, ``mu <- mu exp(tau u^)`` with the body twist at the
current mean. The body twist now depends on the pose's roll and pitch: its error is
``du = U xi`` with ``xi`` the right-perturbation pose error (``T_true = mu exp(xi^)``) and
``U = [[0, dv_body/dphi], [0, 0]]`` (6, 6), so the step is
``exp(tau (u + U xi)^) = exp(tau u^) exp((D xi)^)`` to first order with ``D = J_r(tau u) tau U``
(SE(3)'s right Jacobian, :func:`visslam.core.se3.right_jacobian`; it matters: the level world
velocity does not depend on the tilt, so ``Ad(exp(-tau u))``'s tilt-to-position term and
``tau U`` nearly cancel and what is left is of the order of ``J_r - I``). Every variant lets
``D xi`` enter where a body twist perturbation of the step enters: the identity for
``ekf``/``fej``, ``Ad(X_{k+1})`` (the noise columns) for the invariant filters, with
``xi = Ad(mu^-1) xi_inv`` there; so no variant copies the loop. (The twist noise keeps the seed
convention, ``exp(tau u^) exp(w^)`` with ``W = tau^2 S``.) The velocity noise is white in
the level frame, so its body-frame covariance is ``C S_v C'`` with ``C = R_tilt'`` (the same
matrix when ``S_v`` is isotropic, and then left untouched).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import numpy as np
from numpy.typing import NDArray

from visslam.core import level, se3
from visslam.errors import ConfigError

FRAMES = ("body", "level")
CHOICES = ("auto",) + FRAMES  # "auto": the velocity-frame doctor decides (visslam.filter.run)

TwistJacobian = Callable[[NDArray[np.float64]], NDArray[np.float64]]


def check(name: object) -> str:
    """``name`` when it is a velocity frame ("body", "level"), else ConfigError."""
    if not isinstance(name, str) or name not in FRAMES:
        raise ConfigError(f"velocity_frame must be one of {', '.join(CHOICES)}, got {name!r}")
    return name


def body_twist(frame: str, world_T_imu: NDArray, u: NDArray) -> NDArray[np.float64]:
    """The body twist ``[v_body; w]`` (..., 6) of measured twists u (..., 6) at poses (..., 4, 4)."""
    if check(frame) == "body":
        return u
    out = np.array(u, dtype=np.float64, copy=True)
    out[..., :3] = level.body_velocity(np.asarray(world_T_imu)[..., :3, :3], out[..., :3])
    return out


def twist_jacobian(frame: str, world_T_imu: NDArray, u: NDArray) -> NDArray[np.float64] | None:
    """``U = d u_body / d xi`` (..., 6, 6) at poses (..., 4, 4) for measured twists u (..., 6),
    right perturbation ``T exp(xi^)``; None when the body twist does not depend on the pose."""
    if check(frame) == "body":
        return None
    J = level.body_velocity_jacobian(np.asarray(world_T_imu)[..., :3, :3], np.asarray(u)[..., :3])
    U = np.zeros(J.shape[:-2] + (6, 6))
    U[..., :3, 3:] = J
    return U


def step_error(frame: str, world_T_imu: NDArray, u: NDArray, tau: float | NDArray) -> NDArray[np.float64] | None:
    """``D = J_r(tau u_body) tau U`` (..., 6, 6): the step ``exp(tau u_body(T exp(xi^))^)`` is
    ``exp(tau u_body(T)^) exp((D xi)^)`` to first order; None for the body frame."""
    U = twist_jacobian(frame, world_T_imu, u)
    if U is None:
        return None
    tau = np.asarray(tau, dtype=np.float64)
    return se3.right_jacobian(tau[..., None] * body_twist(frame, world_T_imu, u)) @ (tau[..., None, None] * U)


def jacobian_function(frame: str, u: NDArray, tau: float) -> TwistJacobian | None:
    """``pose -> D`` (:func:`step_error`) for the measured twist u (6,) over ``tau`` s, or None
    (body): what a variant's predict takes, so each evaluates it where it linearizes (``fej`` at
    its first estimates)."""
    return None if check(frame) == "body" else partial(step_error, frame, u=np.array(u, dtype=np.float64),
                                                      tau=float(tau))


def body_noise(frame: str, world_T_imu: NDArray, W: NDArray) -> NDArray[np.float64]:
    """Process noise W (..., 6, 6) of twists measured in ``frame``, as the body twist sees it at
    poses (..., 4, 4): ``G W G'`` with ``G = blockdiag(R_tilt', I)`` (W itself when every velocity
    block is isotropic)."""
    if check(frame) == "body":
        return W
    Wv = W[..., :3, :3]
    if np.count_nonzero(Wv - Wv[..., :1, :1] * np.eye(3)) == 0 and not np.any(W[..., :3, 3:]):
        return W  # C (s I) C' = s I exactly: no round-off, stays diagonal
    C = level.level_to_body(np.asarray(world_T_imu)[..., :3, :3])
    G = np.zeros(C.shape[:-2] + (6, 6))
    G[..., :3, :3] = C
    G[..., 3:, 3:] = np.eye(3)
    return G @ W @ np.swapaxes(G, -1, -2)


def dead_reckoning(frame: str, world_T_imu0: NDArray, twists: NDArray, tau_s: NDArray) -> NDArray[np.float64]:
    """``T[k+1] = T[k] exp(tau_k u_body(T[k], u_k)^)`` from ``world_T_imu0`` (4, 4): (N, 4, 4).

    Body frame: :func:`visslam.filter.predict.dead_reckoning`'s batched product is used
    instead (the same numbers); this loop is for frames whose body twist needs the pose.
    """
    n = twists.shape[0]
    T = np.empty((n, 4, 4))
    T[0] = world_T_imu0
    for k in range(1, n):
        T[k] = T[k - 1] @ se3.exp(tau_s[k - 1] * body_twist(frame, T[k - 1], twists[k - 1]))
    return T


def predict_covariances(frame: str, P0: NDArray, poses: NDArray, twists: NDArray, tau_s: NDArray,
                        W: NDArray) -> NDArray[np.float64]:
    """Dead-reckoning pose covariances (N, 6, 6) along ``poses`` (N, 4, 4):
    ``P <- F P F' + W_body`` with ``F = Ad(exp(-tau u_body)) + D`` (module docstring)."""
    n = twists.shape[0]
    T, u, tau = poses[:-1], twists[:-1], tau_s[:-1]  # every step's transition at once
    F = se3.transition(body_twist(frame, T, u), tau) + step_error(frame, T, u, tau)
    W_body = body_noise(frame, T, W[:-1])
    P = np.empty((n, 6, 6))
    P[0] = P0
    for k in range(1, n):
        Pk = F[k - 1] @ P[k - 1] @ F[k - 1].T + W_body[k - 1]  # P = F P F' + W
        P[k] = 0.5 * (Pk + Pk.T)
    return P
