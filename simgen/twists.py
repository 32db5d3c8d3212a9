"""True body twists from consecutive poses (the course's motion model, exactly)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from visslam.core import se3


def true_twists(world_T_imu: NDArray, t_s: NDArray) -> NDArray[np.float64]:
    """(N, 6) twists ``u_k = log(T_k^-1 T_{k+1}) / tau_k`` with ``tau_k = t[k+1] - t[k]``.

    So ``T[k+1] = T[k] exp(tau_k u_k^)`` holds to round-off with the stored time stamps;
    the last column repeats the previous twist (zero when N = 1).

    Parameters
    ----------
    world_T_imu : (N, 4, 4)
    t_s : (N,) strictly increasing
    """
    N = world_T_imu.shape[0]
    u = np.zeros((N, 6))
    if N > 1:
        rel = se3.inverse(world_T_imu[:-1]) @ world_T_imu[1:]
        u[:-1] = se3.log(rel) / np.diff(t_s)[:, None]
        u[-1] = u[-2]
    return u


def poses_at(world_T_imu: NDArray, t_s: NDArray, t_query: NDArray) -> NDArray[np.float64]:
    """(Q, 4, 4) poses of the course's motion model at times ``t_query`` (Q,).

    Between frames the model moves with the constant twist of the step,
    ``T(t) = T_j exp((t - t_j) u_j^)`` for ``t_j <= t < t_(j+1)`` (:func:`true_twists`); before
    ``t_0`` and after ``t_(N-1)`` it goes on with the first and last step's twist. At the frame
    times it returns the poses themselves (to round-off).

    Parameters
    ----------
    world_T_imu : (N, 4, 4), N >= 2
    t_s : (N,) strictly increasing
    t_query : (Q,)
    """
    u = true_twists(world_T_imu, t_s)
    j = np.clip(np.searchsorted(t_s, t_query, side="right") - 1, 0, t_s.shape[0] - 2)
    dt = t_query - t_s[j]
    return world_T_imu[j] @ se3.exp(dt[:, None] * u[j])


def offset_twists(world_T_imu: NDArray, t_s: NDArray, offset_s: float) -> tuple[NDArray, NDArray]:
    """Twists (N, 6) an IMU ``offset_s`` seconds off the images reports, and the poses (N, 4, 4)
    they belong to.

    Column k carries the model's pose at ``t_k + offset`` to the pose at ``t_(k+1) + offset`` in
    ``tau_k = t_(k+1) - t_k`` (:func:`poses_at`): the twist of the course's motion model at the
    shifted times, so an estimator that integrates them from the true pose at ``t_k + offset``
    follows the shifted truth exactly. ``offset_s = 0`` gives :func:`true_twists` itself.
    """
    if offset_s == 0.0 or world_T_imu.shape[0] < 2:
        return true_twists(world_T_imu, t_s), world_T_imu
    shifted = poses_at(world_T_imu, t_s, t_s + offset_s)
    return true_twists(shifted, t_s), shifted
