"""Every check of ``visslam doctor``, in order, sharing the expensive part.

1. extrinsic rotation (:mod:`.extrinsic`); when mirrored, the later checks run on the flipped extrinsic;
2. the camera's motion between consecutive frames from vision (:mod:`.twoframe`), once, shared by
3. extrinsic translation (:mod:`.translation`) and 4. velocity scale (:mod:`.scale`), which come
   from one motion fit (:mod:`.motion_fit`), and by 5. noise (:mod:`.noise`, which adds a
   two-view fit over a longer gap for the pixels' drift);
6. repeated frames (:mod:`.repeats`);
7. velocity frame (:mod:`.velocity_frame`: body or level), on the extrinsic with both fixes applied.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from visslam.diagnostics import extrinsic, noise, repeats, scale, translation, twoframe, velocity_frame
from visslam.diagnostics.fixes import flip_extrinsic, invert_translation
from visslam.io.dataset import Dataset


@dataclass(frozen=True)
class DoctorReport:
    """The reports of every check and the seconds each took (``vision motion`` is shared)."""

    rotation: extrinsic.ExtrinsicReport
    translation: translation.TranslationReport
    scale: scale.ScaleReport
    noise: noise.NoiseReport
    repeats: repeats.RepeatsReport
    velocity_frame: velocity_frame.VelocityFrameReport
    seconds: dict[str, float]

    def lines(self) -> list[str]:
        """One line per check, then the times."""
        out = [r.describe() for r in (self.rotation, self.translation, self.scale, self.noise, self.repeats,
                                      self.velocity_frame)]
        if self.rotation.verdict == "mirrored":
            out[1] += " [checked with the rotation flipped]"
            out[2] += " [checked with the rotation flipped]"
        out.append("time: " + ", ".join(f"{k} {v:.2f} s" for k, v in self.seconds.items()))
        return out


def rotation_fixed(dataset: Dataset, report: extrinsic.ExtrinsicReport) -> Dataset:
    """The dataset with the mirrored-rotation fix applied when ``report`` says mirrored."""
    return flip_extrinsic(dataset) if report.verdict == "mirrored" else dataset


def examine(dataset: Dataset, max_pairs: int | None = 1200) -> DoctorReport:
    """Run every check on ``dataset``.

    Parameters
    ----------
    dataset : Dataset
    max_pairs : frame pairs per vision estimate at most (evenly spread; bounds the time on long files)

    Returns
    -------
    DoctorReport
    """
    seconds: dict[str, float] = {}
    t = time.perf_counter()
    rot = extrinsic.diagnose(dataset)
    seconds[extrinsic.NAME] = time.perf_counter() - t
    fixed = rotation_fixed(dataset, rot)

    t = time.perf_counter()
    motions = twoframe.estimate(fixed, pairs=noise.spread_pairs(dataset.n_frames - 1, max_pairs))
    seconds["vision motion (shared)"] = time.perf_counter() - t

    t = time.perf_counter()
    sigma_v = noise.white_sigma(dataset.linear_velocity_imu)[0]
    sigma_w = noise.white_sigma(dataset.angular_velocity_imu)[0]
    fit, fit_inverted = translation.candidate_fits(fixed, motions, sigma_v, sigma_w)
    tr = translation.from_fits(fit, fit_inverted, fixed, motions)
    # the scale from the fit that holds the lever arm where the translation check found it
    sc = scale.from_fit(fit_inverted if tr.verdict == "inverted" else fit, len(motions),
                        float(dataset.camera.baseline_m))
    seconds["translation and scale fit"] = time.perf_counter() - t

    t = time.perf_counter()
    nz = noise.diagnose(dataset, motions=motions, max_pairs=max_pairs)
    seconds["noise"] = time.perf_counter() - t

    t = time.perf_counter()
    rp = repeats.diagnose(dataset)
    seconds[repeats.NAME] = time.perf_counter() - t

    t = time.perf_counter()
    vf = velocity_frame.diagnose(invert_translation(fixed) if tr.verdict == "inverted" else fixed)
    seconds["velocity frame"] = time.perf_counter() - t
    return DoctorReport(rot, tr, sc, nz, rp, vf, seconds)
