"""Sizing cases of the tests on generated datasets: one noisy loop through the filter
(tests/test_filter_statistics.py), simgen's noise and tracks, and the KITTI-like preset."""

from __future__ import annotations

import functools
import sys
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2, norm

from tests.sizing import Case, Measure, chi2_sigma_measure, threshold


def loop_cases() -> list[Case]:
    """Twice the runs: the test's dataset (seed 11) pooled with the next seed's."""
    from tests import test_filter_statistics as T
    from visslam.filter.config import FilterConfig
    from visslam.filter.noise import from_dataset
    from visslam.filter.run import run_filter

    dataset = functools.cache(T.noisy_loop_dataset)

    def seeds(k: int) -> list[int]:
        return [T.SEED + i for i in range(k)]

    @functools.cache
    def slam_and_dr(seed: int, sigma_scale: float) -> tuple[float, float, NDArray]:
        ds = dataset(seed)
        noise = from_dataset(ds)
        dr = T.position_rmse(run_filter(ds, "predict", FilterConfig(noise=noise)), ds.ground_truth)
        scaled = noise.with_overrides({"sigma_pixel": sigma_scale * np.asarray(noise.sigma_pixel)}, "sizing")
        slam = run_filter(ds, "slam", FilterConfig(noise=scaled))
        return T.position_rmse(slam, ds.ground_truth), dr, np.asarray(slam.nis)

    def ratio(k: int, sigma_scale: float) -> Measure:
        r = [slam_and_dr(s, sigma_scale) for s in seeds(k)]  # RMSE over the k datasets (of equal length)
        slam, dr = np.sqrt(np.mean([x[0] ** 2 for x in r])), np.sqrt(np.mean([x[1] ** 2 for x in r]))
        return threshold(k, slam / dr, hi=0.5)

    def nis_mean(k: int) -> Measure:
        nis = np.concatenate([slam_and_dr(s, 1.0)[2] for s in seeds(k)])
        return threshold(nis.size, nis.mean(), 3.0, 5.0)

    @functools.cache
    def mapping_nees(seed: int, scale: float) -> NDArray:
        return T.mapping_landmark_nees(dataset(seed), scale)

    @functools.cache
    def cautious_nis(seed: int) -> NDArray:
        ds = dataset(seed)
        noise = from_dataset(ds)
        noise = replace(noise, sigma_pixel=tuple(np.sqrt(10.0) * np.asarray(noise.sigma_pixel)))
        return np.asarray(run_filter(ds, "mapping", FilterConfig(noise=noise, poses="truth")).nis)

    def rate(k: int, scale: float) -> Measure:
        q = np.concatenate([mapping_nees(s, scale) for s in seeds(k)])
        inside = float(np.mean(q <= chi2.ppf(T.P_3SIGMA, 3)))
        return threshold(q.size, inside, T.P_3SIGMA - T.RATE_TOLERANCE, 1.0, hi_is_a_limit=True)

    def cautious(k: int) -> Measure:
        nis = np.concatenate([cautious_nis(s) for s in seeds(k)])
        return threshold(nis.size, nis.mean(), hi=1.0)

    slam = "test_slam_position_error_clearly_below_dead_reckoning"
    ratio_text = "position RMSE slam / dead reckoning"
    return [
        Case(slam, ratio_text, "inside", lambda k: ratio(k, 1.0)),
        Case(slam, "NIS mean", "inside", nis_mean),
        Case("test_companion_broken_filters_fail_the_slam_check[0.1]", ratio_text, "outside",
             lambda k: ratio(k, 0.1)),
        Case("test_companion_broken_filters_fail_the_slam_check[100.0]", ratio_text, "outside",
             lambda k: ratio(k, 100.0)),
        Case("test_mapping_with_true_poses_landmarks_inside_3_sigma", "share inside 3 sigma", "inside",
             lambda k: rate(k, 1.0)),
        Case("test_companion_overconfident_pixel_noise_fails_the_rate", "share inside 3 sigma", "outside",
             lambda k: rate(k, 0.1)),
        Case("test_companion_overcautious_pixel_noise_is_visible_too", "NIS mean", "inside", cautious),
    ]


def accuracy_cases() -> list[Case]:
    """tests/test_filter_accuracy.py; twice the runs: seeds 1-8 instead of 1-4 (a family)."""
    from tests import test_filter_accuracy as A
    from simgen.generate import generate
    from simgen.scenario import load_scenario, override
    from visslam.eval.metrics import ate
    from visslam.filter.config import FilterConfig
    from visslam.filter.noise import from_dataset
    from visslam.filter.predict import dead_reckoning
    from visslam.filter.run import run_filter

    @functools.cache
    def ratio(seed: int, standard: bool) -> float:
        ds = generate(override(load_scenario(A.KITTI03), trajectory__n_frames=A.N_FRAMES), seed=seed)
        gt = ds.ground_truth
        dr = ate(dead_reckoning(gt.world_T_imu[0], ds.twists_imu, ds.tau_s), gt.world_T_imu).position_rmse_m
        cfg = (FilterConfig(noise=from_dataset(ds), variant="ekf", landmark_chart="cartesian") if standard
               else FilterConfig(noise=from_dataset(ds)))
        return ate(run_filter(ds, "slam", cfg).world_T_imu, gt.world_T_imu).position_rmse_m / dr

    def seeds(k: int) -> list[int]:
        return [A.SEEDS[0] + i for i in range(k * len(A.SEEDS))]

    def default(k: int) -> list[Measure]:
        return [threshold(1, ratio(s, False), hi=A.BOUND) for s in seeds(k)]

    def standard_fails(k: int) -> Measure:
        return threshold(len(seeds(k)), float(np.mean([ratio(s, True) for s in seeds(k)])), hi=A.BOUND)

    return [Case("test_default_filter_beats_dead_reckoning_threefold_on_every_seed",
                 "ATE slam / dead reckoning (400 frames)", "inside", default),
            Case("test_companion_the_standard_ekf_fails_the_same_bound", "mean ATE ratio of the course EKF",
                 "outside", standard_fails)]


def simgen_cases() -> list[Case]:
    """Twice the runs: the test's seed pooled with the next one (noise), seeds 0 and 1 (tracks)."""
    from simgen.scenario import TracksConfig
    from tests import test_simgen_noise as N
    from tests import test_simgen_tracks as TR

    @functools.cache
    def pixel(k: int) -> NDArray:
        return np.concatenate([N.pixel_dataset_and_residuals(N.PIXEL_SEED + i)[1] for i in range(k)])

    @functools.cache
    def imu(k: int):
        data = [N.imu_scenario_and_dataset(N.IMU_SEED + i) for i in range(k)]
        return (data[0][0], np.concatenate([N.imu_white_noise(d) for _, d in data]),
                np.concatenate([N.bias_walk_steps(d) for _, d in data]))

    def pixel_chi2(k: int, factor: float, p: float) -> list[Measure]:
        r = pixel(k)
        return [chi2_sigma_measure(r[:, c], factor * N.SIGMA_PX[c], p) for c in range(4)]

    def pixel_mean(k: int) -> list[Measure]:
        r = pixel(k)
        z = np.mean(r, axis=0) / np.asarray(N.SIGMA_PX) * np.sqrt(len(r))
        return [threshold(len(r), z[c], -4.0, 4.0) for c in range(4)]

    def pixel_corr(k: int) -> Measure:
        r = pixel(k)
        return Measure(len(r), np.corrcoef(r.T)[np.triu_indices(4, 1)] * np.sqrt(len(r)), -4.0, 4.0, False)

    def imu_chi2(k: int, factor: float, p: float, walk: bool) -> list[Measure]:
        s, white, steps = imu(k)
        if walk:
            return [chi2_sigma_measure(steps[:, a], factor * s.imu.bias_walk_w[a], p) for a in range(3)]
        sigma = list(s.imu.noise_sigma_v) + list(s.imu.noise_sigma_w)
        return [chi2_sigma_measure(white[:, a], factor * sigma[a], p) for a in range(6)]

    @functools.cache
    def lengths(k: int, variation: float) -> NDArray:
        cfg = TracksConfig(dropout_probability=0.1, dropout_variation=variation)
        return np.concatenate([TR.lengths(cfg, seed=i) for i in range(k)])

    z3, z6 = float(norm.isf(0.5e-3)), float(norm.isf(0.5e-6))  # |z| of a two-sided p of 1e-3 and 1e-6

    def geometric(k: int, variation: float, p: float, bound: float) -> Measure:
        x = lengths(k, variation)
        z = (x.mean() - 1 / p) / np.sqrt((1 - p) / p**2 / x.size)  # as TR.geometric_p
        return threshold(x.size, z, -bound, bound)

    def summary(k: int, variation: float, statistic, lo: float = -np.inf, hi: float = np.inf) -> Measure:
        x = lengths(k, variation)
        return threshold(x.size, statistic(x), lo, hi)

    px = "test_pixel_noise_matches_each_channel_sigma"
    im = "test_imu_noise_and_bias_walk_match_their_parameters"
    wrong = "test_chi_square_check_rejects_a_wrong_sigma"
    geo, var = "test_constant_dropout_gives_geometric_lengths", "test_dropout_variation_gives_a_heavier_tail"

    def cv(x: NDArray) -> float:
        return float(np.std(x) / np.mean(x))

    return [
        Case(px, "mean (r / sigma)^2, p > 1e-3, 4 channels", "inside", lambda k: pixel_chi2(k, 1.0, 1e-3)),
        Case(px, "mean / (sigma / sqrt n), 4 channels", "inside", pixel_mean),
        Case(px, "correlation x sqrt n, 6 pairs", "inside", pixel_corr),
        Case(wrong, "sigma x 1.08: p < 1e-6, 4 channels", "outside", lambda k: pixel_chi2(k, 1.08, 1e-6)),
        Case(wrong, "sigma / 1.08: p < 1e-6, 4 channels", "outside", lambda k: pixel_chi2(k, 1 / 1.08, 1e-6)),
        Case(im, "twist noise: p > 1e-3, 6 axes", "inside", lambda k: imu_chi2(k, 1.0, 1e-3, False)),
        Case(im, "twist sigma x 1.1: p < 1e-6, 6 axes", "outside", lambda k: imu_chi2(k, 1.1, 1e-6, False)),
        Case(im, "bias walk: p > 1e-3, 3 axes", "inside", lambda k: imu_chi2(k, 1.0, 1e-3, True)),
        Case(im, "bias walk x 1.1: p < 1e-6, 3 axes", "outside", lambda k: imu_chi2(k, 1.1, 1e-6, True)),
        Case(geo, "z of the mean length, p = 0.1", "inside", lambda k: geometric(k, 0.0, 0.1, z3)),
        Case(geo, "coefficient of variation", "inside", lambda k: summary(k, 0.0, cv, hi=1.05)),
        Case(geo, "z of the mean length, p = 0.11", "outside", lambda k: geometric(k, 0.0, 0.11, z6)),
        Case(geo, "z of the mean length, p = 0.09", "outside", lambda k: geometric(k, 0.0, 0.09, z6)),
        Case(var, "coefficient of variation", "inside", lambda k: summary(k, 0.8, cv, lo=1.3)),
        Case(var, "share of lengths >= 50", "inside",
             lambda k: summary(k, 0.8, lambda x: np.mean(x >= 50), lo=10 * 0.9**49)),
        Case(var, "mean length", "inside", lambda k: summary(k, 0.8, np.mean, lo=1.2 / 0.1)),
        Case(var, "z of the mean length, p = 0.1", "outside", lambda k: geometric(k, 0.8, 0.1, z6)),
    ]


def preset_cases() -> list[Case]:
    """tests/test_simgen_presets.py: kitti03_like against the real 03.npz. One dataset, so no runs
    to double: the 2x columns show the preset with the next seed instead."""
    from simgen.generate import generate
    from simgen.scenario import load_scenario
    from tests import test_simgen_presets as T
    from visslam.io.npz import load_dataset

    if not (T.REAL / "03.npz").is_file():
        print(f"sizing: {T.REAL / '03.npz'} not found, the preset rows are left out", file=sys.stderr)
        return []

    @functools.cache
    def stats(k: int) -> tuple[dict, dict]:
        sc = load_scenario(T.ROOT / "scenarios" / "kitti03_like.toml")
        return T.stats(load_dataset(T.REAL / "03.npz")), T.stats(generate(sc, seed=sc.seed + k - 1))

    def compare(k: int, key: str, how: str, lo: float, hi: float) -> Measure:
        real, synth = stats(k)
        value = {"rel": synth[key] / real[key] - 1.0, "diff": synth[key] - real[key],
                 "ratio": synth[key] / real[key]}[how]
        return threshold(1, value, lo, hi)

    test = "test_kitti03_like_matches_the_real_03"
    rows = [(key, "synthetic / real - 1", "rel", -tol, tol)
            for key, tol in [("M", 0.1), ("obs_per_frame", 0.1), ("track_mean", 0.15), ("disparity_median", 0.15),
                             ("dv_median", 0.15), ("dt_median", 0.01), ("speed", 0.05)]]
    rows += [("track_median", "synthetic - real", "diff", -3.0, 3.0),
             ("track_max", "synthetic / real", "ratio", 0.8, np.inf),
             ("disparity_nonpositive", "synthetic / real", "ratio", 0.5, 2.0)]
    return [Case(test, f"{key}: {text}", "inside", functools.partial(compare, key=key, how=how, lo=lo, hi=hi))
            for key, text, how, lo, hi in rows]
