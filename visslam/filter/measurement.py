"""Measurement models: what an estimator predicts for its observations, as one object.

A :class:`MeasurementPrediction` is everything the Kalman update needs from a measurement model
(Stone Soup's ``MeasurementPrediction``): the predicted observations, the Jacobian blocks
against the state's columns (:mod:`visslam.filter.layout`) and the noise of *each* observation.
The Jacobian is block sparse and comes in two parts:

- ``H_shared`` (L, d, k) against the contiguous columns ``shared`` that every observation
  touches (the pose; for a sliding-window filter, the pose and its clones);
- ``H_own`` (L, d, q) against each observation's own columns ``own_cols`` (L, q) (its
  landmark), or None.

:class:`StereoMeasurement` is the stereo model of the filters here: the 4 rows
``[uL, vL, uR, vR]`` of ``z = M pi(cam_T_imu mu^-1 m)`` reduced to 3 by fusing ``vL`` and ``vR``
(:func:`fuse_rows`, an exact reduction). The 4-row prediction and Jacobians come from the
variant (its chart and linearization points), so a model with other Jacobians is passed in,
never patched.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from visslam.filter.layout import POSE, Layout


@dataclass(frozen=True)
class MeasurementPrediction:
    """Predicted observations of L landmarks with their Jacobian blocks and noise.

    Attributes
    ----------
    z_hat : (L, d) predicted (reduced) observations
    H_shared : (L, d, k) Jacobians against the state columns ``shared`` (k columns)
    shared : slice of k contiguous state columns every observation touches
    H_own : (L, d, q) or None, Jacobians against each observation's own columns
    own_cols : (L, q) int or None, those columns (distinct between observations)
    R : (L, d) diagonal of each observation's noise covariance (rows independent), or (d,)
        the same for every observation
    """

    z_hat: NDArray[np.float64]
    H_shared: NDArray[np.float64]
    shared: slice
    H_own: NDArray[np.float64] | None
    own_cols: NDArray[np.int64] | None
    R: NDArray[np.float64]

    @property
    def n_obs(self) -> int:
        return int(self.z_hat.shape[0])

    @property
    def rows(self) -> int:
        """d, rows per observation."""
        return int(self.z_hat.shape[1])

    def take(self, a: NDArray[np.int64]) -> MeasurementPrediction:
        """The observations ``a`` (indices) only."""
        if a.size == self.n_obs:
            return self
        return MeasurementPrediction(self.z_hat[a], self.H_shared[a], self.shared,
                                     None if self.H_own is None else self.H_own[a],
                                     None if self.own_cols is None else self.own_cols[a],
                                     self.R if self.R.ndim == 1 else self.R[a])

    def noise_rows(self) -> NDArray[np.float64]:
        """(L d,) the diagonal of the stacked noise covariance ``blockdiag(R_1, .., R_L)``."""
        return np.tile(self.R, self.n_obs) if self.R.ndim == 1 else self.R.ravel()

    def with_noise(self, R: NDArray[np.float64]) -> MeasurementPrediction:
        """The same prediction with the noise variances R (L, d) (or (d,) for all)."""
        return replace(self, R=np.asarray(R, dtype=np.float64))


def fuse_rows(z: NDArray[np.float64], pixel_variance: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
    """Replace ``vL`` and ``vR`` by their precision-weighted mean: an exact reduction.

    On a rectified rig rows 2 and 4 of ``M`` are equal, so ``vL`` and ``vR`` measure the same
    quantity with independent noise; their weighted mean is a sufficient statistic and the
    difference ``vL - vR`` is pure noise, independent of the state. The EKF update with the
    3 rows ``[uL, v, uR]`` therefore equals the 4-row update exactly (it is 0.4x the cost of
    the Cholesky factor and 0.6x the solve), and the 4-dof NIS is the 3-row NIS plus
    ``(vL - vR)^2 / (var_vL + var_vR)``.

    Parameters
    ----------
    z : (L, 4) observations
    pixel_variance : (4,) diagonal of V, or (L, 4) one per observation

    Returns
    -------
    z3 : (L, 3) ``[uL, v, uR]``, var3 : (3,) or (L, 3) their variances, nis_row : (L,) the
    row-difference part of the NIS
    """
    pv = np.asarray(pixel_variance, dtype=np.float64)
    w_l, w_r = 1.0 / pv[..., 1], 1.0 / pv[..., 3]
    v = (w_l * z[:, 1] + w_r * z[:, 3]) / (w_l + w_r)
    z3 = np.column_stack([z[:, 0], v, z[:, 2]])
    if pv.ndim == 1:  # one V for all
        var3 = np.array([pv[0], 1.0 / (w_l + w_r), pv[2]])
    else:
        var3 = np.stack([pv[:, 0], 1.0 / (w_l + w_r), pv[:, 2]], axis=-1)
    nis_row = (z[:, 1] - z[:, 3]) ** 2 / (pv[..., 1] + pv[..., 3])
    return z3, var3, nis_row


@dataclass(frozen=True)
class StereoMeasurement:
    """The stereo observation of landmarks, rows ``vL`` and ``vR`` fused (3 rows each).

    Attributes
    ----------
    pixel_variance : (4,) diagonal of V shared by every observation, or (L, 4) per observation
    """

    pixel_variance: NDArray[np.float64]

    def prediction(self, z_hat: NDArray, H_pose: NDArray, H_lm: NDArray, layout: Layout,
                   slots: NDArray[np.int64]) -> MeasurementPrediction:
        """The fused prediction of the 4-row ``z_hat`` (L, 4), ``H_pose`` (L, 4, 6) and ``H_lm``
        (L, 4, 3) of the landmarks at ``slots`` (rows vL and vR of the Jacobians are equal)."""
        pv = np.asarray(self.pixel_variance, dtype=np.float64)
        w_l, w_r = 1.0 / pv[..., 1], 1.0 / pv[..., 3]
        if pv.ndim == 1:  # one V for all: R (3,)
            R = np.array([pv[0], 1.0 / (w_l + w_r), pv[2]])
        else:
            R = np.stack([pv[:, 0], 1.0 / (w_l + w_r), pv[:, 2]], axis=-1)
        return MeasurementPrediction(z_hat[:, :3], H_pose[:, :3], POSE, H_lm[:, :3], layout.landmark_columns(slots), R)

    def residual(self, z: NDArray[np.float64], prediction: MeasurementPrediction) -> tuple[NDArray, NDArray]:
        """Innovations ``r = z3 - z_hat`` (L, 3) of the observations z (L, 4), and the part of the
        4-dof NIS (L,) the fusion set aside (``(vL - vR)^2 / (var_vL + var_vR)``)."""
        z3, _, nis_row = fuse_rows(z, self.pixel_variance)
        return z3 - prediction.z_hat, nis_row
