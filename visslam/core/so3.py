"""The rotation group SO(3): hat/vee, closed-form exp and log, batched over leading axes.

Rotation vectors ``w`` have shape ``(..., 3)``, rotation matrices ``(..., 3, 3)``.
Near zero angle the closed forms are replaced by Taylor series; near pi the logarithm
is read off the symmetric part of ``R``, where the skew part carries no information.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

# Below this angle (rad) the coefficient functions use their Taylor series (to t^4,
# truncation < 1e-15 there), where the closed forms lose digits to cancellation.
SMALL_ANGLE = 1e-2
# Within this distance of pi the logarithm switches to the symmetric-part branch.
NEAR_PI = 1e-3


def hat(w: ArrayLike) -> NDArray[np.float64]:
    """Skew-symmetric matrix of a 3-vector.

    Parameters
    ----------
    w : (..., 3) array

    Returns
    -------
    (..., 3, 3) array with ``hat(w) @ x == cross(w, x)``.
    """
    w = np.asarray(w, dtype=np.float64)
    if w.ndim == 1:  # one vector: built from floats (indexing 0-d arrays costs ~10x more), the same numbers
        x, y, z = w.tolist()
        return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    W = np.zeros(w.shape[:-1] + (3, 3))
    W[..., 0, 1] = -w[..., 2]
    W[..., 0, 2] = w[..., 1]
    W[..., 1, 0] = w[..., 2]
    W[..., 1, 2] = -w[..., 0]
    W[..., 2, 0] = -w[..., 1]
    W[..., 2, 1] = w[..., 0]
    return W


def vee(W: ArrayLike) -> NDArray[np.float64]:
    """Inverse of :func:`hat`: ``(..., 3, 3) -> (..., 3)`` (uses the skew part)."""
    W = np.asarray(W, dtype=np.float64)
    return 0.5 * np.stack(
        [W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]],
        axis=-1,
    )


def _coefficients(theta: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
    """A = sin t / t, B = (1 - cos t) / t^2, C = (t - sin t) / t^3 with Taylor branches."""
    if np.ndim(theta) == 0:  # one angle: the branch taken only (np.where on 0-d arrays is slow), the same numbers
        return _scalar_coefficients(theta)
    small = theta < SMALL_ANGLE
    t = np.where(small, 1.0, theta)  # placeholder where the series is used
    t2 = theta * theta
    sin_t = np.sin(t)
    A = np.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, sin_t / t)
    # half-angle form of (1 - cos t) / t^2: no cancellation just above SMALL_ANGLE
    B = np.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, 0.5 * (np.sin(0.5 * t) / (0.5 * t)) ** 2)
    C = np.where(small, 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0, (t - sin_t) / (t * t * t))
    return A, B, C


def _scalar_coefficients(theta: np.float64) -> tuple[np.float64, np.float64, np.float64]:
    """:func:`_coefficients` of one angle, by the same operations on numpy scalars."""
    theta = np.float64(theta)
    if theta < SMALL_ANGLE:
        t2 = theta * theta
        return (1.0 - t2 / 6.0 + t2 * t2 / 120.0, 0.5 - t2 / 24.0 + t2 * t2 / 720.0,
                1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0)
    t = theta
    sin_t = np.sin(t)
    return sin_t / t, 0.5 * (np.sin(0.5 * t) / (0.5 * t)) ** 2, (t - sin_t) / (t * t * t)


def exp(w: ArrayLike) -> NDArray[np.float64]:
    """Rodrigues' formula ``R = I + A W + B W^2``.

    Parameters
    ----------
    w : (..., 3) rotation vector (rad)

    Returns
    -------
    (..., 3, 3) rotation matrix
    """
    w = np.asarray(w, dtype=np.float64)
    theta = np.linalg.norm(w, axis=-1)
    A, B, _ = _coefficients(theta)
    W = hat(w)
    return np.eye(3) + A[..., None, None] * W + B[..., None, None] * (W @ W)


def log(R: ArrayLike) -> NDArray[np.float64]:
    """Rotation vector of a rotation matrix, angle in ``[0, pi]``.

    Parameters
    ----------
    R : (..., 3, 3) rotation matrix

    Returns
    -------
    (..., 3) rotation vector
    """
    R = np.asarray(R, dtype=np.float64)
    cos_theta = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    skew = vee(R)  # = sin(theta) * n
    sin_theta = np.linalg.norm(skew, axis=-1)
    # atan2 keeps full precision at small angles, where arccos(cos) loses half the digits
    theta = np.arctan2(sin_theta, cos_theta)

    small = theta < SMALL_ANGLE
    # theta / sin(theta) with its series near zero
    t2 = theta * theta
    scale = np.where(small, 1.0 + t2 / 6.0 + 7.0 * t2 * t2 / 360.0,
                     theta / np.where(small, 1.0, sin_theta))
    w = scale[..., None] * skew

    near_pi = theta > np.pi - NEAR_PI
    if np.any(near_pi):
        w = np.where(near_pi[..., None], _log_near_pi(R, theta, skew), w)
    return w


def _log_near_pi(R: NDArray, theta: NDArray, skew: NDArray) -> NDArray:
    """Near pi: (R + R^T)/2 = cos(t) I + B w w^T, so w w^T is read off the symmetric part."""
    _, B, _ = _coefficients(theta)
    S = 0.5 * (R + np.swapaxes(R, -1, -2)) - np.cos(theta)[..., None, None] * np.eye(3)
    wwT = S / B[..., None, None]
    diag = np.diagonal(wwT, axis1=-2, axis2=-1)
    i = np.argmax(diag, axis=-1)
    col = np.take_along_axis(wwT, i[..., None, None], axis=-1)[..., 0]  # (..., 3) = w_i * w
    wi = np.sqrt(np.maximum(np.take_along_axis(diag, i[..., None], axis=-1), 1e-300))
    w = col / wi
    # The skew part is A * w with A > 0 below pi: it fixes the sign when it is not zero.
    flip = np.sum(w * skew, axis=-1) < 0
    return np.where(flip[..., None], -w, w)


def left_jacobian(w: ArrayLike) -> NDArray[np.float64]:
    """SO(3) left Jacobian ``J = I + B W + C W^2``, the ``V`` matrix of SE(3)'s exp.

    Parameters
    ----------
    w : (..., 3)

    Returns
    -------
    (..., 3, 3)
    """
    w = np.asarray(w, dtype=np.float64)
    theta = np.linalg.norm(w, axis=-1)
    _, B, C = _coefficients(theta)
    W = hat(w)
    return np.eye(3) + B[..., None, None] * W + C[..., None, None] * (W @ W)


def exp_and_left_jacobian(w: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(exp(w), left_jacobian(w))``, (..., 3, 3) each, sharing the angle, its coefficients and
    ``W^2`` (the same numbers as the two calls; SE(3)'s exp needs both)."""
    w = np.asarray(w, dtype=np.float64)
    theta = np.sqrt(np.add.reduce(w * w, axis=-1))  # np.linalg.norm(w, axis=-1), without its dispatch
    A, B, C = _coefficients(theta)
    W = hat(w)
    WW = W @ W
    I = np.eye(3)
    B = B[..., None, None]
    return I + A[..., None, None] * W + B * WW, I + B * W + C[..., None, None] * WW


def left_jacobian_inverse(w: ArrayLike) -> NDArray[np.float64]:
    """Inverse of :func:`left_jacobian`: ``I - W/2 + D W^2``, ``D = (1 - (t/2) cot(t/2)) / t^2``.

    Parameters
    ----------
    w : (..., 3), angle below 2 pi

    Returns
    -------
    (..., 3, 3)
    """
    w = np.asarray(w, dtype=np.float64)
    theta = np.linalg.norm(w, axis=-1)
    small = theta < SMALL_ANGLE
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    D = np.where(small, 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0,
                 (1.0 - 0.5 * t / np.tan(0.5 * t)) / (t * t))
    W = hat(w)
    return np.eye(3) - 0.5 * W + D[..., None, None] * (W @ W)
