"""A between factor whose relative motion depends on the first pose: level-frame velocities.

With velocities in the heading-only frame the body twist of step k is
``u_k(T_k) = [R_tilt(T_k)' v_level; w]`` (:mod:`visslam.filter.velocity_frame`), so the
measured relative motion ``M_k = exp(tau u_k(T_k))`` moves with pose k's roll and pitch. A
``gtsam.CustomFactor`` forms it at the current estimate, with GTSAM's between error
``e = Log(M^-1 T_k^-1 T_{k+1})`` and its exact first-order Jacobians (GTSAM's ``[w; v]`` order,
right perturbations ``T exp(d^)``; ``B = T_k^-1 T_{k+1}``, ``E = M^-1 B``):

    de/dd_{k+1} = Jr^-1(e)
    de/dd_k = -Jr^-1(e) (Ad(B^-1) + Ad(E^-1) Jr(tau u) tau U)

where ``U = du/dd_k`` and the second term is the motion's own dependence on the tilt
(``M(T exp d) = M exp(Jr(tau u) tau U d)``). So LM sees that the velocities carry the world
vertical (the tilt is observable through them), which a factor re-formed only between LM
rounds would not: that fixed point is not the MAP estimate. Why a custom factor is affordable:
one Python call per step and linearization (0.13 ms for an error, 0.25 ms with Jacobians),
beside tens of thousands of C++ stereo factors. The noise model stays the one formed at dead
reckoning (its dependence on the tilt is second order: the exponential's right Jacobian and,
for an anisotropic velocity noise, its rotation into the body frame).
"""

from __future__ import annotations

from functools import partial
from typing import Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from visslam.core import level
from visslam.filter.velocity_frame import check

TO_GTSAM = np.r_[3:6, 0:3]  # GTSAM tangent [w; v] <-> the project's twist [v; w] (graph.py's)


def between_error(T1: NDArray, T2: NDArray, u: NDArray, tau: float, frame: str,
                  jacobians: bool = False) -> tuple[NDArray, NDArray | None, NDArray | None]:
    """Error (6,) of the step ``T1 -> T2`` (4, 4) against ``exp(tau u_body(T1)^)``, GTSAM order,
    and its Jacobians (6, 6) with respect to right perturbations of T1 and T2 when asked."""
    u_g = np.empty(6)  # [w; v]
    u_g[:3] = u[3:]
    U_g = None
    if frame == "body":
        u_g[3:] = u[:3]
    else:  # level: the body velocity at T1's tilt, and its Jacobian (the only non-zero block)
        check(frame)
        u_g[3:], J = level.body_velocity_and_jacobian(T1[:3, :3], u[:3])
        U_g = np.zeros((6, 6))
        U_g[3:, :3] = J  # d v / d phi in GTSAM's order
    M = gtsam.Pose3.Expmap(tau * u_g)
    B = gtsam.Pose3(T1).between(gtsam.Pose3(T2))
    E = M.between(B)  # M^-1 B
    e = gtsam.Pose3.Logmap(E)
    if not jacobians:
        return e, None, None
    Jinv = gtsam.Pose3.LogmapDerivative(e)
    H1 = B.inverse().AdjointMap()
    if U_g is not None:
        H1 = H1 + E.inverse().AdjointMap() @ gtsam.Pose3.ExpmapDerivative(tau * u_g) @ (tau * U_g)
    return e, -Jinv @ H1, Jinv


def _error(u: NDArray, tau: float, frame: str, this: Any, values: Any, H: Any) -> NDArray:
    k1, k2 = this.keys()
    e, H1, H2 = between_error(values.atPose3(k1).matrix(), values.atPose3(k2).matrix(), u, tau, frame,
                              jacobians=H is not None)
    if H is not None:
        H[0], H[1] = H1, H2
    return e


def level_between_factor(key1: int, key2: int, u: NDArray, tau: float, frame: str, noise: Any) -> Any:
    """A ``gtsam.CustomFactor`` between poses ``key1`` and ``key2`` for the measured twist u (6,)
    (``[v; w]``, velocity in ``frame``) over ``tau`` s, with the given noise model."""
    return gtsam.CustomFactor(noise, [key1, key2], partial(_error, np.array(u, dtype=np.float64), tau, frame))
