"""White-noise levels of the velocities, the gyro and the pixels, from the data alone.

IMU: the second difference ``x[k+1] - 2 x[k] + x[k-1]`` cancels motion that is smooth over three
samples (constant acceleration) and leaves ``6 sigma^2`` of white noise; its robust spread
(MAD) gives ``sigma`` per axis, with the estimator's standard error for white noise. The lag-1
autocorrelation of the first differences is reported beside it (-0.5 for white noise; near +1
when the differences are motion, i.e. the noise is below what the samples resolve, so ``sigma``
is an upper bound).

Pixels: the per-channel sigma of two-view stereo fits (:mod:`.twoframe`) of consecutive frames
and of frames ``drift_gap`` apart. For white noise the two agree; when the tracks' errors are a
random walk (drift) the sigma grows like ``sqrt(gap)``, which a filter's white pixel noise
cannot represent (measured on both real files).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from visslam.diagnostics import twoframe
from visslam.filter.noise import (DEFAULT_SIGMA_ANGULAR_VELOCITY, DEFAULT_SIGMA_LINEAR_VELOCITY,
                                  DEFAULT_SIGMA_PIXEL)
from visslam.io.dataset import Dataset

MAD_TO_SIGMA = 1.482602218505602
# std of white_sigma / sigma times sqrt(N) for white Gaussian noise: 1.40 by simulation (3000 draws
# each of N = 100, 400, 1000; 1.45 at N = 4000), about 1.2x the MAD's 1.17 for iid samples
# because neighbouring second differences are correlated
SE_FACTOR = 1.40
MIN_SAMPLES = 30
DRIFT_GAP = 10  # frames between the views of the drift estimate
DRIFT_RATIO = 1.3  # sigma at DRIFT_GAP over sigma at gap 1 beyond which the pixel errors are called drifting
DRIFT_PAIRS = 300  # frame pairs of the drift estimate at most (a median of ~10000 residuals)


@dataclass(frozen=True)
class NoiseReport:
    """Measured white-noise levels and the noise config they suggest.

    Attributes
    ----------
    verdict : "measured" or "inconclusive"
    sigma_v, sigma_v_se : (3,) m/s per axis and its standard error (for white noise)
    sigma_w, sigma_w_se : (3,) rad/s per axis and its standard error
    whiteness_v, whiteness_w : (3,) lag-1 autocorrelation of first differences (-0.5 when white)
    sigma_px : (4,) px for uL, vL, uR, vR between consecutive frames (NaN when not measured)
    sigma_px_drift : (4,) the same between frames ``drift_gap`` apart
    drift_gap : frames between the views of ``sigma_px_drift``
    n_pixel_points : landmarks behind ``sigma_px``
    assumed : the filter's noise without this report: the file's noise parameters or the defaults,
        as (sigma_v, sigma_w, sigma_px) tuples, and where they come from
    """

    verdict: str
    sigma_v: NDArray[np.float64]
    sigma_v_se: NDArray[np.float64]
    sigma_w: NDArray[np.float64]
    sigma_w_se: NDArray[np.float64]
    whiteness_v: NDArray[np.float64]
    whiteness_w: NDArray[np.float64]
    sigma_px: NDArray[np.float64]
    sigma_px_drift: NDArray[np.float64]
    drift_gap: int
    n_pixel_points: int
    assumed: tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...], str]

    @property
    def pixel_drift(self) -> bool:
        """True when the pixel sigma grows with the gap between views (random-walk track errors)."""
        ratio = np.nanmedian(self.sigma_px_drift / self.sigma_px)
        return bool(np.isfinite(ratio) and ratio > DRIFT_RATIO)

    def suggested_options(self) -> str:
        """The ``visslam run`` flags that would set the measured levels."""
        def fmt(v: NDArray) -> str:
            return ",".join(f"{x:.3g}" for x in v)
        parts = [f"--sigma-v {fmt(self.sigma_v)}", f"--sigma-w {fmt(self.sigma_w)}"]
        if np.all(np.isfinite(self.sigma_px)) and np.all(self.sigma_px > 0):
            parts.append(f"--sigma-px {fmt(self.sigma_px)}")
        return " ".join(parts)

    def describe(self) -> str:
        """One line: the measured levels, the pixel drift, the suggested flags, what is assumed now."""
        if self.verdict != "measured":
            return "noise: inconclusive (too few frames to measure)"
        def sl(v: NDArray, digits: int) -> str:
            return "/".join(f"{x:.{digits}f}" for x in v)
        a_v, a_w, a_px, source = self.assumed
        px = "not measured (too few shared landmarks)"
        if np.all(np.isfinite(self.sigma_px)):
            px = f"{sl(self.sigma_px, 3)} px frame to frame"
            if np.all(np.isfinite(self.sigma_px_drift)):
                px += (f", {sl(self.sigma_px_drift, 3)} px over {self.drift_gap} frames"
                       + (" (tracks drift: not white)" if self.pixel_drift else " (white)"))
        smooth = " (upper bound: samples smoother than their noise)" if np.any(self.whiteness_v > 0.5) else ""
        return (f"noise: measured sigma_v {sl(self.sigma_v, 3)} m/s{smooth}, sigma_w {sl(self.sigma_w, 4)} rad/s, "
                f"sigma_px {px}; as flags: {self.suggested_options()} "
                f"(assumed now, {source}: {_short(a_v)} m/s, {_short(a_w)} rad/s, {_short(a_px)} px)")


def _short(v: tuple[float, ...]) -> str:
    return "/".join(f"{x:g}" for x in v) if len(set(v)) > 1 else f"{v[0]:g}"


def white_sigma(x: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """White-noise std per column of samples (N, d) from their second differences, and its standard error.

    Returns
    -------
    sigma : (d,) robust ``MAD(d2) / sqrt(6)``
    se : (d,) ``SE_FACTOR sigma / sqrt(N)``, the estimator's standard error for white Gaussian noise
    """
    x = np.asarray(x, float)
    d2 = np.diff(x, n=2, axis=0)
    if d2.shape[0] == 0:
        return np.full(x.shape[1], np.nan), np.full(x.shape[1], np.nan)
    sigma = MAD_TO_SIGMA * np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0) / np.sqrt(6.0)
    return sigma, SE_FACTOR * sigma / np.sqrt(x.shape[0])


def lag1_of_differences(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """(d,) lag-1 autocorrelation of the first differences of each column (-0.5 for white noise)."""
    d = np.diff(np.asarray(x, float), axis=0)
    d = d - d.mean(axis=0)
    den = np.sum(d * d, axis=0)
    return np.where(den > 0, np.sum(d[1:] * d[:-1], axis=0) / np.where(den > 0, den, 1.0), np.nan)


def assumed_noise(dataset: Dataset) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...], str]:
    """What ``visslam run`` assumes without options: the file's noise parameters, else the defaults."""
    if dataset.noise is not None:
        n = dataset.noise
        return (tuple(map(float, n.sigma_linear_velocity)), tuple(map(float, n.sigma_angular_velocity)),
                tuple(map(float, n.sigma_pixel)), "the file's noise parameters")
    return ((DEFAULT_SIGMA_LINEAR_VELOCITY,), (DEFAULT_SIGMA_ANGULAR_VELOCITY,), (DEFAULT_SIGMA_PIXEL,), "defaults")


def diagnose(dataset: Dataset, motions: twoframe.PairMotions | None = None,
             drift: twoframe.PairMotions | None = None, drift_gap: int = DRIFT_GAP,
             max_pairs: int | None = 600) -> NoiseReport:
    """Measure the white-noise levels of a dataset.

    Parameters
    ----------
    dataset : Dataset
    motions : two-view fits of consecutive frames (computed when None)
    drift : two-view fits of frames ``drift_gap`` apart (computed when None)
    drift_gap : frames between the views of the drift estimate
    max_pairs : frame pairs per two-view estimate at most (evenly spread; bounds the time)

    Returns
    -------
    NoiseReport
    """
    N = dataset.n_frames
    nan3, nan4 = np.full(3, np.nan), np.full(4, np.nan)
    if N < MIN_SAMPLES:
        return NoiseReport("inconclusive", nan3, nan3, nan3, nan3, nan3, nan3, nan4, nan4, drift_gap, 0,
                           assumed_noise(dataset))
    sv, sv_se = white_sigma(dataset.linear_velocity_imu)
    sw, sw_se = white_sigma(dataset.angular_velocity_imu)
    pairs = spread_pairs(N - 1, max_pairs)
    if motions is None:
        motions = twoframe.estimate(dataset, pairs=pairs)
    if drift is None:
        n_drift = min(max_pairs or DRIFT_PAIRS, DRIFT_PAIRS)
        drift = twoframe.estimate(dataset, pairs=spread_pairs(N - drift_gap, n_drift), gap=drift_gap)
    return NoiseReport("measured", sv, sv_se, sw, sw_se, lag1_of_differences(dataset.linear_velocity_imu),
                       lag1_of_differences(dataset.angular_velocity_imu), np.asarray(motions.sigma_px, float),
                       np.asarray(drift.sigma_px, float), int(drift.gap), int(motions.n_points), assumed_noise(dataset))


def spread_pairs(n: int, max_pairs: int | None) -> NDArray[np.int64] | None:
    """At most ``max_pairs`` frame indices spread evenly over ``range(n)`` (None: all)."""
    if max_pairs is None or n <= max_pairs:
        return None
    return np.unique(np.linspace(0, n - 1, max_pairs).round().astype(np.int64))


def fit_inputs(dataset: Dataset, motions: twoframe.PairMotions | None, sigma_v: NDArray | None,
               sigma_w: NDArray | None, max_pairs: int | None) -> tuple[twoframe.PairMotions, NDArray, NDArray]:
    """What the IMU-vs-vision fit needs, computed where not given: the vision motion of up to
    ``max_pairs`` consecutive frame pairs (evenly spread) and the white noise (3,) of the
    velocities and the gyro."""
    if motions is None:
        motions = twoframe.estimate(dataset, pairs=spread_pairs(dataset.n_frames - 1, max_pairs))
    if sigma_v is None:
        sigma_v = white_sigma(dataset.linear_velocity_imu)[0]
    if sigma_w is None:
        sigma_w = white_sigma(dataset.angular_velocity_imu)[0]
    return motions, sigma_v, sigma_w
