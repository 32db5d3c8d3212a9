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
