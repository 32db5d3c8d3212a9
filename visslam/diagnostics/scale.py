"""Do the velocities read a scale factor off? Vision's translation, metric through the stereo
baseline, against the velocities integrated over each frame interval (:mod:`.motion_fit`, with
the lever arm and the velocity timing fitted beside it): ``v_file = s v_true``.

Verdicts: ``fine`` (``|s - 1|`` below 0.5 % or not significant at 99.9 %), ``scaled`` (the fix:
divide the velocities by ``s``), ``inconclusive`` (the fit cannot resolve half a percent). The
scale is relative to the file's baseline ``b``: a baseline ``x`` too long reads as ``s = 1 / x``.
The fit's timing ``delta`` is reported beside it when the speed varies enough to tell it from the
lever arm: ``v_file = exp(-delta w^) v``, i.e. the velocity is expressed in the body frame of time
``t + delta`` (``delta < 0``: an earlier frame, as if rotated with a previous attitude).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from visslam.diagnostics import motion_fit, twoframe
from visslam.diagnostics.noise import fit_inputs
from visslam.io.dataset import Dataset

NAME = "velocity scale"
TOLERANCE = 0.005  # |s - 1| below this is fine whatever its significance
Z_SIGNIFICANT = 3.2905267314918945  # two-sided 99.9 %
Z_95 = 1.959963984540054


@dataclass(frozen=True)
class ScaleReport:
    """Verdict of the velocity scale check.

    Attributes
    ----------
    verdict : "fine", "scaled" or "inconclusive"
    scale, scale_sd : s in ``v_file = s v_true`` and its std (NaN when not fitted)
    ci_low, ci_high : 95 % confidence interval of s
    delta_s, delta_sd : the velocity direction's timing (s) and std; NaN when not identifiable
    n_pairs : frame pairs in the fit
    baseline_m : the file's stereo baseline, vision's unit of length
    fix : the fix to apply, or ""
    """

    verdict: str
    scale: float
    scale_sd: float
    ci_low: float
    ci_high: float
    delta_s: float
    delta_sd: float
    n_pairs: int
    baseline_m: float
    fix: str

    def describe(self) -> str:
        """One line: verdict, s with its interval, the timing, the fix."""
        if not np.isfinite(self.scale):
            return f"{NAME}: {self.verdict}; not fitted ({self.n_pairs} frame pairs with vision motion); fix: cannot tell"
        if np.isfinite(self.delta_s):
            when = "earlier" if self.delta_s < 0 else "later"
            timing = (f"; velocity direction is the body frame's {abs(self.delta_s):.3f} +- {self.delta_sd:.3f} s "
                      f"{when} (delta {self.delta_s:+.3f} s)")
        else:
            timing = "; velocity timing not identifiable (speed too constant)"
        line = (f"{NAME}: {self.verdict}; s = {self.scale:.4f} +- {self.scale_sd:.4f} (95% CI {self.ci_low:.4f} .. "
                f"{self.ci_high:.4f}; v_file = s v, vision scaled by b = {self.baseline_m:g} m; {self.n_pairs} frame "
                f"pairs){timing}; ")
        if self.verdict == "scaled":
            return line + f"fix: {self.fix} (or the baseline is off by 1/s; not applied by visslam run)"
        if self.verdict == "fine":
            return line + "fix: none needed"
        return line + "fix: cannot tell (the fit cannot resolve 0.5 %)"


def from_fit(fit: motion_fit.MotionFit | None, n_pairs: int, baseline_m: float) -> ScaleReport:
    """The scale verdict of a motion fit (None: inconclusive)."""
    nan = float("nan")
    if fit is None or not np.isfinite(fit.scale_sd):
        return ScaleReport("inconclusive", nan, nan, nan, nan, nan, nan, n_pairs, baseline_m, "")
    s, sd = fit.scale, fit.scale_sd
    lo, hi = s - Z_95 * sd, s + Z_95 * sd
    if sd > TOLERANCE:
        verdict, fix = "inconclusive", ""
    elif abs(s - 1.0) >= TOLERANCE and abs(s - 1.0) > Z_SIGNIFICANT * sd:
        verdict, fix = "scaled", f"linear_velocity = linear_velocity / {s:.4f}"
    else:
        verdict, fix = "fine", ""
    return ScaleReport(verdict, s, sd, lo, hi, fit.delta_s, fit.delta_sd, fit.n_pairs, baseline_m, fix)


def diagnose(dataset: Dataset, motions: twoframe.PairMotions | None = None, sigma_v: NDArray | None = None,
             sigma_w: NDArray | None = None, max_pairs: int | None = 1200) -> ScaleReport:
    """Check the velocity scale of a dataset whose extrinsic rotation is right.

    Parameters
    ----------
    dataset : Dataset
    motions : camera motion of consecutive frames from vision (computed when None)
    sigma_v, sigma_w : (3,) white noise of velocities and gyro (measured from the data when None)
    max_pairs : frame pairs at most when ``motions`` is computed here (evenly spread)

    Returns
    -------
    ScaleReport
    """
    motions, sigma_v, sigma_w = fit_inputs(dataset, motions, sigma_v, sigma_w, max_pairs)
    X = dataset.camera.imu_T_cam
    fit = motion_fit.fit(dataset, motions, X[:3, :3], sigma_v, sigma_w, imu_p_ref=X[:3, 3])
    return from_fit(fit, len(motions), float(dataset.camera.baseline_m))
