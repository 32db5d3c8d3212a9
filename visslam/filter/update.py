"""Stereo EKF updates: batched innovations, per-landmark chi-square gate, covariance forms.

Two updates share the gate: the joint update of pose + active landmarks (SLAM; every filter
variant hands :func:`gated_update` its :class:`~visslam.filter.measurement.MeasurementPrediction`,
and :func:`kalman_update` is the only covariance algebra of the joint state) and the independent
3x3 landmark updates with the pose held fixed (mapping). Mapping uses the Joseph form
``P = (I - K H) P (I - K H)' + K V K'`` because it stays symmetric positive semi-definite under
round-off and for any gain, which the short form ``(I - K H) P`` does not; the joint update
offers it as an option beside the cheaper symmetric Cholesky form.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.linalg.lapack
from numpy.typing import NDArray

from visslam.core.stereo import ObservationJacobians, StereoCamera, camera_points, observation_jacobians
from visslam.filter.gate import IDENTITY_WEIGHTS, ChiSquareGate, Gate, RobustWeights, mahalanobis
from visslam.filter.measurement import MeasurementPrediction
from visslam.filter.submatrix import take_cols, take_rows_cols


def usable(z: NDArray[np.float64], min_disparity_px: float) -> NDArray[np.bool_]:
    """(L,) observations that are finite with disparity ``uL - uR > min_disparity_px``."""
    return np.all(np.isfinite(z), axis=1) & (z[:, 0] - z[:, 2] > min_disparity_px)


def in_front(camera: StereoCamera, mu: NDArray, m_world: NDArray, min_depth_m: float) -> NDArray[np.bool_]:
    """(L,) landmarks whose predicted depth in the left camera exceeds ``min_depth_m``."""
    q = camera_points(camera, mu, m_world)
    return np.isfinite(q[:, 2]) & (q[:, 2] > min_depth_m)


@dataclass(frozen=True)
class UpdateOutcome:
    """Bookkeeping of one frame's update.

    Attributes
    ----------
    accepted : (L,) bool, observation used as an update
    nis : (L,) NIS before the gate
    """

    accepted: NDArray[np.bool_]
    nis: NDArray[np.float64]


COVARIANCE_FORMS = ("symmetric", "joseph")


@dataclass(frozen=True)
class InnovationCovariance:
    """``C = P H'`` (n, dL) and ``S = H P H' + R`` (dL, dL) of L observations of d rows each."""

    C: NDArray[np.float64]
    S: NDArray[np.float64]
    d: int

    def blocks(self) -> NDArray[np.float64]:
        """(L, d, d) each observation's own (marginal) block of S."""
        L = self.S.shape[0] // self.d
        return self.S.reshape(L, self.d, L, self.d)[np.arange(L), :, np.arange(L), :]

    def take(self, a: NDArray[np.int64]) -> InnovationCovariance:
        """The observations ``a`` (indices) only (self when that is all of them)."""
        if a.size * self.d == self.S.shape[0]:
            return self
        rows = (self.d * a[:, None] + np.arange(self.d)).ravel()
        return InnovationCovariance(take_cols(self.C, rows), take_rows_cols(self.S, rows), self.d)


def innovation_covariance(P: NDArray[np.float64], pred: MeasurementPrediction) -> InnovationCovariance:
    """``C = P H'`` and ``S = H P H' + R``, block-wise: ``H`` touches the shared columns and each
    observation's own columns only, so no dense H is formed.

    Parameters
    ----------
    P : (n, n) joint covariance (symmetric), pred : the measurement prediction of L observations
    """
    n, L, d = P.shape[0], pred.n_obs, pred.rows
    k = pred.shared.stop - pred.shared.start
    Hs = pred.H_shared.reshape(d * L, k)
    # A zero shared Jacobian (the invariant pose error's observations) adds exact zeros: skipped
    shared = pred.H_own is None or bool(np.any(Hs))
    if pred.H_own is not None:
        q = pred.own_cols.shape[1]
        # the own columns' part H_i P[own_i, :] (L, d, n), from P's rows (contiguous; P is symmetric):
        # half the time of gathering its columns, the same numbers
        C_own = np.matmul(pred.H_own, P[pred.own_cols]).reshape(d * L, n).T
    if shared:
        C = P[:, pred.shared] @ Hs.T  # C = P H' (n, dL): shared columns plus each observation's own
        if pred.H_own is not None:
            C += C_own
        S = Hs @ C[pred.shared]  # S = H P H' + R (dL, dL)
    else:
        C = np.ascontiguousarray(C_own)
        S = None
    if pred.H_own is not None:
        S_own = np.matmul(pred.H_own, C[pred.own_cols.ravel()].reshape(L, q, d * L)).reshape(d * L, d * L)
        if S is None:
            S = S_own
        else:
            S += S_own
    np.einsum("ii->i", S)[...] += pred.noise_rows()  # the diagonal, a view: + R
    return InnovationCovariance(C, S, d)


def kalman_update(
    P: NDArray[np.float64], pred: MeasurementPrediction, r: NDArray[np.float64], form: str = "symmetric",
    innovation: InnovationCovariance | None = None,
) -> tuple[NDArray, NDArray] | None:
    """The Kalman update of a joint covariance: the filters' only covariance algebra.

    ``K = C S^-1``, ``dx = K r`` with ``C = P H'``, ``S = H P H' + R`` and one of two covariance
    forms, equal in exact arithmetic:

    - "symmetric": ``P - (L^-1 C')' (L^-1 C')`` with ``S = L L'`` (Cholesky): symmetric by
      construction and about a quarter of the flops of Joseph (no dense n x n products);
    - "joseph": ``(I - K H) P (I - K H)' + K R K'``, which stays positive semi-definite under
      round-off for any gain; the reference form. The symmetric form subtracts, like the short
      form ``(I - K H) P``, and loses positive semi-definiteness (about -1e-10 relative) when
      the covariance spans ~15 orders of magnitude (tests/test_filter_update.py); the filter's
      own runs stay far from that, and Joseph is the choice where they do not.

    Parameters
    ----------
    P : (n, n) joint covariance, exactly symmetric (the symmetric form keeps it so; Joseph averages)
    pred : MeasurementPrediction of L observations (d rows each, noise ``pred.R`` per observation)
    r : (L, d) innovations
    form : "symmetric" or "joseph"
    innovation : ``innovation_covariance(P, pred)`` if already formed (its S is overwritten)

    Returns
    -------
    (dx (n,), P (n, n) new array), or None when the update is numerically impossible
    (indefinite S, non-finite result, an updated block no longer positive definite)
    """
    inn = innovation_covariance(P, pred) if innovation is None else innovation
    n, L, d = P.shape[0], pred.n_obs, pred.rows
    L_S = _cholesky_lower(inn.S)  # S = L L'; S is ours to overwrite
    if L_S is None or not np.isfinite(L_S).all():  # numerically indefinite S: skip the update
        return None
    B = _solve_lower(L_S, inn.C.T)  # B = L^-1 C' (dL, n)
    dx = B.T @ _solve_lower(L_S, r.ravel())  # K r = C S^-1 r

    if form == "symmetric":
        P_new = B.T @ B  # P = P - K S K' = P - (L^-1 C')' (L^-1 C'), subtracted in place (no second n x n array)
        np.subtract(P, P_new, out=P_new)
        # exactly symmetric: P is (every step of the filters builds it so; tests check it) and numpy
        # forms B'B as one triangle, mirrored (syrk), so (P + P') / 2 would change nothing
    elif form == "joseph":
        K = scipy.linalg.solve_triangular(L_S, B, lower=True, trans="T", check_finite=False).T  # K = C S^-1
        KH = np.zeros((n, n))
        k = pred.shared.stop - pred.shared.start
        KH[:, pred.shared] = K @ pred.H_shared.reshape(d * L, k)
        if pred.H_own is not None:
            q = pred.own_cols.shape[1]
            KH[:, pred.own_cols.ravel()] = np.matmul(K.reshape(n, L, d).transpose(1, 0, 2),
                                                     pred.H_own).transpose(1, 0, 2).reshape(n, q * L)
        A = np.negative(KH, out=KH)
        A[np.diag_indices(n)] += 1.0  # A = I - K H, in place
        K_w = K * np.sqrt(pred.noise_rows())  # K R^(1/2): K R K' = K_w K_w' (a symmetric product)
        P_new = (A @ P) @ A.T + K_w @ K_w.T  # P = (I-KH) P (I-KH)' + K R K' (Joseph)
        P_new += P_new.T  # P = (P + P') / 2, in place (numpy buffers the overlapping transpose)
        P_new *= 0.5
    else:
        raise ValueError(f"covariance_form must be one of {COVARIANCE_FORMS}, got {form!r}")

    if not (np.isfinite(dx).all() and np.isfinite(P_new).all()):  # never let NaN/Inf in
        return None
    if not _stays_positive_definite(P_new, pred):  # an indefinite update (round-off, absurd data): refuse it
        return None
    return dx, P_new


# LAPACK's Cholesky and triangular solve called as scipy.linalg.cholesky and solve_triangular
# call them (the same routines and arguments, so the same numbers), without their argument
# handling, which costs more than a solve at the filter's sizes.
def _cholesky_lower(S: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Lower Cholesky factor of S (m, m), overwriting S where LAPACK can; None unless S is
    numerically positive definite."""
    L, info = scipy.linalg.lapack.dpotrf(S, lower=1, overwrite_a=1, clean=1)
    return L if info == 0 else None


def _solve_lower(L: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``L^-1 b`` for a lower triangular L (m, m) and b (m,) or (m, k), a new array."""
    if L.flags.f_contiguous:
        x, info = scipy.linalg.lapack.dtrtrs(L, b, lower=1)
    else:  # the transposed system, as solve_triangular solves a C-ordered L
        x, info = scipy.linalg.lapack.dtrtrs(L.T, b, lower=0, trans=1)
    if info > 0:
        raise np.linalg.LinAlgError(f"singular matrix: resolution failed at diagonal {info - 1}")
    return x


def gated_update(
    P: NDArray[np.float64], pred: MeasurementPrediction, r: NDArray[np.float64], nis_offset: NDArray[np.float64],
    gate: Gate, covariance_form: str = "symmetric", robust: RobustWeights = IDENTITY_WEIGHTS,
    nis_dof: int | None = None,
) -> tuple[NDArray | None, NDArray, UpdateOutcome]:
    """Gate each observation on its NIS, weight the accepted ones, then one batched
    :func:`kalman_update` of them.

    Parameters
    ----------
    P : (n, n), pred : MeasurementPrediction of L observations, r : (L, d) innovations
    nis_offset : (L,) NIS of the rows the measurement model set aside (added to each NIS; the
        NIS then has ``d`` + those rows' degrees of freedom)
    gate : the Gate on the NIS, covariance_form : "symmetric" or "joseph"
    robust : RobustWeights of the accepted observations (identity: their noise as predicted)
    nis_dof : degrees of freedom of the NIS the weights see (default ``d``; the rows set aside add theirs)

    Returns
    -------
    dx : (n,) correction (None when nothing was accepted or the update failed),
    P : (n, n) new array (the input when dx is None), UpdateOutcome
    """
    inn = innovation_covariance(P, pred)
    nis = mahalanobis(r, inn.blocks()) + nis_offset  # e.g. the 4-dof NIS of [uL, vL, uR, vR]: fused + row difference
    accept = gate.accept(nis)
    a = np.flatnonzero(accept)
    if a.size == 0:
        return None, P, UpdateOutcome(accept, nis)
    pred_a, inn_a = pred.take(a), inn.take(a)
    w = robust.weights(nis[a], pred.rows if nis_dof is None else nis_dof)
    if w is not None:  # R_i / w_i: S changes, C does not
        pred_a = pred_a.with_noise(np.broadcast_to(pred_a.R, (a.size, pred.rows)) / np.asarray(w, np.float64)[:, None])
        inn_a = innovation_covariance(P, pred_a)
    step = kalman_update(P, pred_a, r[a], covariance_form, inn_a)
    if step is None:
        return None, P, UpdateOutcome(np.zeros(pred.n_obs, bool), nis)
    return step[0], step[1], UpdateOutcome(accept, nis)


def _stays_positive_definite(P: NDArray[np.float64], pred: MeasurementPrediction) -> bool:
    """Cheap necessary checks on an updated covariance: a positive diagonal, and positive
    definite shared block and own blocks of the observations just used."""
    if not (np.diagonal(P) > 0).all():
        return False
    try:
        np.linalg.cholesky(P[pred.shared, pred.shared])
        if pred.own_cols is not None:
            cols = pred.own_cols
            np.linalg.cholesky(P[cols[:, :, None], cols[:, None, :]])  # (L, q, q)
    except np.linalg.LinAlgError:
        return False
    return True


def _solve_blocks(S: NDArray, B: NDArray) -> NDArray:
    """``S^-1 B`` for a stack of blocks, NaN for the blocks whose S is singular (rejected later)."""
    try:
        return np.linalg.solve(S, B)
    except np.linalg.LinAlgError:
        out = np.full(B.shape, np.nan)
        for i in range(S.shape[0]):
            try:
                out[i] = np.linalg.solve(S[i], B[i])
            except np.linalg.LinAlgError:
                pass
        return out


def landmark_update(
    camera: StereoCamera,
    mu: NDArray[np.float64],
    m_world: NDArray[np.float64],
    Sigma: NDArray[np.float64],
    z: NDArray[np.float64],
    pixel_variance: NDArray[np.float64],
    gate: Gate | float,
    jacobians: ObservationJacobians | None = None,
) -> tuple[NDArray, NDArray, UpdateOutcome]:
    """Independent EKF updates of L landmarks seen from a known pose (mapping), batched.

    Parameters
    ----------
    mu : (4, 4) pose (held fixed)
    m_world : (L, 3) landmark means, Sigma : (L, 3, 3) their covariances
    z : (L, 4) observations, pixel_variance : (4,), gate : the Gate (a float: a chi-square gate's bound)
    jacobians : the stereo measurement function (default :func:`visslam.core.stereo.observation_jacobians`)

    Returns
    -------
    m_world : (L, 3), Sigma : (L, 3, 3) new arrays (unchanged where rejected), UpdateOutcome
    """
    z_hat, _, H = (observation_jacobians if jacobians is None else jacobians)(camera, mu, m_world)
    r = z - z_hat
    HS = H @ Sigma  # (L, 4, 3)
    S = HS @ np.swapaxes(H, 1, 2) + np.diag(pixel_variance)  # S = H Sigma H' + V
    gate = ChiSquareGate(gate) if not isinstance(gate, Gate) else gate
    nis = mahalanobis(r, S)
    accept = gate.accept(nis)
    K = np.swapaxes(_solve_blocks(S, HS), 1, 2)  # K = Sigma H' S^-1 (L, 3, 4); NaN where S is singular
    A = np.eye(3) - K @ H
    Sigma_new = A @ Sigma @ np.swapaxes(A, 1, 2) + (K * pixel_variance) @ np.swapaxes(K, 1, 2)  # Joseph form
    Sigma_new = 0.5 * (Sigma_new + np.swapaxes(Sigma_new, 1, 2))
    m_new = m_world + np.einsum("lij,lj->li", K, r)
    ok = accept & np.all(np.isfinite(m_new), axis=1) & np.all(np.isfinite(Sigma_new), axis=(1, 2))
    m_out = np.where(ok[:, None], m_new, m_world)
    Sigma_out = np.where(ok[:, None, None], Sigma_new, Sigma)
    return m_out, Sigma_out, UpdateOutcome(ok, nis)
