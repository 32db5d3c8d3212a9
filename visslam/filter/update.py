"""Stereo EKF updates: batched innovations, per-landmark chi-square gate, covariance forms.

Two updates share the gate: the joint update of pose + active landmarks (SLAM; every filter
variant calls :func:`gated_joint_update` with its own Jacobians) and the independent 3x3
landmark updates with the pose held fixed (mapping). Mapping uses the Joseph form
``P = (I - K H) P (I - K H)' + K V K'`` because it stays symmetric positive semi-definite under
round-off and for any gain, which the short form ``(I - K H) P`` does not; the joint update
offers it as an option beside the cheaper symmetric Cholesky form.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from visslam.core import se3
from visslam.core.stereo import StereoCamera, camera_points, observation_jacobians
from visslam.filter.layout import POSE, POSE_DIM, Layout


def usable(z: NDArray[np.float64], min_disparity_px: float) -> NDArray[np.bool_]:
    """(L,) observations that are finite with disparity ``uL - uR > min_disparity_px``."""
    return np.all(np.isfinite(z), axis=1) & (z[:, 0] - z[:, 2] > min_disparity_px)


def in_front(camera: StereoCamera, mu: NDArray, m_world: NDArray, min_depth_m: float) -> NDArray[np.bool_]:
    """(L,) landmarks whose predicted depth in the left camera exceeds ``min_depth_m``."""
    q = camera_points(camera, mu, m_world)
    return np.isfinite(q[:, 2]) & (q[:, 2] > min_depth_m)


def gate(r: NDArray[np.float64], S_blocks: NDArray[np.float64], threshold: float) -> tuple[NDArray, NDArray]:
    """Per-landmark Mahalanobis gate.

    Parameters
    ----------
    r : (L, 4) innovations
    S_blocks : (L, 4, 4) each landmark's innovation covariance (marginal block)
    threshold : NIS bound (chi-square 4 dof quantile)

    Returns
    -------
    nis : (L,) ``r' S^-1 r`` (inf where not computable)
    accept : (L,) bool
    """
    nis = np.full(r.shape[0], np.inf)
    if r.shape[0]:
        try:
            sol = np.linalg.solve(S_blocks, r[..., None])[..., 0]
            nis = np.einsum("li,li->l", r, sol)
        except np.linalg.LinAlgError:  # a singular block: gate each block on its own
            for i in range(r.shape[0]):
                try:
                    nis[i] = r[i] @ np.linalg.solve(S_blocks[i], r[i])
                except np.linalg.LinAlgError:
                    pass
    nis = np.where(np.isfinite(nis) & (nis >= 0), nis, np.inf)
    return nis, nis <= threshold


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
    z : (L, 4) observations, pixel_variance : (4,) diagonal of V

    Returns
    -------
    z3 : (L, 3) ``[uL, v, uR]``, var3 : (3,) their variances, nis_row : (L,) the
    row-difference part of the NIS
    """
    w_l, w_r = 1.0 / pixel_variance[1], 1.0 / pixel_variance[3]
    v = (w_l * z[:, 1] + w_r * z[:, 3]) / (w_l + w_r)
    z3 = np.column_stack([z[:, 0], v, z[:, 2]])
    var3 = np.array([pixel_variance[0], 1.0 / (w_l + w_r), pixel_variance[2]])
    nis_row = (z[:, 1] - z[:, 3]) ** 2 / (pixel_variance[1] + pixel_variance[3])
    return z3, var3, nis_row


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


def fused_innovation(
    z: NDArray[np.float64], z_hat: NDArray[np.float64], H_pose: NDArray[np.float64], H_lm: NDArray[np.float64],
    pixel_variance: NDArray[np.float64],
) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray]:
    """Innovations and Jacobians of ``[uL, v, uR]`` after fusing the rows (see :func:`fuse_rows`).

    Parameters
    ----------
    z, z_hat : (L, 4) observed and predicted ``[uL, vL, uR, vR]``
    H_pose : (L, 4, 6), H_lm : (L, 4, 3) Jacobians of z_hat; rows vL and vR are identical
    pixel_variance : (4,)

    Returns
    -------
    r : (L, 3), H_pose : (L, 3, 6), H_lm : (L, 3, 3), var3 : (3,), nis_row : (L,)
    """
    z3, var3, nis_row = fuse_rows(z, pixel_variance)
    return z3 - z_hat[:, :3], H_pose[:, :3], H_lm[:, :3], var3, nis_row


def gated_joint_update(
    P: NDArray[np.float64],
    r: NDArray[np.float64],
    H_pose: NDArray[np.float64],
    H_lm: NDArray[np.float64],
    slots: NDArray[np.int64],
    var3: NDArray[np.float64],
    nis_row: NDArray[np.float64],
    gate_threshold: float,
    covariance_form: str = "symmetric",
    layout: Layout | None = None,
) -> tuple[NDArray | None, NDArray, UpdateOutcome]:
    """The gated, batched Kalman update of a joint state ``[pose (6); landmarks (3A)]``.

    ``H`` is block sparse (each 3-row block touches the pose and one landmark), so ``C = P H'``
    and ``S = H P H' + V`` are formed block-wise. Each landmark is gated on its 4-dof NIS (the
    fused 3-row part plus ``nis_row``); the accepted ones form one update.

    Two covariance forms, equal in exact arithmetic:

    - "symmetric": ``P - (L^-1 C')' (L^-1 C')`` with ``S = L L'`` (Cholesky): symmetric by
      construction and about a quarter of the flops of Joseph (no dense n x n products);
    - "joseph": ``(I - K H) P (I - K H)' + K V K'``, which stays positive semi-definite under
      round-off for any gain; the reference form. The symmetric form subtracts, like the short
      form ``(I - K H) P``, and loses positive semi-definiteness (about -1e-10 relative) when
      the covariance spans ~15 orders of magnitude (tests/test_filter_update.py); the filter's
      own runs stay far from that, and Joseph is the choice where they do not.

    Parameters
    ----------
    P : (n, n) joint covariance, laid out as ``layout``
    r : (L, 3) innovations, H_pose : (L, 3, 6), H_lm : (L, 3, 3)
    slots : (L,) distinct landmark positions in the state
    var3 : (3,) variances of the rows, nis_row : (L,) the row-difference NIS part
    gate_threshold : 4-dof NIS bound
    covariance_form : "symmetric" or "joseph"
    layout : the state's blocks (default: the pose and landmarks that fill ``P``)

    Returns
    -------
    dx : (n,) correction ``K r`` (None when nothing was accepted or the update failed),
    P : (n, n) new array (the input when dx is None), UpdateOutcome
    """
    n, L = P.shape[0], slots.shape[0]
    layout = Layout.filling(n) if layout is None else layout
    cols = layout.landmark_columns(slots)  # (L, 3) state columns of each landmark
    d, p = 3, POSE_DIM  # rows per observation, pose columns

    # C = P H' (n, 3L), block-wise: pose columns plus each landmark's own 3 columns
    C = P[:, POSE] @ H_pose.reshape(d * L, p).T
    C += np.matmul(np.swapaxes(P[:, cols], 0, 1), np.swapaxes(H_lm, 1, 2)).transpose(1, 0, 2).reshape(n, d * L)
    # S = H P H' + V (3L, 3L)
    S = H_pose.reshape(d * L, p) @ C[POSE]
    S += np.matmul(H_lm, C[cols.ravel()].reshape(L, 3, d * L)).reshape(d * L, d * L)
    S[np.diag_indices(d * L)] += np.tile(var3, L)

    blocks = S.reshape(L, d, L, d)[np.arange(L), :, np.arange(L), :]  # (L, 3, 3)
    nis3, _ = gate(r, blocks, np.inf)
    nis = nis3 + nis_row  # the 4-dof NIS of [uL, vL, uR, vR]: fused part + row-difference part
    accept = np.isfinite(nis) & (nis <= gate_threshold)
    a = np.flatnonzero(accept)
    if a.size == 0:
        return None, P, UpdateOutcome(accept, nis)
    if a.size == L:  # the usual case: no copies
        S_a, C_a = S, C
    else:
        rows = (d * a[:, None] + np.arange(d)).ravel()
        S_a, C_a = S[np.ix_(rows, rows)], C[:, rows]
    rejected = UpdateOutcome(np.zeros(L, bool), nis)
    try:  # S = L L'; S_a is ours to overwrite
        L_S = scipy.linalg.cholesky(S_a, lower=True, overwrite_a=True, check_finite=False)
    except (np.linalg.LinAlgError, ValueError):  # numerically indefinite S: skip the update
        return None, P, rejected
    if not np.all(np.isfinite(L_S)):
        return None, P, rejected
    B = scipy.linalg.solve_triangular(L_S, C_a.T, lower=True, check_finite=False)  # B = L^-1 C' (3La, n)
    dx = B.T @ scipy.linalg.solve_triangular(L_S, r[a].ravel(), lower=True, check_finite=False)  # K r = C S^-1 r

    if covariance_form == "symmetric":
        P_new = P - B.T @ B  # P = P - K S K' = P - (L^-1 C')' (L^-1 C')
    elif covariance_form == "joseph":
        La = a.size
        K = scipy.linalg.solve_triangular(L_S, B, lower=True, trans="T", check_finite=False).T  # K = C S^-1
        KH = np.zeros((n, n))
        KH[:, POSE] = K @ H_pose[a].reshape(d * La, p)
        KH[:, cols[a].ravel()] = np.matmul(K.reshape(n, La, d).transpose(1, 0, 2), H_lm[a]).transpose(1, 0, 2).reshape(n, 3 * La)
        A = np.negative(KH, out=KH)
        A[np.diag_indices(n)] += 1.0  # A = I - K H, in place
        K_w = K * np.sqrt(np.tile(var3, La))  # K V^(1/2): K V K' = K_w K_w' (a symmetric product)
        P_new = (A @ P) @ A.T + K_w @ K_w.T  # P = (I-KH) P (I-KH)' + K V K' (Joseph)
    else:
        raise ValueError(f"covariance_form must be one of {COVARIANCE_FORMS}, got {covariance_form!r}")
    P_new = 0.5 * (P_new + P_new.T)

    if not (np.all(np.isfinite(dx)) and np.all(np.isfinite(P_new))):  # never let NaN/Inf in
        return None, P, rejected
    if not _stays_positive_definite(P_new, cols[a]):  # an indefinite update (round-off, absurd data): refuse it
        return None, P, rejected
    return dx, P_new, UpdateOutcome(accept, nis)


def _stays_positive_definite(P: NDArray[np.float64], cols: NDArray[np.int64]) -> bool:
    """Cheap necessary checks on an updated covariance: a positive diagonal, and positive
    definite pose block and blocks of the landmarks just updated (cols (La, 3))."""
    if not np.all(np.diagonal(P) > 0):
        return False
    blocks = P[cols[:, :, None], cols[:, None, :]]  # (La, 3, 3)
    try:
        np.linalg.cholesky(P[POSE, POSE])
        np.linalg.cholesky(blocks)
    except np.linalg.LinAlgError:
        return False
    return True


def joint_update(
    camera: StereoCamera,
    mu: NDArray[np.float64],
    m_world: NDArray[np.float64],
    P: NDArray[np.float64],
    slots: NDArray[np.int64],
    z: NDArray[np.float64],
    pixel_variance: NDArray[np.float64],
    gate_threshold: float,
    covariance_form: str = "symmetric",
) -> tuple[NDArray, NDArray, NDArray, UpdateOutcome]:
    """One batched update of the standard EKF's joint state ``[pose; landmarks]`` with L observations.

    Jacobians at the current means, right-perturbation pose error; the vL and vR rows are
    fused first (exact, see :func:`fuse_rows`); see :func:`gated_joint_update`.

    Parameters
    ----------
    camera : StereoCamera
    mu : (4, 4) pose mean
    m_world : (A, 3) active landmark means
    P : (n, n) joint covariance ``[pose; landmarks]``
    slots : (L,) distinct indices into the active landmarks, one per observation
    z : (L, 4) observations
    pixel_variance : (4,) diagonal of V
    gate_threshold : NIS bound of the per-landmark gate
    covariance_form : "symmetric" (default) or "joseph"

    Returns
    -------
    mu : (4, 4), m_world : (A, 3), P : (n, n) new arrays, and an UpdateOutcome
    """
    z_hat, H4_pose, H4_lm = observation_jacobians(camera, mu, m_world[slots])
    r, H_pose, H_lm, var3, nis_row = fused_innovation(z, z_hat, H4_pose, H4_lm, pixel_variance)
    layout = Layout(m_world.shape[0])
    dx, P_new, out = gated_joint_update(P, r, H_pose, H_lm, slots, var3, nis_row, gate_threshold, covariance_form,
                                        layout)
    if dx is None:
        return mu, m_world, P, out
    mu_new = mu @ se3.exp(dx[POSE])  # mu = mu exp((K r)^)
    m_new = m_world + dx[layout.landmarks.slice].reshape(-1, 3)  # landmarks are additive
    return mu_new, m_new, P_new, out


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
    gate_threshold: float,
) -> tuple[NDArray, NDArray, UpdateOutcome]:
    """Independent EKF updates of L landmarks seen from a known pose (mapping), batched.

    Parameters
    ----------
    mu : (4, 4) pose (held fixed)
    m_world : (L, 3) landmark means, Sigma : (L, 3, 3) their covariances
    z : (L, 4) observations, pixel_variance : (4,), gate_threshold : NIS bound

    Returns
    -------
    m_world : (L, 3), Sigma : (L, 3, 3) new arrays (unchanged where rejected), UpdateOutcome
    """
    z_hat, _, H = observation_jacobians(camera, mu, m_world)
    r = z - z_hat
    HS = H @ Sigma  # (L, 4, 3)
    S = HS @ np.swapaxes(H, 1, 2) + np.diag(pixel_variance)  # S = H Sigma H' + V
    nis, accept = gate(r, S, gate_threshold)
    K = np.swapaxes(_solve_blocks(S, HS), 1, 2)  # K = Sigma H' S^-1 (L, 3, 4); NaN where S is singular
    A = np.eye(3) - K @ H
    Sigma_new = A @ Sigma @ np.swapaxes(A, 1, 2) + (K * pixel_variance) @ np.swapaxes(K, 1, 2)  # Joseph form
    Sigma_new = 0.5 * (Sigma_new + np.swapaxes(Sigma_new, 1, 2))
    m_new = m_world + np.einsum("lij,lj->li", K, r)
    ok = accept & np.all(np.isfinite(m_new), axis=1) & np.all(np.isfinite(Sigma_new), axis=(1, 2))
    m_out = np.where(ok[:, None], m_new, m_world)
    Sigma_out = np.where(ok[:, None, None], Sigma_new, Sigma)
    return m_out, Sigma_out, UpdateOutcome(ok, nis)
