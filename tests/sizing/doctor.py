"""Sizing cases of tests/test_doctor_checks.py: the doctor's checks on one generated drive.

Twice the runs: the same seed's drive with twice the frames (800 frames of ``loop_small``, about
2.2 laps instead of 1.1); the velocity timing case, whose profile does not extend, pools the
test's seed with the next one (their mean, with the standard deviation over sqrt 2).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from tests.sizing import Case, Measure, threshold


def cases() -> list[Case]:
    from tests import test_doctor_checks as T
    from visslam.core import se3, so3
    from visslam.diagnostics import noise, scale, translation, twoframe

    @functools.cache
    def lever(k: int):
        return T.drive(400 * k)

    @functools.cache
    def noisy(k: int):
        return T.drive(400 * k, imu__noise_sigma_v=[T.SIGMA_V] * 3, imu__noise_sigma_w=[T.SIGMA_W] * 3,
                       camera__noise_sigma_px=T.SIGMA_PX)

    @functools.cache
    def tr(k: int, what: str):
        ds = lever(k)
        if what == "inverted":
            ds = T.inverted_b(ds)
        elif what == "off":
            X = np.array(ds.camera.imu_T_cam)
            X[:3, 3] += [1.0, -1.0, 0.0]
            ds = T.with_extrinsic(ds, X)
        return translation.diagnose(ds)

    def chi2(k: int, what: str, which: str) -> Measure:
        r = tr(k, what)
        value = {"given": r.chi2_given, "inverted": r.chi2_inverted,
                 "smaller": min(r.chi2_given, r.chi2_inverted)}[which]
        return threshold(r.n_pairs, value, hi=r.limit)  # a chi2 cannot go below 0: only its limit counts

    @functools.cache
    def sc(k: int, factor: float):
        ds = lever(k)
        return scale.diagnose(dataclasses.replace(ds, linear_velocity_imu=factor * ds.linear_velocity_imu))

    def scale_z(k: int, factor: float) -> Measure:
        r = sc(k, factor)
        return threshold(r.n_pairs, (r.scale - factor) / r.scale_sd, -3.0, 3.0)

    def scale_ratio(k: int) -> Measure:
        return threshold(sc(k, 1.0).n_pairs, sc(k, 1.02).scale / sc(k, 1.0).scale - 1.02, -1e-3, 1e-3)

    @functools.cache
    def nz(k: int):
        return noise.diagnose(noisy(k))

    def imu_z(k: int, what: str) -> list[Measure]:
        r = nz(k)
        est, se, true = (r.sigma_v, r.sigma_v_se, T.SIGMA_V) if what == "v" else (r.sigma_w, r.sigma_w_se, T.SIGMA_W)
        return [threshold(noisy(k).n_frames, (e - true) / s, -4.0, 4.0) for e, s in zip(est, se)]

    def px_ratio(k: int) -> list[Measure]:
        r = nz(k)
        return [threshold(r.n_pixel_points, x / T.SIGMA_PX - 1.0, -0.1, 0.1) for x in r.sigma_px]

    def drift(k: int) -> Measure:
        r = noise.diagnose(T.random_walk_pixels(noisy(k), 0.3))
        return threshold(r.n_pixel_points, float(np.nanmedian(r.sigma_px_drift / r.sigma_px)), hi=1.3)

    @functools.cache
    def motion(k: int):
        ds = lever(k)
        m = twoframe.estimate(ds)
        X = ds.camera.imu_T_cam
        Tw = ds.ground_truth.world_T_imu
        truth = (se3.inverse(X) @ se3.inverse(Tw[:-1]) @ Tw[1:] @ X)[m.frame]
        return m, truth

    def motion_scale(k: int) -> Measure:
        m, truth = motion(k)
        return threshold(len(m), float(np.sum(m.cam_t_cam[:, 2]) / np.sum(truth[:, 2, 3]) - 1), -0.002, 0.002)

    def motion_normalized(k: int) -> list[Measure]:
        m, truth = motion(k)
        sd = np.sqrt(np.diagonal(m.cov_theta_t, axis1=1, axis2=2))[:, 3:]
        robust = 1.4826 * np.median(np.abs((m.cam_t_cam - truth[:, :3, 3]) / sd), axis=0)
        return [threshold(len(m), float(x), 0.7, 1.5) for x in robust]

    @functools.cache
    def timing(seed: int) -> tuple[float, float, float, float]:
        ds = T.generate(T.override(T.load_scenario(T.SCENARIO.parent / "kitti03_like.toml"),
                                   trajectory__profile=T.PROFILE, trajectory__n_frames=570,
                                   camera__imu_t_cam_m=T.LEVER_ARM), seed=seed)
        gt = ds.ground_truth
        late = dataclasses.replace(ds, linear_velocity_imu=np.einsum(
            "fij,fj->fi", so3.exp(0.1 * gt.angular_velocity_imu), gt.linear_velocity_imu)
            + ds.linear_velocity_imu - gt.linear_velocity_imu)
        base, shifted = scale.diagnose(ds), scale.diagnose(late)
        return base.delta_s, base.delta_sd, shifted.delta_s, shifted.delta_sd

    def timing_z(k: int, which: str) -> Measure:
        rows = [timing(2 + i) for i in range(k)]
        if which == "base":
            value = np.mean([r[0] for r in rows]) / (np.mean([r[1] for r in rows]) / np.sqrt(k))
        else:
            value = np.mean([r[2] - r[0] + 0.1 for r in rows]) / (np.mean([r[3] for r in rows]) / np.sqrt(k))
        return threshold(570 * k, float(value), -3.0, 3.0)

    fine, inv, off = ("test_right_translation_is_fine", "test_inverted_translation_is_found_and_fixed",
                      "test_translation_off_by_a_metre")
    sfine, s2 = "test_velocity_scale_fine", "test_velocity_scale_two_percent_is_found"
    nm, dr = "test_noise_levels_are_measured", "test_pixel_drift_is_detected"
    mo, ti = "test_two_view_motion_matches_the_truth", "test_velocity_timing_is_measured_and_leaves_the_lever_arm"
    return [
        Case(fine, "chi2 of the given translation (2 dof)", "inside", lambda k: chi2(k, "fine", "given")),
        Case(fine, "chi2 of the inverse transform's", "above", lambda k: chi2(k, "fine", "inverted")),
        Case(inv, "chi2 of the inverse transform's (2 dof)", "inside",
             lambda k: chi2(k, "inverted", "inverted")),
        Case(inv, "chi2 of the given (planted) translation", "above", lambda k: chi2(k, "inverted", "given")),
        Case(off, "smaller chi2 of the two candidates", "above", lambda k: chi2(k, "off", "smaller")),
        Case(sfine, "(s - 1) / sd", "inside", lambda k: scale_z(k, 1.0)),
        Case(s2, "(s - 1.02) / sd, velocities x 1.02", "inside", lambda k: scale_z(k, 1.02)),
        Case(s2, "s(x 1.02) / s - 1.02", "inside", scale_ratio),
        Case(nm, "(sigma_v - 0.3) / se, 3 axes", "inside", lambda k: imu_z(k, "v")),
        Case(nm, "(sigma_w - 0.03) / se, 3 axes", "inside", lambda k: imu_z(k, "w")),
        Case(nm, "sigma_px / 0.5 - 1, 4 channels", "inside", px_ratio),
        Case(dr, "median sigma_px over 10 frames / frame to frame", "above", drift),
        Case(mo, "vision / truth distance - 1", "inside", motion_scale),
        Case(mo, "robust std of translation error / sd, 3 axes", "inside", motion_normalized),
        Case(ti, "delta / sd, no timing planted", "inside", lambda k: timing_z(k, "base")),
        Case(ti, "(delta shift + 0.1 s) / sd, -0.1 s planted", "inside", lambda k: timing_z(k, "shift")),
    ]
