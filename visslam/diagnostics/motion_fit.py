"""The IMU's translation between frames against the camera's: lever arm, velocity scale, timing.

Between frames k and k+1 the IMU moves by ``exp(tau u^)`` (the course's motion model) and the
camera by ``cam_k T cam_k+1 = [R_c, t_c]`` (stereo vision, :mod:`.twoframe`). With
``imu_T_cam = [R, p]`` the IMU's motion is ``[R, p] [R_c, t_c] [R, p]^-1``, whose translation is

    dt_imu = R t_c + (I - dR) p,   dR = R R_c R' (= exp(tau w)).

The file's velocities may read ``s`` times the truth and, measured on both real files, their
direction may belong to a body frame ``delta`` seconds off the gyro's, ``v_file = exp(-delta w^) v``.
To first order in the small quantities, with the file's translation ``dt_file``:

    y_k = dt_file - R t_c = (I - dR_k) p + (s - 1) R t_c + delta c_k + noise,   c_k = -(w_k x dt_file),

linear in ``theta = [p; s - 1; delta]``. The lever arm shows only while turning (``(I - dR) p ~
tau p x w``): yaw gives its horizontal part; its vertical part needs pitch and roll rates, which
a car hardly has. ``delta`` and the forward lever arm are told apart only by changes of speed
(``delta c ~ -delta tau w_z v_x`` against ``-tau w_z p_x``), so ``delta`` is fitted only when the
speed varies enough (their correlation below :data:`MAX_TIMING_CORRELATION`), else held at 0.

Regressors from the gyro, not from vision: a vision rotation's error is coupled to its
translation's (yaw against lateral motion, about the scene depth), which would bias ``p`` by
metres when the true rotation is small. The gyro's errors are independent, but attenuate
``p`` by ``var(noise) / var(rate)``; corrected least squares removes it (the expected
``dG' W dG`` of the gyro noise, with the gyro's white-noise sigma measured from the data) and
directions where more than half the information is gyro noise are reported unobservable. The
scale's regressor is vision's translation, whose noise is also in ``y``: uncorrected, it would
pull ``s`` down by ``tr(W S_e) / (b' W b)``, 0.2 % on ``loop_small``; the same correction
removes it, with vision's error covariance as the residuals measure it.

Weights: per pair ``Q_k = tau^2 Sv + phi^2 R S_tc R'`` with ``Sv`` the velocity white noise
measured from the data and ``phi`` the factor that makes the median chi-square (3 dof) right.
Robust: Huber, then a hard cut at the 99.9 % quantile. The covariance is, in every direction, the
larger of the model's and a sandwich over blocks of consecutive pairs, so serially correlated or
misweighted errors widen it honestly while a short file's few blocks cannot shrink it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import eigh
from scipy.ndimage import uniform_filter1d

from visslam.core import se3, so3
from visslam.diagnostics.twoframe import PairMotions
from visslam.io.dataset import Dataset

CHI2_3_MEDIAN = 2.365973884375338
CHI2_3_CUT = 16.26623619623813  # 99.9 %
HUBER_K = 3.0
MIN_PAIRS = 30
MIN_SIGNAL_SHARE = 0.5  # a direction of p is observable when at least half its information is signal
MAX_TIMING_CORRELATION = 0.97  # fit delta only when its correlation with p stays below this
BLOCK_PAIRS = 20  # consecutive pairs per block of the sandwich covariance
SMOOTH_PAIRS = 11  # pairs over which vision's covariance is averaged for the weights
# Floors of the noise levels behind the weights, far below any real sensor: noiseless data would
# otherwise give weights of 1e25 and singular systems
FLOOR_SIGMA_V = 1e-4  # m/s
FLOOR_SIGMA_W = 1e-5  # rad/s
FLOOR_VISION_M = 1e-4  # m, per axis of a pair's translation


@dataclass(frozen=True)
class MotionFit:
    """Lever arm, velocity scale and timing fitted from IMU and vision translations.

    Attributes
    ----------
    imu_p_cam : (3,) fitted camera position in the IMU frame (m); in unobservable directions the
        value is meaningless (see ``observable``)
    cov_p : (3, 3) its covariance restricted to the observable directions (0 elsewhere)
    observable : (3, r) orthonormal basis of the observable directions of ``imu_p_cam``
    scale : s in ``v_file = s v_true``; scale_sd its standard deviation
    delta_s : timing of the velocity's direction (s); NaN when not fitted; delta_sd its std
    timing_correlation : largest |correlation| of delta with the lever arm (identifiability)
    n_pairs, n_used : frame pairs in the fit, and inside the final cut
    yaw_rate_std : std of the gyro z rate over the pairs (rad/s): how much turning there was
    """

    imu_p_cam: NDArray[np.float64]
    cov_p: NDArray[np.float64]
    observable: NDArray[np.float64]
    scale: float
    scale_sd: float
    delta_s: float
    delta_sd: float
    timing_correlation: float
    n_pairs: int
    n_used: int
    yaw_rate_std: float

    def mahalanobis2(self, imu_p_cam: NDArray[np.float64]) -> tuple[float, int]:
        """Squared distance of a lever arm from the fit in the observable directions, and their number."""
        d = self.observable.T @ (np.asarray(imu_p_cam, float) - self.imu_p_cam)
        C = self.observable.T @ self.cov_p @ self.observable
        r = self.observable.shape[1]
        return (float(d @ np.linalg.solve(C, d)) if r else 0.0), r


def pair_arrays(dataset: Dataset, motions: PairMotions, imu_R_cam: NDArray) -> dict[str, NDArray]:
    """The regression's per-pair quantities (IMU frame): y (F, 3), A (F, 3, 3), b (F, 3), c (F, 3)."""
    k = motions.frame
    tau = dataset.tau_s[k]
    u = dataset.twists_imu[k]
    dt_file = se3.exp(tau[:, None] * u)[:, :3, 3]
    b = motions.cam_t_cam @ imu_R_cam.T
    S_tc = np.einsum("ij,fjk,lk->fil", imu_R_cam, motions.cov_theta_t[:, 3:, 3:], imu_R_cam)
    # A pair's own covariance is computed at its own estimate and correlates with its error (a
    # translation that came out short looks more precise), which biases a weighted scale by
    # ~0.2 %; the mean over neighbouring pairs keeps the local geometry's precision without it.
    S_tc = uniform_filter1d(S_tc, size=SMOOTH_PAIRS, axis=0, mode="nearest") + FLOOR_VISION_M**2 * np.eye(3)
    return dict(tau=tau, w=u[:, 3:], v=u[:, :3], y=dt_file - b, A=np.eye(3) - so3.exp(tau[:, None] * u[:, 3:]), b=b,
                c=-np.cross(u[:, 3:], dt_file), S_tc=S_tc)


def _noise_maps(q: dict[str, NDArray], timing: bool) -> NDArray:
    """(F, n_cols + 1, 3, 3): how the gyro's noise n enters each regressor column (``dG_j = L_j n``)
    and, last, the observation y (the J(tau w) of ``dt_file``), to first order."""
    tau = q["tau"]
    F = tau.shape[0]
    cols = [tau[:, None, None] * so3.hat(np.eye(3)[j])[None] for j in range(3)]  # d(I - exp(tau w)) e_j
    cols.append(np.zeros((F, 3, 3)))  # the scale column (vision) has no gyro noise
    if timing:
        dt = q["y"] + q["b"]
        cols.append(so3.hat(dt))  # c = -(w x dt) = hat(dt) w
    cols.append(-0.5 * tau[:, None, None] ** 2 * so3.hat(q["v"]))  # dt_file ~ tau v + tau^2/2 w x v
    return np.stack(cols, axis=1)


def _solve(G: NDArray, y: NDArray, W: NDArray, w: NDArray, L: NDArray, Sw: NDArray, Se: NDArray, j_scale: int
           ) -> tuple[NDArray, NDArray, NDArray]:
    """Corrected weighted least squares: theta, corrected and raw information.

    Two noises sit in regressors: the gyro's (``dG = L n``, covariance ``Sw``) and vision's in the
    scale column, which is ``R t_c`` itself while ``y`` holds ``-R t_c`` (covariance ``Se``).
    Their expected products are removed from the normal equations (corrected least squares)."""
    WG = W @ G
    H_raw = np.einsum("f,fki,fkj->ij", w, G, WG)
    g = np.einsum("f,fki,fk->i", w, WG, y)
    # E[dG_i' W dG_j] = tr(L_i' W L_j Sw)
    LWL = np.einsum("f,faki,fkl,fblj,ij->ab", w, L, W, L, Sw)
    n = G.shape[2]
    H = H_raw - LWL[:n, :n]
    g = g - LWL[:n, n]
    # vision: E[e' W e] = tr(W Se) on the scale's diagonal, E[e' W (-e)] in its score
    trWSe = float(np.einsum("f,fij,fji->", w, W, Se))
    H[j_scale, j_scale] -= trWSe
    g[j_scale] += trWSe
    # a direction with no information at all (noiseless data without pitch and roll) must not make
    # the system singular: a ridge far below any real information, whose direction is then unobservable
    ridge = 1e-10 * max(float(np.max(np.diag(H_raw))), 1e-300) * np.eye(n)
    return np.linalg.solve(H + ridge, g), H + ridge, H_raw


def _observable(H: NDArray, H_raw: NDArray, r: int) -> NDArray | None:
    """(r, k) orthonormal directions of the first r parameters (the lever arm) that the data see:
    some information at all, at least :data:`MIN_SIGNAL_SHARE` of it signal rather than gyro
    noise (corrected information ``H`` over raw ``H_raw``, each with the others eliminated)."""
    def info(A: NDArray) -> NDArray:
        S = A[:r, :r] - A[:r, r:] @ np.linalg.solve(A[r:, r:], A[r:, :r])
        return 0.5 * (S + S.T)

    try:
        raw, corrected = info(H_raw), info(H)
        lam, V = np.linalg.eigh(raw)
        V = V[:, lam > 1e-9 * max(float(lam.max()), 1e-300)]  # directions with information at all
        if V.shape[1] == 0:
            return np.zeros((r, 0))
        share, U = eigh(V.T @ corrected @ V, V.T @ raw @ V)
    except np.linalg.LinAlgError:
        return None
    return V @ U[:, share >= MIN_SIGNAL_SHARE]


def _larger(model: NDArray, sandwich: NDArray) -> NDArray:
    """The larger of two covariances in every direction: the model's (right when the weights are)
    and the block sandwich (right when errors are correlated or misweighted, but noisy and too
    small with few blocks)."""
    model = 0.5 * (model + model.T)
    vals, vecs = np.linalg.eigh(model)
    if np.any(vals <= 0):  # corrected information not positive: keep the sandwich
        return sandwich
    half = vecs * np.sqrt(vals)
    inv_half = vecs / np.sqrt(vals)
    m_vals, m_vecs = np.linalg.eigh(inv_half.T @ sandwich @ inv_half)
    grown = (m_vecs * np.maximum(m_vals, 1.0)) @ m_vecs.T
    return half @ grown @ half.T


def _chi2(r: NDArray, Q: NDArray) -> NDArray:
    return np.einsum("fi,fi->f", r, np.linalg.solve(Q, r[..., None])[..., 0])


def _weights_scale(r: NDArray, tau2Sv: NDArray, S_tc: NDArray) -> tuple[NDArray, NDArray, float]:
    """Per-pair covariance with ``phi`` (vision's factor) set so that the median chi-square is right;
    the chi-squares; and ``phi``."""
    lo, hi = 0.0, 1e3
    if np.median(_chi2(r, tau2Sv + 1e-18 * np.eye(3))) <= CHI2_3_MEDIAN:
        hi = 0.0  # the velocity noise alone explains the residuals
    for _ in range(60):
        if hi - lo < 1e-4 * max(hi, 1.0):
            break
        mid = 0.5 * (lo + hi)
        if np.median(_chi2(r, tau2Sv + mid**2 * S_tc)) > CHI2_3_MEDIAN:
            lo = mid
        else:
            hi = mid
    Q = tau2Sv + hi**2 * S_tc + 1e-18 * np.eye(3)
    chi2 = _chi2(r, Q)
    kappa2 = max(float(np.median(chi2) / CHI2_3_MEDIAN), 1.0)  # when even phi = 0 leaves them too large
    return Q * kappa2, chi2 / kappa2, hi


def fit(dataset: Dataset, motions: PairMotions, imu_R_cam: NDArray, sigma_v: NDArray, sigma_w: NDArray,
        imu_p_ref: NDArray | None = None, iterations: int = 6) -> MotionFit | None:
    """Fit lever arm, velocity scale and (when identifiable) timing; None with too few pairs.

    A first fit finds the observable directions of the lever arm (and whether the timing is
    identifiable); the reported fit holds the unobservable directions at ``imu_p_ref``, so an
    unobservable component's noise cannot leak into the others.

    Parameters
    ----------
    dataset : Dataset
    motions : PairMotions of gap 1 (camera motion from vision)
    imu_R_cam : (3, 3) the extrinsic rotation (right, or corrected first)
    sigma_v, sigma_w : (3,) white-noise std of the velocities (m/s) and the gyro (rad/s), measured
    imu_p_ref : (3,) lever arm to hold unobservable directions at (default: zero)
    iterations : robust reweighting rounds

    Returns
    -------
    MotionFit or None
    """
    ref = np.zeros(3) if imu_p_ref is None else np.asarray(imu_p_ref, float)
    return fit_candidates(dataset, motions, imu_R_cam, sigma_v, sigma_w, [ref], iterations)[0]


def fit_candidates(dataset: Dataset, motions: PairMotions, imu_R_cam: NDArray, sigma_v: NDArray,
                   sigma_w: NDArray, imu_p_refs: list[NDArray], iterations: int = 6) -> list[MotionFit | None]:
    """:func:`fit` once per candidate lever arm, each holding the unobservable directions at its
    own value (so a candidate is tested against a fit that agrees with it where the data are
    blind); the first, free fit is shared."""
    if motions.gap != 1:
        raise ValueError("the motion fit needs consecutive frame pairs (gap 1)")
    if len(motions) < MIN_PAIRS:
        return [None] * len(imu_p_refs)
    q = pair_arrays(dataset, motions, imu_R_cam)
    p0 = np.asarray(imu_p_refs[0], float)
    free = np.eye(3)
    first = _fit(q, motions.frame, sigma_v, sigma_w, iterations, True, free, p0)
    timing = first is not None and first.timing_correlation < MAX_TIMING_CORRELATION
    if not timing:
        first = _fit(q, motions.frame, sigma_v, sigma_w, iterations, False, free, p0)
    if first is None or first.observable.shape[1] == 3:
        return [first] * len(imu_p_refs)
    return [_fit(q, motions.frame, sigma_v, sigma_w, iterations, timing, first.observable, np.asarray(p, float))
            for p in imu_p_refs]


def _fit(q: dict[str, NDArray], frame: NDArray, sigma_v: NDArray, sigma_w: NDArray, iterations: int,
         timing: bool, basis: NDArray, p_ref: NDArray) -> MotionFit | None:
    """One robust fit with ``p = basis beta + (I - basis basis') p_ref``."""
    r_dim = basis.shape[1]
    p_fixed = p_ref - basis @ (basis.T @ p_ref)
    cols = [q["A"] @ basis, q["b"][:, :, None]] + ([q["c"][:, :, None]] if timing else [])
    G = np.concatenate(cols, axis=2)
    y = q["y"] - q["A"] @ p_fixed
    L_all = _noise_maps(q, timing)  # p columns (3), scale, [timing], y
    L_p = np.einsum("faij,ab->fbij", L_all[:, :3], basis)
    L_y = L_all[:, -1] - np.einsum("faij,a->fij", L_all[:, :3], p_fixed)
    L = np.concatenate([L_p, L_all[:, 3:-1], L_y[:, None]], axis=1)
    Sw = np.diag(np.maximum(np.asarray(sigma_w, float), FLOOR_SIGMA_W) ** 2)
    tau2Sv = q["tau"][:, None, None] ** 2 * np.diag(np.maximum(np.asarray(sigma_v, float), FLOOR_SIGMA_V) ** 2)
    w = np.ones(y.shape[0])
    W = np.linalg.inv(tau2Sv + q["S_tc"] + 1e-18 * np.eye(3))
    Se = q["S_tc"]
    try:
        for it in range(iterations):
            theta, H, H_raw = _solve(G, y, W, w, L, Sw, Se, r_dim)
            r = y - np.einsum("fki,i->fk", G, theta)
            Q, chi2, phi = _weights_scale(r, tau2Sv, q["S_tc"])
            Se = phi**2 * q["S_tc"]  # vision's error covariance as the residuals measure it
            W = np.linalg.inv(Q)
            x = np.sqrt(chi2)
            w = np.where(x <= HUBER_K, 1.0, HUBER_K / np.maximum(x, 1e-300)) if it < iterations // 2 \
                else (chi2 <= CHI2_3_CUT).astype(float)
        theta, H, H_raw = _solve(G, y, W, w, L, Sw, Se, r_dim)
        Hinv = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return None
    r = y - np.einsum("fki,i->fk", G, theta)
    score = w[:, None] * np.einsum("fki,fkl,fl->fi", G, W, r)
    _, block = np.unique(frame // BLOCK_PAIRS, return_inverse=True)
    gb = np.zeros((block.max() + 1, G.shape[2]))
    np.add.at(gb, block, score)
    cov = _larger(Hinv, Hinv @ (gb.T @ gb) @ Hinv)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    # observable directions of beta: the share of each direction's information that is signal
    vec = _observable(H, H_raw, r_dim)
    if vec is None:
        return None
    keep = basis @ vec
    keep = np.linalg.qr(keep)[0] if keep.shape[1] else np.zeros((3, 0))
    corr = 0.0
    if timing:
        j = G.shape[2] - 1
        den = np.sqrt(np.abs(np.diag(Hinv)[:r_dim] * Hinv[j, j]))  # corrected H may be indefinite: then 1
        corr = float(np.max(np.where(den > 0, np.abs(Hinv[j, :r_dim]) / np.where(den > 0, den, 1.0), 1.0)))
    return MotionFit(imu_p_cam=basis @ theta[:r_dim] + p_fixed, cov_p=basis @ cov[:r_dim, :r_dim] @ basis.T,
                     observable=keep, scale=float(1.0 + theta[r_dim]), scale_sd=float(sd[r_dim]),
                     delta_s=float(theta[-1]) if timing else float("nan"),
                     delta_sd=float(sd[-1]) if timing else float("nan"), timing_correlation=corr,
                     n_pairs=int(y.shape[0]), n_used=int(np.count_nonzero(w)),
                     yaw_rate_std=float(np.std(q["w"][:, 2])))
