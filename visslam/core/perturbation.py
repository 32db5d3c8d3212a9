"""Pose-error conventions of other filters, mapped onto the harness's right perturbation.

The harness's pose error is ``xi = log(mu^-1 T_true)`` with ``xi = [v; w]`` (so
``T_true = mu exp(xi^)``). A filter that reports the covariance ``P_e`` of another error ``e``
is converted with the Jacobian ``A = d xi / d e`` at ``e = 0``: ``P_xi = A P_e A'``.

============================  ====================================  =======================
convention                    error ``e``                           ``A`` (xi = A e)
============================  ====================================  =======================
``right``                     ``T_true = mu exp(e^)``, ``[v; w]``    ``I`` (exact)
``left``                      ``T_true = exp(e^) mu``, ``[v; w]``    ``Ad(mu^-1)`` (exact)
``right-wv``                  as right, ``e = [w; v]``               ``S`` (exact)
``left-wv``                   as left, ``e = [w; v]``                ``Ad(mu^-1) S`` (exact)
``position-world-rotation-``  ``p_true = p + dp`` (world),          ``diag(R', I)`` (first
``body``                      ``R_true = R exp(dth^)``, ``[dp; dth]``  order)
``openvins``                  the same error ordered ``[dth; dp]``   ``diag(R', I) S``
============================  ====================================  =======================

``S = [[0, I], [I, 0]]`` swaps the halves. The left and swapped forms are exact:
``exp(e^) mu = mu exp((Ad(mu^-1) e)^)`` holds for every ``e``, so a Gaussian ``e`` maps to a
Gaussian ``xi``. The position-in-world error is exact in rotation (``w = dth``) and first
order in position: ``mu^-1 T_true = [[exp(dth^), R' dp], [0, 1]]``, whose ``v`` is
``J_l(dth)^-1 R' dp``; the dropped factor differs from ``I`` by ``|dth| / 2`` relative.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from visslam.core import se3, so3

CONVENTIONS = ("right", "left", "right-wv", "left-wv", "position-world-rotation-body", "openvins")
SWAP = np.block([[np.zeros((3, 3)), np.eye(3)], [np.eye(3), np.zeros((3, 3))]])  # [w; v] <-> [v; w]


def to_right_jacobian(convention: str, world_T_imu: ArrayLike) -> NDArray[np.float64]:
    """``A = d xi / d e`` (..., 6, 6) of the harness error ``xi = log(mu^-1 T_true)`` by the
    error ``e`` of ``convention`` (see the module table), at the means ``world_T_imu`` (..., 4, 4)."""
    T = np.asarray(world_T_imu, dtype=np.float64)
    eye = np.broadcast_to(np.eye(6), T.shape[:-2] + (6, 6))
    if convention == "right":
        return eye.copy()
    if convention == "right-wv":
        return eye @ SWAP
    if convention in ("left", "left-wv"):
        A = se3.adjoint(se3.inverse(T))  # exp(e^) mu = mu exp((Ad(mu^-1) e)^)
        return A @ SWAP if convention == "left-wv" else A
    if convention in ("position-world-rotation-body", "openvins"):
        A = np.zeros(T.shape[:-2] + (6, 6))
        A[..., :3, :3] = np.swapaxes(T[..., :3, :3], -1, -2)  # v = R' dp (first order)
        A[..., 3:, 3:] = np.eye(3)  # w = dth
        return A @ SWAP if convention == "openvins" else A
    raise ValueError(f"unknown covariance convention {convention!r} (one of {', '.join(CONVENTIONS)})")


def covariance_to_right(convention: str, world_T_imu: ArrayLike, P: ArrayLike) -> NDArray[np.float64]:
    """The covariance (..., 6, 6) of the harness error ``xi`` from ``P`` (..., 6, 6) of the error
    of ``convention``: ``A P A'`` with ``A`` from :func:`to_right_jacobian`."""
    A = to_right_jacobian(convention, world_T_imu)
    return A @ np.asarray(P, dtype=np.float64) @ np.swapaxes(A, -1, -2)


def retract(convention: str, world_T_imu: ArrayLike, e: ArrayLike) -> NDArray[np.float64]:
    """The true pose (..., 4, 4) that the error ``e`` (..., 6) of ``convention`` describes at
    the mean ``world_T_imu`` (..., 4, 4): the convention's definition, used by the tests that
    check :func:`covariance_to_right` by sampling."""
    T = np.asarray(world_T_imu, dtype=np.float64)
    e = np.asarray(e, dtype=np.float64)
    if convention in ("right-wv", "left-wv", "openvins"):
        e = np.concatenate([e[..., 3:], e[..., :3]], axis=-1)  # to [v; w] / [dp; dth]
    if convention in ("right", "right-wv"):
        return T @ se3.exp(e)
    if convention in ("left", "left-wv"):
        return se3.exp(e) @ T
    if convention in ("position-world-rotation-body", "openvins"):
        out = T.copy() * np.ones(e.shape[:-1] + (1, 1))
        out[..., :3, :3] = T[..., :3, :3] @ so3.exp(e[..., 3:])
        out[..., :3, 3] = T[..., :3, 3] + e[..., :3]
        return out
    raise ValueError(f"unknown covariance convention {convention!r} (one of {', '.join(CONVENTIONS)})")
