"""Consistency statistics: NEES, NIS, ANEES with chi-square intervals and a verdict.

Errors are taken in the filter's own convention: the pose error is the right perturbation
``xi = log(mu^-1 T_true)`` (twist order ``[v; w]``), the landmark error ``m_true - m_est``.
For a consistent filter ``xi ~ N(0, P)`` so ``NEES = xi' P^-1 xi ~ chi2(n)`` and the average
over ``N`` independent runs satisfies ``N * ANEES ~ chi2(N n)``, giving the two-sided interval
``[chi2.ppf(a/2, N n) / N, chi2.ppf(1 - a/2, N n) / N]``. Above it the filter claims more
certainty than it has (optimistic), below it less (pessimistic).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2, norm

from visslam.core import se3
from visslam.errors import ConfigError

Verdict = Literal["consistent", "optimistic", "pessimistic", "n/a"]

# Error blocks of the 6-dof right-perturbation twist [v; w]: "position" is its v part, which
# is the position error expressed in the estimated body frame (to first order).
POSE_BLOCKS: dict[str, slice] = {"pose": slice(0, 6), "position": slice(0, 3), "rotation": slice(3, 6)}


def pose_error(est_world_T_imu: NDArray, gt_world_T_imu: NDArray) -> NDArray[np.float64]:
    """Right-perturbation pose error ``xi = log(mu^-1 T_true)``.

    Parameters
    ----------
    est_world_T_imu, gt_world_T_imu : (N, 4, 4)

    Returns
    -------
    (N, 6) twists ``[v; w]``
    """
    return se3.log(se3.inverse(np.asarray(est_world_T_imu)) @ np.asarray(gt_world_T_imu))


def truth_pose_covariance(sigma_position_m: float, sigma_rotation_rad: float = 0.0) -> NDArray[np.float64]:
    """Covariance of a truth pose's own error in the pose error convention ``[v; w]`` (position
    block first): ``diag(s_p^2, s_p^2, s_p^2, s_r^2, s_r^2, s_r^2)``, added to the filter's
    covariance before the NEES when the truth is itself a measurement (e.g. GPS/INS).

    Parameters
    ----------
    sigma_position_m : std of each position component (m), >= 0
    sigma_rotation_rad : std of each rotation component (rad), >= 0

    Returns
    -------
    (6, 6)
    """
    if not (sigma_position_m >= 0 and sigma_rotation_rad >= 0):
        raise ConfigError(f"truth sigmas must be >= 0, got {sigma_position_m}, {sigma_rotation_rad}")
    return np.diag([sigma_position_m**2] * 3 + [sigma_rotation_rad**2] * 3)


def transport_pose_covariance(pose_covariance: NDArray, body_T_other: NDArray) -> NDArray[np.float64]:
    """Covariance of the right-perturbation error of the poses ``world_T_body @ body_T_other``.

    ``T exp(xi^) X = (T X) exp((Ad(X^-1) xi)^)``, so the error of the other frame is
    ``Ad(X^-1) xi`` with covariance ``Ad(X^-1) P Ad(X^-1)'`` (e.g. ``X = imu_T_cam``: the
    left camera's pose error from the IMU's).

    Parameters
    ----------
    pose_covariance : (N, 6, 6) covariance of ``xi = log(mu^-1 T_true)``
    body_T_other : (4, 4) fixed transform ``X``

    Returns
    -------
    (N, 6, 6)
    """
    A = se3.adjoint(se3.inverse(np.asarray(body_T_other, dtype=np.float64)))
    return A @ np.asarray(pose_covariance, dtype=np.float64) @ A.T


def nees(error: NDArray, covariance: NDArray) -> NDArray[np.float64]:
    """Normalized estimation error squared ``e' P^-1 e``, batched.

    Parameters
    ----------
    error : (..., n)
    covariance : (..., n, n)

    Returns
    -------
    (...) values; NaN where ``P`` is not positive definite or any input is not finite
    (e.g. a pose held fixed with zero covariance, a landmark never initialized).
    """
    e = np.asarray(error, dtype=np.float64)
    P = np.asarray(covariance, dtype=np.float64)
    if P.shape != e.shape + (e.shape[-1],):
        raise ConfigError(f"NEES: error {e.shape} and covariance {P.shape} do not match")
    batch = e.shape[:-1]
    e2 = e.reshape(-1, e.shape[-1])
    P2 = P.reshape(-1, e.shape[-1], e.shape[-1])
    out = np.full(e2.shape[0], np.nan)
    finite = np.all(np.isfinite(e2), axis=1) & np.all(np.isfinite(P2), axis=(1, 2))
    idx = np.flatnonzero(finite)
    if idx.size:
        Ps = 0.5 * (P2[idx] + np.swapaxes(P2[idx], 1, 2))
        # positive definite <=> all eigenvalues > 0 (relative to scale); eigh is batched
        w = np.linalg.eigvalsh(Ps)
        pd = w[:, 0] > 1e-12 * np.maximum(w[:, -1], 1e-300)
        idx, Ps = idx[pd], Ps[pd]
        if idx.size:
            x = np.linalg.solve(Ps, e2[idx][..., None])[..., 0]  # P^-1 e
            out[idx] = np.einsum("ij,ij->i", e2[idx], x)
    return out.reshape(batch)


def pose_nees(est_world_T_imu: NDArray, gt_world_T_imu: NDArray, pose_covariance: NDArray,
              block: str = "pose") -> NDArray[np.float64]:
    """Per-frame pose NEES of one block of ``xi = log(mu^-1 T_true)``.

    Parameters
    ----------
    est_world_T_imu, gt_world_T_imu : (N, 4, 4)
    pose_covariance : (N, 6, 6) covariance of ``xi``
    block : "pose" (6 dof, with cross terms), "position" (v part, 3 dof) or "rotation" (3 dof)

    Returns
    -------
    (N,) NEES; NaN where the block covariance is singular
    """
    if block not in POSE_BLOCKS:
        raise ConfigError(f"unknown pose block '{block}' (choose from {', '.join(POSE_BLOCKS)})")
    s = POSE_BLOCKS[block]
    xi = pose_error(est_world_T_imu, gt_world_T_imu)
    P = np.asarray(pose_covariance, dtype=np.float64)
    return nees(xi[:, s], P[:, s, s])


def landmark_nees(m_world_est: NDArray, m_world_true: NDArray, landmark_covariance: NDArray,
                  initialized: NDArray | None = None) -> NDArray[np.float64]:
    """Per-landmark 3-dof NEES of ``m_true - m_est``.

    Parameters
    ----------
    m_world_est, m_world_true : (M, 3)
    landmark_covariance : (M, 3, 3)
    initialized : (M,) bool or None

    Returns
    -------
    (M,) NEES, NaN where not initialized
    """
    e = np.asarray(m_world_true, dtype=np.float64) - np.asarray(m_world_est, dtype=np.float64)
    out = nees(e, landmark_covariance)
    if initialized is not None:
        out = np.where(np.asarray(initialized, dtype=bool), out, np.nan)
    return out


def chi2_interval(dof: int, n_runs: int, alpha: float = 0.01) -> tuple[float, float]:
    """Two-sided ``1 - alpha`` interval of the average of ``n_runs`` independent chi2(dof) values.

    Returns
    -------
    ``(chi2.ppf(alpha/2, n_runs dof) / n_runs, chi2.ppf(1 - alpha/2, n_runs dof) / n_runs)``
    """
    if n_runs < 1 or dof < 1:
        raise ConfigError(f"chi-square interval needs n_runs >= 1 and dof >= 1 (got {n_runs}, {dof})")
    if not 0.0 < alpha < 1.0:
        raise ConfigError(f"significance alpha must be in (0, 1), got {alpha}")
    k = n_runs * dof
    return float(chi2.ppf(alpha / 2, k) / n_runs), float(chi2.ppf(1 - alpha / 2, k) / n_runs)


def verdict(value: float, lo: float, hi: float) -> Verdict:
    """``optimistic`` above the interval, ``pessimistic`` below, else ``consistent``."""
    if not np.isfinite(value):
        return "n/a"
    if value > hi:
        return "optimistic"
    if value < lo:
        return "pessimistic"
    return "consistent"


@dataclass(frozen=True)
class ConsistencyCheck:
    """Outcome of a chi-square test of one quantity.

    Attributes
    ----------
    quantity : e.g. "pose", "position", "rotation", "landmark", "nis"
    dof : degrees of freedom of one sample
    n : number of samples averaged (runs per checkpoint, or pooled samples)
    anees : the statistic (the worst checkpoint when checkpoints are used)
    lo, hi : its interval (Bonferroni-corrected at checkpoints)
    alpha : overall significance
    verdict : consistent | optimistic | pessimistic | n/a
    checkpoints : (K,) frames tested (empty for pooled tests)
    checkpoint_anees : (K,) statistic at each checkpoint
    tail_fraction : fraction of the individual samples above the chi2(dof) 99% quantile
        (about 0.01 when consistent): tells a few wild values (heavy tail, e.g. far stereo
        points) from a bulk that is overconfident
    """

    quantity: str
    dof: int
    n: int
    anees: float
    lo: float
    hi: float
    alpha: float
    verdict: Verdict
    checkpoints: NDArray[np.int64]
    checkpoint_anees: NDArray[np.float64]
    tail_fraction: float = float("nan")


def tail_fraction(samples: NDArray, dof: int) -> float:
    """Fraction of finite samples (any shape) above ``chi2.ppf(0.99, dof)`` (NaN when there are none)."""
    x = np.asarray(samples, dtype=np.float64)
    x = x[np.isfinite(x)]
    return float(np.mean(x > chi2.ppf(0.99, dof))) if x.size else float("nan")


def default_checkpoints(n_frames: int, count: int = 10) -> NDArray[np.int64]:
    """``count`` frames evenly spread over ``(0, n_frames - 1]`` (frame 0 is often exact).

    Returns
    -------
    (K,) sorted unique int64 frame indices, K <= count (empty when ``n_frames < 2``)
    """
    if n_frames < 2:
        return np.zeros(0, dtype=np.int64)
    k = np.unique(np.round(np.linspace(0, n_frames - 1, count + 1)[1:]).astype(np.int64))
    return k


def anees_over_time(nees_runs: NDArray, dof: int, alpha: float = 0.01
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """ANEES at every frame over runs, with its pointwise interval (for plots).

    Parameters
    ----------
    nees_runs : (R, N) NEES of R runs (NaN where undefined)

    Returns
    -------
    anees, lo, hi : (N,) and count : (N,) runs with a finite value at each frame
    """
    a = np.atleast_2d(np.asarray(nees_runs, dtype=np.float64))
    count = np.sum(np.isfinite(a), axis=0)
    with np.errstate(invalid="ignore"):
        mean = np.where(count > 0, np.nansum(a, axis=0) / np.maximum(count, 1), np.nan)
    lo = np.full(mean.shape, np.nan)
    hi = np.full(mean.shape, np.nan)
    for c in np.unique(count[count > 0]):
        sel = count == c
        lo[sel], hi[sel] = chi2_interval(dof, int(c), alpha)
    return mean, lo, hi, count


def checkpoint_test(nees_runs: NDArray, dof: int, quantity: str, alpha: float = 0.01,
                    checkpoints: NDArray | None = None) -> ConsistencyCheck:
    """ANEES over runs at checkpoints, Bonferroni-corrected: each checkpoint is tested at
    ``alpha / K`` so the whole family has significance ``alpha``.

    The verdict is ``optimistic`` if any checkpoint is above its interval (overconfidence
    is the failure that matters for a filter), else ``pessimistic`` if any is below, else
    ``consistent``. With one run this is the single-run chi-square test.

    Parameters
    ----------
    nees_runs : (R, N) per-frame NEES of R runs (NaN where undefined)
    dof : dof of one NEES value
    quantity : name for reports
    alpha : family-wise significance
    checkpoints : (K,) frame indices, default :func:`default_checkpoints`

    Returns
    -------
    ConsistencyCheck
    """
    a = np.atleast_2d(np.asarray(nees_runs, dtype=np.float64))
    ks = default_checkpoints(a.shape[1]) if checkpoints is None else np.asarray(checkpoints, dtype=np.int64)
    if ks.size and (ks.min() < 0 or ks.max() >= a.shape[1]):
        raise ConfigError(f"checkpoints must lie in [0, {a.shape[1] - 1}]")
    # only frames where every run has a value (a frame with zero covariance is not testable)
    ks = ks[np.all(np.isfinite(a[:, ks]), axis=0)] if ks.size else ks
    empty = ConsistencyCheck(quantity, dof, a.shape[0], float("nan"), float("nan"), float("nan"),
                             alpha, "n/a", ks, np.zeros(0))
    if ks.size == 0:
        return empty
    R = a.shape[0]
    lo, hi = chi2_interval(dof, R, alpha / ks.size)
    values = a[:, ks].mean(axis=0)
    above, below = values > hi, values < lo
    if above.any():
        worst, v = int(np.argmax(values)), "optimistic"
    elif below.any():
        worst, v = int(np.argmin(values)), "pessimistic"
    else:
        # the checkpoint closest to leaving the interval, relative to each side's half-width
        c = 0.5 * (lo + hi)
        closeness = np.where(values >= c, (values - c) / (hi - c), (c - values) / (c - lo))
        worst, v = int(np.argmax(closeness)), "consistent"
    return ConsistencyCheck(quantity, dof, R, float(values[worst]), lo, hi, alpha, v, ks, values,
                            tail_fraction(a[:, ks], dof))


def pooled_test(samples: NDArray, dof: int, quantity: str, alpha: float = 0.01,
                gate_probability: float | None = None) -> ConsistencyCheck:
    """Average of independent chi2(dof) samples (e.g. all landmarks, all updates) tested
    against its interval with ``N`` = number of finite samples.

    When the samples passed a chi-square gate of probability ``g`` (innovations with NIS
    above ``chi2.ppf(g, dof)`` were rejected and are not in ``samples``), their distribution
    is the truncated chi-square: the interval is then the normal approximation of the
    truncated mean, ``mu_g +- z(1 - a/2) sigma_g / sqrt(N)``, so a consistent gated filter is
    not called pessimistic for the truncation alone.

    Parameters
    ----------
    samples : (S,) values (NaN ignored)
    dof : dof of one sample
    quantity : name for reports
    alpha : significance
    gate_probability : None for untruncated samples

    Returns
    -------
    ConsistencyCheck
    """
    x = np.asarray(samples, dtype=np.float64).ravel()
    x = x[np.isfinite(x)]
    N = int(x.size)
    none = np.zeros(0, dtype=np.int64)
    if N == 0:
        return ConsistencyCheck(quantity, dof, 0, float("nan"), float("nan"), float("nan"), alpha,
                                "n/a", none, np.zeros(0))
    mean = float(x.mean())
    if gate_probability is None or gate_probability >= 1.0:
        lo, hi = chi2_interval(dof, N, alpha)
    else:
        g = float(gate_probability)
        if not 0.0 < g < 1.0:
            raise ConfigError(f"gate probability must be in (0, 1], got {g}")
        q = chi2.ppf(g, dof)
        # moments of chi2(k) truncated to [0, q]: E[X^r; X<q] = k(k+2)..(k+2r-2) F_{k+2r}(q)
        m1 = dof * chi2.cdf(q, dof + 2) / g
        m2 = dof * (dof + 2) * chi2.cdf(q, dof + 4) / g
        half = norm.ppf(1 - alpha / 2) * np.sqrt(max(m2 - m1 * m1, 0.0) / N)
        lo, hi = float(m1 - half), float(m1 + half)
    tail = tail_fraction(x, dof) if gate_probability is None else float("nan")  # gated: tail cut off
    return ConsistencyCheck(quantity, dof, N, mean, lo, hi, alpha, verdict(mean, lo, hi), none,
                            np.array([mean]), tail)


def format_checks(checks: list[ConsistencyCheck]) -> str:
    """A fixed-width table of consistency checks."""
    lines = [f"{'quantity':<10} {'dof':>3} {'N':>7} {'ANEES':>9} {'interval':>21}  {'>q99':>6}  verdict"]
    for c in checks:
        interval = f"[{c.lo:8.3f}, {c.hi:8.3f}]" if np.isfinite(c.lo) else f"{'-':>21}"
        tail = f"{100 * c.tail_fraction:5.1f}%" if np.isfinite(c.tail_fraction) else f"{'-':>6}"
        where = f"  ({c.checkpoints.size} checkpoints, Bonferroni)" if c.checkpoints.size > 1 else ""
        lines.append(f"{c.quantity:<10} {c.dof:>3} {c.n:>7} {c.anees:>9.3f} {interval:>21}  {tail}  {c.verdict}{where}")
    return "\n".join(lines)
