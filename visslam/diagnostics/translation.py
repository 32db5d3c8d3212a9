"""Is the extrinsic translation right, that of the inverse transform, or off? From the data alone.

The lever arm (the camera's position in the IMU frame) is fitted from the IMU's and the
camera's translations between frames (:mod:`.motion_fit`; it shows in turns), and two
candidates are tested against the fit's 99.9 % confidence region in its observable directions:

- the file's translation as given;
- the translation of the inverse transform (``t <- -R t`` on the stored matrix: format A's
  ``cam_T_imu``, format B's ``imu_T_cam``), the mistake of 0027.npz, whose ``cam_T_imu``
  carries the camera's position in the IMU frame instead of the IMU's in the camera frame.

A candidate fits when it is inside the region or within :data:`TOLERANCE_M` of the fit in the
observable directions (a few centimetres of lever arm matter to no filter, however significant).
Verdicts: ``fine`` (the given one fits, the inverse does not or is the same), ``inverted``
(the inverse fits, the given does not), ``off`` (neither: the fitted lever arm is reported),
``inconclusive`` (too little turning or both fit). Call it on a dataset whose extrinsic
rotation is right (flip first when :mod:`.extrinsic` says mirrored): the fit uses the rotation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import chdtri

from visslam.diagnostics import motion_fit, twoframe
from visslam.diagnostics.noise import fit_inputs
from visslam.io.dataset import Dataset

NAME = "extrinsic translation"
CONFIDENCE = 0.999
TOLERANCE_M = 0.15  # a lever arm this close to the fit (in its observable directions) is fine whatever the chi2


def stored_key(fmt: str) -> str:
    """The file key holding the extrinsic: ``cam_T_imu`` (format A) or ``imu_T_cam`` (B)."""
    return "cam_T_imu" if fmt == "A" else "imu_T_cam"


def stored_translation(imu_T_cam: NDArray, fmt: str) -> NDArray[np.float64]:
    """(3,) translation of the stored matrix: ``cam_T_imu``'s (format A) or ``imu_T_cam``'s (B)."""
    X = np.asarray(imu_T_cam, float)
    return -X[:3, :3].T @ X[:3, 3] if fmt == "A" else X[:3, 3].copy()


def imu_p_cam_from_stored(imu_R_cam: NDArray, t_stored: NDArray, fmt: str) -> NDArray[np.float64]:
    """(3,) camera position in the IMU frame from a stored translation (inverse of :func:`stored_translation`)."""
    R = np.asarray(imu_R_cam, float)
    return -R @ np.asarray(t_stored, float) if fmt == "A" else np.asarray(t_stored, float).copy()


def inverted_translation(imu_T_cam: NDArray, fmt: str) -> NDArray[np.float64]:
    """``imu_T_cam`` (4, 4) with the stored matrix's translation replaced: ``t <- -R t``.

    Format A stores ``cam_T_imu = [R, t]``; when its ``t`` is the inverse's translation (the
    camera's position in the IMU frame), ``-R t`` is the IMU's position in the camera frame.
    Format B likewise on ``imu_T_cam``.
    """
    X = np.array(imu_T_cam, float)
    if fmt == "A":  # inv([R_ci, -R_ci t]) has translation t: the stored t becomes the camera's position
        X[:3, 3] = stored_translation(imu_T_cam, "A")
    else:
        X[:3, 3] = -X[:3, :3] @ X[:3, 3]
    return X


def fix_text(fmt: str) -> str:
    """The fix of an inverted translation, on the file's own key."""
    key = stored_key(fmt)
    return f"{key}[:3, 3] = -{key}[:3, :3] @ {key}[:3, 3]"


@dataclass(frozen=True)
class TranslationReport:
    """Verdict of the extrinsic translation check.

    Attributes
    ----------
    verdict : "fine", "inverted", "off" or "inconclusive"
    format : "A" or "B": translations below are those of the stored key (``cam_T_imu``: the IMU's
        origin in camera coordinates; ``imu_T_cam``: the camera's in IMU coordinates), in metres
    given, inverted : (3,) the file's translation and that of the inverse transform
    fitted, fitted_sd : (3,) the translation the data fit, its std; NaN std along axes the data
        cannot see (the vertical without pitch and roll), where ``fitted`` holds the given value
    chi2_given, chi2_inverted : squared Mahalanobis distances of the two from the fit
    dof : observable directions (the chi-square's degrees of freedom); limit its 99.9 % quantile
    n_pairs : frame pairs in the fit
    yaw_rate_std : gyro z std over the pairs (rad/s)
    fix : the fix to apply, or "" when none is needed or known
    """

    verdict: str
    format: str
    given: NDArray[np.float64]
    inverted: NDArray[np.float64]
    fitted: NDArray[np.float64]
    fitted_sd: NDArray[np.float64]
    chi2_given: float
    chi2_inverted: float
    dof: int
    limit: float
    n_pairs: int
    yaw_rate_std: float
    fix: str

    def describe(self) -> str:
        """One line: verdict, fitted translation, the two candidates' distances, the fix."""
        key = stored_key(self.format)
        if not np.all(np.isfinite(self.fitted)) or self.dof == 0:
            return (f"{NAME}: {self.verdict}; lever arm not fitted ({self.n_pairs} frame pairs with vision motion, "
                    f"yaw rate std {self.yaw_rate_std:.3f} rad/s); fix: cannot tell")
        fit = ", ".join(f"{x:+.2f} +- {s:.2f}" if np.isfinite(s) else "unobserved"
                        for x, s in zip(self.fitted, self.fitted_sd))
        vec = lambda v: "[" + ", ".join(f"{x:+.2f}" for x in v) + "]"  # noqa: E731
        line = (f"{NAME}: {self.verdict}; {key} translation fitted [{fit}] m from {self.n_pairs} frame pairs; "
                f"chi2 ({self.dof} dof, limit {self.limit:.1f}): given {vec(self.given)} {self.chi2_given:.1f}, "
                f"inverse transform's {vec(self.inverted)} {self.chi2_inverted:.1f}; ")
        if self.verdict == "inverted":
            return line + f"fix: {self.fix} (visslam run --fix-extrinsic invert-translation, or auto)"
        if self.verdict == "off":
            return line + f"fix: {key}[:3, 3] = the fitted translation (unobserved axes as given; no automatic fix)"
        if self.verdict == "fine":
            return line + "fix: none needed"
        return line + "fix: cannot tell (too little turning to tell the two apart)"


def diagnose(dataset: Dataset, motions: twoframe.PairMotions | None = None,
             sigma_v: NDArray | None = None, sigma_w: NDArray | None = None,
             max_pairs: int | None = 1200) -> TranslationReport:
    """Check the extrinsic translation of a dataset whose extrinsic rotation is right.

    Parameters
    ----------
    dataset : Dataset
    motions : camera motion of consecutive frames from vision (computed when None)
    sigma_v, sigma_w : (3,) white noise of velocities and gyro (measured from the data when None)
    max_pairs : frame pairs at most when ``motions`` is computed here (evenly spread)

    Returns
    -------
    TranslationReport
    """
    motions, sigma_v, sigma_w = fit_inputs(dataset, motions, sigma_v, sigma_w, max_pairs)
    return from_fits(*candidate_fits(dataset, motions, sigma_v, sigma_w), dataset, motions)


def candidate_fits(dataset: Dataset, motions: twoframe.PairMotions, sigma_v: NDArray, sigma_w: NDArray
                   ) -> tuple[motion_fit.MotionFit | None, motion_fit.MotionFit | None]:
    """Motion fits holding the unobservable lever arm at the given and at the inverse's translation."""
    X = dataset.camera.imu_T_cam
    X_inv = inverted_translation(X, dataset.format)
    fits = motion_fit.fit_candidates(dataset, motions, X[:3, :3], sigma_v, sigma_w, [X[:3, 3], X_inv[:3, 3]])
    return fits[0], fits[1]


def from_fits(fit: motion_fit.MotionFit | None, fit_inverted: motion_fit.MotionFit | None, dataset: Dataset,
              motions: twoframe.PairMotions) -> TranslationReport:
    """The translation verdict of the motion fits of ``dataset`` held at the given and at the
    inverse's translation (None: inconclusive)."""
    fmt = dataset.format
    X = dataset.camera.imu_T_cam
    R = X[:3, :3]
    given = stored_translation(X, fmt)
    inverted = stored_translation(inverted_translation(X, fmt), fmt)
    nan3 = np.full(3, np.nan)
    yaw_std = float(np.std(dataset.angular_velocity_imu[motions.frame, 2])) if len(motions) else 0.0
    if fit is None or fit_inverted is None or fit.observable.shape[1] == 0:
        return TranslationReport("inconclusive", fmt, given, inverted, nan3, nan3, float("nan"), float("nan"), 0,
                                 float("nan"), len(motions), yaw_std, "")
    X_inv = inverted_translation(X, fmt)
    d2_given, dof = fit.mahalanobis2(X[:3, 3])
    d2_inv, _ = fit_inverted.mahalanobis2(X_inv[:3, 3])
    limit = float(chdtri(dof, 1.0 - CONFIDENCE))

    def close(f: motion_fit.MotionFit, p: NDArray) -> bool:  # within the tolerance where the data can see
        return float(np.linalg.norm(f.observable.T @ (p - f.imu_p_cam))) <= TOLERANCE_M

    given_ok = d2_given <= limit or close(fit, X[:3, 3])
    inv_ok = d2_inv <= limit or close(fit_inverted, X_inv[:3, 3])
    same = float(np.linalg.norm(fit.observable.T @ (X[:3, 3] - X_inv[:3, 3]))) <= TOLERANCE_M
    if given_ok and (not inv_ok or same):
        verdict, fix = "fine", ""
    elif inv_ok and not given_ok:
        verdict, fix = "inverted", fix_text(fmt)
    elif not given_ok and not inv_ok:
        verdict, fix = "off", ""
    else:
        verdict, fix = "inconclusive", ""
    fitted, sd = _stored_fit(fit_inverted if verdict == "inverted" else fit, fmt, R)
    return TranslationReport(verdict, fmt, given, inverted, fitted, sd, d2_given, d2_inv, dof, limit, fit.n_pairs,
                             fit.yaw_rate_std, fix)


def _stored_fit(fit: motion_fit.MotionFit, fmt: str, imu_R_cam: NDArray) -> tuple[NDArray, NDArray]:
    """The fitted lever arm as the stored key's translation, and its std per axis (NaN where held)."""
    B = fit.observable
    if fmt == "A":  # t = -R_ci p
        J = -imu_R_cam.T
    else:
        J = np.eye(3)
    t = J @ fit.imu_p_cam
    C = J @ fit.cov_p @ J.T
    basis = J @ B  # observable directions in the stored frame (J is orthogonal up to sign)
    held = np.linalg.norm(basis, axis=1) < 0.7  # an axis mostly outside the observable directions
    sd = np.sqrt(np.maximum(np.diag(C), 0.0))
    sd[held] = np.nan
    return t, sd
