"""IMU errors beyond white noise and calibration errors in simgen (issue 17, parts 2 and 3), each
off by default: stored as specified, recorded in the truth keys, recovered from them; each with a
companion showing the check fails when the error is absent or recorded wrong.

- ``[imu] bias_correlation_time_s``: the bias walk as a first-order Gauss-Markov process;
- ``[imu] angular_velocity_scale``: a gyro scale factor;
- ``[imu] time_offset_s``: the IMU's clock off the images (the twist of ``t_k + offset``);
- ``[imu] velocity_direction_offset_s``: the velocity in the body frame of a later time, what the
  doctor's velocity timing measures.

Statistical checks use fixed seeds; their margins are stated beside them in units of the
statistic's own standard error.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from simgen import noise
from simgen.generate import STREAMS, generate, streams
from simgen.scenario import load_scenario, noiseless, override
from visslam.core import se3
from visslam.diagnostics import scale
from visslam.errors import DatasetError
from visslam.io.npz import load_dataset, save_dataset

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
LOOP = override(load_scenario(SCENARIOS / "loop_small.toml"), trajectory__n_frames=200)
HELIX = noiseless(override(load_scenario(SCENARIOS / "aerial_3d.toml"), trajectory__n_frames=300))


def hat(u):
    """(4, 4) se(3) matrix of a twist (6,), written out here so the oracle is not the package's."""
    v, w = u[:3], u[3:]
    return np.array([[0, -w[2], w[1], v[0]], [w[2], 0, -w[0], v[1]], [-w[1], w[0], 0, v[2]], [0, 0, 0, 0]])


def twists(ds):
    return np.concatenate([ds.ground_truth.linear_velocity_imu, ds.ground_truth.angular_velocity_imu], axis=1)


# --- defaults: the files keep their bytes ---------------------------------------------------------------------

# sha256 of `simgen generate` output on main before these options (commit 8a53601), seeds of the scenarios
DEFAULT_SHA256 = {
    ("loop_small", "A"): "1a080d104dce607f6c9131e664541f98ed1f227a0c553d8418af2620a533faad",
    ("loop_small", "B"): "87d076be8d1642dd9cea85f95f851c419134ecc142d3ecd1a972401935452039",
    ("kitti03_like", "A"): "55337c6bf20124c78fef2529e63daa9e71eaeb89f5c23b103125fc0989572eea",
    ("kitti03_like", "B"): "17d77c48c4d03ccdc7f7973d89b772c643788da859db4bf1bddb949c1cd59500",
}


@pytest.mark.slow
@pytest.mark.parametrize("name", ["loop_small", "kitti03_like"])
def test_default_files_are_byte_identical(name, tmp_path):
    sc = load_scenario(SCENARIOS / f"{name}.toml")
    for fmt in ("A", "B"):
        path = save_dataset(generate(sc, format=fmt), tmp_path / f"{fmt}.npz", format=fmt, layout=sc.output.layout)
        assert hashlib.sha256(path.read_bytes()).hexdigest() == DEFAULT_SHA256[(name, fmt)], (name, fmt)


def test_new_streams_leave_the_old_ones_alone():
    """Streams are SeedSequence children by index: those appended keep the first seven as they were."""
    old = ("map", "trajectory", "motion", "pixel", "tracks", "outliers", "bias")
    assert STREAMS[: len(old)] == old
    own = streams(11)
    for name, child in zip(old, np.random.SeedSequence(11).spawn(len(old))):
        assert own[name].random() == np.random.default_rng(child).random()


# --- Gauss-Markov bias -----------------------------------------------------------------------------------------

Q_W, T_GM, TAU = 0.002, 2.0, 0.1  # rad/s/sqrt(s), s, s


def gm_bias(T: float, n: int = 20000, seed: int = 3):
    sc = override(LOOP, imu__bias_walk_v=[0.05] * 3, imu__bias_walk_w=[Q_W] * 3, imu__bias_correlation_time_s=T)
    return noise.imu_bias(sc.imu, np.append(np.full(n - 1, TAU), 0.0), np.random.default_rng(seed))


def gm_statistics(b):
    """Sample std per axis over the series and the lag-1 autocorrelation, pooled over the axes."""
    x = b - b.mean(axis=0)
    return x.std(axis=0), float(np.sum(x[1:] * x[:-1]) / np.sum(x[:-1] ** 2))


def test_gauss_markov_bias_has_the_stationary_std_and_correlation():
    """20000 steps of 0.1 s = 1000 correlation times: per axis ~500 independent stretches, so the std's
    relative standard error is ~1/sqrt(2 * 500) = 3 %, pooled over the 3 gyro axes the mean's ~1.8 %; the
    bound 6 % is > 3 of them. The lag-1 correlation's standard error is ~sqrt((1 - phi^2) / 60000) = 0.0013;
    the bound 0.006 is > 4 of them."""
    b = gm_bias(T_GM)
    std, rho = gm_statistics(b[:, 3:])
    stationary = Q_W * np.sqrt(T_GM / 2)
    assert abs(std.mean() / stationary - 1) < 0.06
    assert abs(rho - np.exp(-TAU / T_GM)) < 0.006
    std_v, _ = gm_statistics(b[:, :3])
    assert abs(std_v.mean() / (0.05 * np.sqrt(T_GM / 2)) - 1) < 0.06


def test_companion_random_walk_fails_the_gauss_markov_check():
    """Correlation time 0 (today's random walk of the same intensity): the series wanders far beyond the
    stationary std (its spread over 2000 s is ~ q sqrt(2000 / 6) = 18 times the Gauss-Markov one)."""
    std, rho = gm_statistics(gm_bias(0.0)[:, 3:])
    assert std.mean() / (Q_W * np.sqrt(T_GM / 2)) > 3
    assert rho > 0.99  # not exp(-tau / T) = 0.951


def test_gauss_markov_bias_is_written_and_read_back(tmp_path):
    sc = override(noiseless(LOOP), imu__bias_walk_w=[Q_W] * 3, imu__bias_correlation_time_s=T_GM)
    ds = generate(sc, seed=2)
    gt = ds.ground_truth
    np.testing.assert_allclose(ds.angular_velocity_imu - gt.angular_velocity_imu, gt.bias_angular_velocity, atol=1e-15)
    loaded = load_dataset(save_dataset(ds, tmp_path / "gm.npz"))
    assert loaded.ground_truth.bias_correlation_time_s == T_GM
    np.testing.assert_array_equal(loaded.ground_truth.bias_angular_velocity, gt.bias_angular_velocity)
    plain = load_dataset(save_dataset(generate(override(sc, imu__bias_correlation_time_s=0.0), seed=2),
                                      tmp_path / "rw.npz"))
    assert plain.ground_truth.bias_correlation_time_s == 0.0  # absent key: the random walk


# --- gyro scale ------------------------------------------------------------------------------------------------

def test_gyro_scale_is_stored_and_recovered(tmp_path):
    plain = generate(LOOP, seed=4)
    ds = generate(override(LOOP, imu__angular_velocity_scale=1.03), seed=4)
    gt = ds.ground_truth
    np.testing.assert_array_equal(gt.angular_velocity_imu, plain.ground_truth.angular_velocity_imu)
    # measured = s w + bias + noise with the plain file's noise draws
    np.testing.assert_allclose(ds.angular_velocity_imu - 1.03 * gt.angular_velocity_imu,
                               plain.angular_velocity_imu - plain.ground_truth.angular_velocity_imu, atol=1e-15)
    np.testing.assert_array_equal(ds.linear_velocity_imu, plain.linear_velocity_imu)
    loaded = load_dataset(save_dataset(ds, tmp_path / "g.npz"))
    s = loaded.ground_truth.angular_velocity_scale
    assert s == 1.03
    w, m = loaded.ground_truth.angular_velocity_imu, loaded.angular_velocity_imu
    fitted = float(np.sum(w * m) / np.sum(w * w))  # least squares of measured on true
    assert abs(fitted - s) < 0.005  # yaw rates to 0.6 rad/s against 0.005 rad/s noise: sd ~0.0007
    # companion: the plain file fits 1 and has no key
    w0, m0 = plain.ground_truth.angular_velocity_imu, plain.angular_velocity_imu
    assert abs(float(np.sum(w0 * m0) / np.sum(w0 * w0)) - 1.0) < 0.005 and abs(fitted - 1.0) > 0.02
    with np.load(save_dataset(plain, tmp_path / "p.npz"), allow_pickle=False) as z:
        assert "gt_angular_velocity_scale" not in z.files


# --- time offset -----------------------------------------------------------------------------------------------

def model_pose(T, t, s):
    """The course motion model's pose at time s: T_j expm((s - t_j) u_j^) (oracle written here)."""
    j = int(np.clip(np.searchsorted(t, s, side="right") - 1, 0, len(t) - 2))
    u = se3.log(se3.inverse(T[j]) @ T[j + 1]) / (t[j + 1] - t[j])
    return T[j] @ expm((s - t[j]) * hat(u))


def fitted_offset(ds):
    """Least squares of (measured - true twist) on the true twist's central-difference derivative."""
    u, t = twists(ds), ds.timestamps_s
    du = (u[2:] - u[:-2]) / (t[2:] - t[:-2])[:, None]
    r = (ds.twists_imu - u)[1:-1]
    return float(np.sum(du[1:-1] * r[1:-1]) / np.sum(du[1:-1] ** 2))


@pytest.mark.slow
@pytest.mark.parametrize("offset", [0.05, -0.05])
def test_time_offset_twists_are_the_model_twists_of_the_shifted_times(offset, tmp_path):
    """Noiseless helix: column k carries the model pose at t_k + offset to that at t_(k+1) + offset, and the
    offset fitted from measured - true twists is the stored one (the fit's first-order error is 0.1 %)."""
    ds = generate(override(HELIX, imu__time_offset_s=offset), seed=1)
    T, t = ds.ground_truth.world_T_imu, ds.timestamps_s
    for k in (0, 1, 57, 150, len(t) - 2):
        A, B = model_pose(T, t, t[k] + offset), model_pose(T, t, t[k + 1] + offset)
        np.testing.assert_allclose(A @ expm((t[k + 1] - t[k]) * hat(ds.twists_imu[k])), B, atol=1e-9)
    loaded = load_dataset(save_dataset(ds, tmp_path / "o.npz"))
    assert loaded.ground_truth.time_offset_s == offset
    assert abs(fitted_offset(loaded) - offset) < 0.02 * abs(offset)


def test_companion_without_time_offset_fits_zero_and_the_shifted_check_fails():
    ds = generate(HELIX, seed=1)
    assert ds.ground_truth.time_offset_s == 0.0 and abs(fitted_offset(ds)) < 1e-3
    T, t, k = ds.ground_truth.world_T_imu, ds.timestamps_s, 57
    A, B = model_pose(T, t, t[k] + 0.05), model_pose(T, t, t[k + 1] + 0.05)
    assert not np.allclose(A @ expm((t[k + 1] - t[k]) * hat(ds.twists_imu[k])), B, atol=1e-6)


# the doctor's velocity timing needs changes of speed and turns (tests/test_doctor_checks.py's drive)
PROFILE = [[0, 2, 0], [5, 8, 0], [8, 8, 0.3], [14, 3, 0.3], [18, 3, -0.3], [24, 10, -0.3], [27, 10, 0], [32, 1, 0],
           [35, 6, 0.4], [40, 6, 0.4], [44, 12, 0], [50, 4, -0.4], [56, 4, -0.4], [60, 9, 0]]


def doctor_timing(**imu):
    sc = override(load_scenario(SCENARIOS / "kitti03_like.toml"), trajectory__profile=PROFILE,
                  trajectory__n_frames=570, camera__imu_t_cam_m=[1.2, -0.35, 0.7],
                  **{f"imu__{k}": v for k, v in imu.items()})
    return scale.diagnose(generate(sc, seed=2))


@pytest.fixture(scope="module")
def timing_none():
    return doctor_timing()


@pytest.mark.slow
def test_doctor_timing_says_zero_without_an_offset(timing_none):
    r = timing_none
    assert np.isfinite(r.delta_s) and abs(r.delta_s) < 3 * r.delta_sd  # measured 0.021 +- 0.018


@pytest.mark.slow
@pytest.mark.parametrize("d", [0.05, -0.05])
def test_doctor_timing_recovers_the_velocity_direction_offset(timing_none, d):
    """Measured +0.070 for +0.05 and -0.030 for -0.05 (sd ~0.018 s): within 3 sd of d. The discriminating
    check is the paired one (same seeds, so the same noise draws): the timing moves by d within 0.01 s;
    without the offset it moves by 0 and a clock offset does not move it either (companion below)."""
    r = doctor_timing(velocity_direction_offset_s=d)
    assert abs(r.delta_s - d) < 3 * r.delta_sd
    assert abs(r.delta_s - timing_none.delta_s - d) < 0.01
    assert r.verdict == "fine"


@pytest.mark.slow
def test_doctor_timing_does_not_see_a_clock_offset(timing_none):
    """A clock offset shifts the whole twist; a car's body velocity stays forward, so the doctor's timing
    (a rotation of the velocity's direction) stays where it was: 0.019 against 0.021 s, and the paired
    check above fails for it. Documented in docs/scenarios.md: `velocity_direction_offset_s` plants what
    the doctor measures."""
    r = doctor_timing(time_offset_s=0.05)
    moved = r.delta_s - timing_none.delta_s
    assert abs(moved) < 0.01 and not abs(moved - 0.05) < 0.01


def test_velocity_direction_offset_is_stored_and_read_back(tmp_path):
    """Noiseless loop: v_file = R(t)' R(t + d) v, to first order exp(-d w^) v (the doctor's model)."""
    ds = generate(override(noiseless(LOOP), imu__velocity_direction_offset_s=0.05), seed=1)
    gt = ds.ground_truth
    v, w = gt.linear_velocity_imu, gt.angular_velocity_imu
    first_order = v - 0.05 * np.cross(w, v)
    np.testing.assert_allclose(ds.linear_velocity_imu[:-1], first_order[:-1], atol=0.01)  # 2nd order (d w)^2 v / 2 = 0.003 m/s at 0.6 rad/s, 6 m/s
    assert np.abs(ds.linear_velocity_imu - v).max() > 0.1  # companion: the offset shows (w v d = 0.18 m/s)
    np.testing.assert_array_equal(ds.angular_velocity_imu, w)
    loaded = load_dataset(save_dataset(ds, tmp_path / "d.npz"))
    assert loaded.ground_truth.velocity_direction_offset_s == 0.05


# --- the reader ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("key, value, says", [
    ("gt_angular_velocity_scale", np.array(0.0), "> 0"),
    ("gt_time_offset_s", np.array(np.nan), "finite"),
    ("gt_velocity_direction_offset_s", np.array(np.inf), "finite"),
    ("gt_bias_correlation_time_s", np.array(-1.0), ">= 0"),
    ("gt_time_offset_s", np.zeros(3), "shape"),
])
def test_bad_imu_truth_is_refused_naming_the_key(tmp_path, key, value, says):
    path = save_dataset(generate(LOOP, seed=1), tmp_path / "p.npz")
    with np.load(path, allow_pickle=False) as z:
        members = {k: z[k] for k in z.files}
    members[key] = value
    np.savez(path, **members)
    with pytest.raises(DatasetError, match=f"{key}.*{says}") as info:
        load_dataset(path)
    assert "\n" not in str(info.value)


# --- calibration errors ----------------------------------------------------------------------------------------

CALIB = dict(camera__calibration_sigma_focal_px=4.0, camera__calibration_sigma_principal_px=2.0,
             camera__calibration_sigma_baseline_m=0.01, camera__calibration_sigma_rotation_rad=0.005,
             camera__calibration_sigma_translation_m=0.02)
SIGMAS = dict(focal=4.0, principal=2.0, baseline=0.01, rotation=0.005, translation=0.02)


def calibration_errors(cam_cfg, seeds=range(300)):
    """Stored minus true calibration over many seeds, drawn as generate() draws them (its stream)."""
    from simgen.generate import stereo_camera, stored_camera

    true = stereo_camera(cam_cfg)
    out = {k: [] for k in SIGMAS}
    for seed in seeds:
        st = stored_camera(true, cam_cfg, "B", streams(seed)["calibration"])
        out["focal"] += [st.K[0, 0] - true.K[0, 0], st.K[1, 1] - true.K[1, 1]]
        out["principal"] += [st.K[0, 2] - true.K[0, 2], st.K[1, 2] - true.K[1, 2]]
        out["baseline"].append(st.baseline_m - true.baseline_m)
        dR = st.imu_T_cam[:3, :3] @ true.imu_T_cam[:3, :3].T
        out["rotation"] += list(Rotation.from_matrix(dR).as_rotvec())
        out["translation"] += list(st.imu_T_cam[:3, 3] - true.imu_T_cam[:3, 3])
    return {k: np.array(v) for k, v in out.items()}


def test_stored_calibration_has_the_asked_sigmas():
    """300 seeds: 300 to 900 samples per error, the sample std's relative standard error 1/sqrt(2n) is 2.4 % to
    4.1 %; the bound 15 % is >= 3.6 of them. The means are 0 within 4 standard errors."""
    err = calibration_errors(override(LOOP, **CALIB).camera)
    for k, sigma in SIGMAS.items():
        e = err[k]
        assert abs(e.std() / sigma - 1) < 0.15, k
        assert abs(e.mean()) < 4 * sigma / np.sqrt(e.size), k


def test_companion_wrong_sigma_and_no_error_fail_the_check():
    err = calibration_errors(override(LOOP, **{**CALIB, "camera__calibration_sigma_focal_px": 8.0}).camera)
    assert not abs(err["focal"].std() / SIGMAS["focal"] - 1) < 0.15
    none = calibration_errors(LOOP.camera, seeds=range(5))
    assert all(np.all(v == 0) for v in none.values())


@pytest.mark.parametrize("fmt", ["A", "B"])
def test_perturbed_calibration_is_stored_with_the_truth_and_the_quirks(fmt, tmp_path):
    """The file stores the perturbed K, b and extrinsic (the quirks applied on the perturbed one), the truth
    keys hold the true rig, and the observations are those of the true rig (the unperturbed file's)."""
    from simgen.generate import stereo_camera, stored_extrinsic

    quirks = dict(camera__invert_stored_translation=True, camera__stored_translation_offset_m=[0.1, 0.0, 0.0])
    sc = override(LOOP, **CALIB, **quirks)
    ds = generate(sc, seed=6, format=fmt)
    plain = generate(override(LOOP, **quirks), seed=6, format=fmt)
    true = stereo_camera(sc.camera)
    np.testing.assert_array_equal(ds.observations.z_px, plain.observations.z_px)
    np.testing.assert_array_equal(ds.twists_imu, plain.twists_imu)
    loaded = load_dataset(save_dataset(ds, tmp_path / "c.npz", format=fmt))
    gt = loaded.ground_truth
    np.testing.assert_array_equal(gt.K, true.K)
    assert gt.baseline_m == true.baseline_m
    np.testing.assert_allclose(gt.imu_T_cam, true.imu_T_cam, atol=1e-12)
    cam = loaded.camera
    assert not np.array_equal(cam.K, true.K) and cam.baseline_m != true.baseline_m
    # undo the quirks on the stored extrinsic: the perturbed one, a small rotation and shift off the truth
    perturbed = calibration_errors_one(sc.camera, 6)
    np.testing.assert_allclose(cam.imu_T_cam, stored_extrinsic(perturbed, sc.camera, fmt), atol=1e-9)
    angle = np.linalg.norm(Rotation.from_matrix(perturbed[:3, :3] @ true.imu_T_cam[:3, :3].T).as_rotvec())
    assert 0 < angle < 5 * 0.005 * np.sqrt(3)
    assert 0 < np.linalg.norm(perturbed[:3, 3] - true.imu_T_cam[:3, 3]) < 5 * 0.02 * np.sqrt(3)


def calibration_errors_one(cam_cfg, seed):
    from simgen.calibration import perturbed_camera
    from simgen.generate import stereo_camera

    return np.array(perturbed_camera(stereo_camera(cam_cfg), cam_cfg, streams(seed)["calibration"]).imu_T_cam)


def test_companion_without_calibration_errors_no_truth_keys(tmp_path):
    with np.load(save_dataset(generate(LOOP, seed=6), tmp_path / "p.npz"), allow_pickle=False) as z:
        assert not {"gt_K", "gt_baseline_m", "gt_imu_T_cam"} & set(z.files)
    only_b = generate(override(LOOP, camera__calibration_sigma_baseline_m=0.01), seed=6)
    assert only_b.ground_truth.K is None and only_b.ground_truth.imu_T_cam is None
    assert only_b.ground_truth.baseline_m == 0.6 != only_b.camera.baseline_m


@pytest.mark.parametrize("key, value, says", [
    ("gt_K", np.array([[500.0, 1.0, 300], [0, 500, 200], [0, 0, 1]]), "skew"),
    ("gt_K", np.array([[-500.0, 0, 300], [0, 500, 200], [0, 0, 1]]), "> 0"),
    ("gt_baseline_m", np.array(0.0), "> 0"),
])
def test_bad_calibration_truth_is_refused_naming_the_key(tmp_path, key, value, says):
    path = save_dataset(generate(override(LOOP, **CALIB), seed=1), tmp_path / "p.npz")
    with np.load(path, allow_pickle=False) as z:
        members = {k: z[k] for k in z.files}
    members[key] = value
    np.savez(path, **members)
    with pytest.raises(DatasetError, match=f"{key}.*{says}"):
        load_dataset(path)


def test_calibration_sigma_too_large_is_refused():
    from simgen.errors import ScenarioError

    with pytest.raises(ScenarioError, match="calibration_sigma_baseline_m"):
        override(LOOP, camera__calibration_sigma_baseline_m=0.1)


# --- repeated frames -------------------------------------------------------------------------------------------

def test_repeated_pairs_are_isolated_with_the_asked_share():
    """100000 pairs at f = 0.082 (0027.npz's share): ~8200 repeats, the share's standard error ~0.0008 (the
    chain's no-repeat-after-repeat makes it smaller than binomial's 0.0009); bound 0.004 is > 4 of them.
    The gaps are 1 + Geometric(q): mean 1/f = 12.2, std sqrt(1 - q)/q = 10.6 (0027.npz: 11.8, 10.1);
    their standard errors ~0.12 and ~0.15, bounds 0.6 and 0.8."""
    from simgen.repeats import repeated_pairs

    f, n = 0.082, 100_001
    r = repeated_pairs(n, f, np.random.default_rng(4))
    gaps = np.diff(r)
    q = f / (1 - f)
    assert abs(r.size / (n - 1) - f) < 0.004
    assert gaps.min() == 2  # isolated, as on both real files
    assert abs(gaps.mean() - 1 / f) < 0.6 and abs(gaps.std() - np.sqrt(1 - q) / q) < 0.8
    # companion: independent pairs of the same share have repeats in a row, which the real files never have
    bern = np.flatnonzero(np.random.default_rng(4).random(n - 1) < f)
    assert np.diff(bern).min() == 1


@pytest.fixture(scope="module")
def repeated_loop():
    sc = override(load_scenario(SCENARIOS / "loop_small.toml"), camera__repeated_frame_fraction=0.15)
    return generate(sc, seed=3), generate(override(sc, camera__repeated_frame_fraction=0.0), seed=3)


def test_repeated_frames_repeat_the_previous_pixels_exactly(repeated_loop, tmp_path):
    ds, plain = repeated_loop
    rep = ds.ground_truth.repeated_frames
    obs, z = ds.observations, ds.observations.z_px
    np.testing.assert_array_equal(obs.frame, plain.observations.frame)
    key = {(int(f), int(c)): i for i, (f, c) in enumerate(zip(obs.frame, obs.landmark))}
    n_shared = n_new = 0
    for r in rep:
        for i in np.flatnonzero(obs.frame == r):
            j = key.get((int(r) - 1, int(obs.landmark[i])))
            if j is None:  # a new column at r: its own noisy pixels, those of the plain file
                np.testing.assert_array_equal(z[i], plain.observations.z_px[i])
                n_new += 1
            else:
                np.testing.assert_array_equal(z[i], z[j])
                n_shared += 1
    assert n_shared > 1000 and n_new > 20
    untouched = ~np.isin(obs.frame, rep)
    np.testing.assert_array_equal(z[untouched], plain.observations.z_px[untouched])
    loaded = load_dataset(save_dataset(ds, tmp_path / "r.npz"))
    np.testing.assert_array_equal(loaded.ground_truth.repeated_frames, rep)


def test_doctor_finds_the_repeated_frames(repeated_loop):
    """The doctor's line lists exactly the planted pairs; the count is 0.15 of 399 pairs within 30 %
    (the count's sd is ~6 of 60: > 3 sd)."""
    from visslam.diagnostics import repeats

    ds, plain = repeated_loop
    rep = ds.ground_truth.repeated_frames
    r = repeats.diagnose(ds)
    assert r.verdict == "found" and np.array_equal(r.frames + 1, rep)
    assert abs(rep.size / 399 - 0.15) < 0.3 * 0.15
    assert "repeated frames: found" in r.describe()
    # companion: without the option nothing is found and no truth key is written
    none = repeats.diagnose(plain)
    assert none.verdict == "none" and plain.ground_truth.repeated_frames is None


@pytest.mark.parametrize("value, says", [(np.array([0, 5]), r"\[1, 399\]"), (np.array([5, 400]), r"\[1, 399\]"),
                                         (np.array([9, 5]), "increasing"), (np.array([1.5]), "integer")])
def test_bad_repeated_frames_truth_is_refused(repeated_loop, tmp_path, value, says):
    path = save_dataset(repeated_loop[0], tmp_path / "p.npz")
    with np.load(path, allow_pickle=False) as z:
        members = {k: z[k] for k in z.files}
    members["gt_repeated_frames"] = value
    np.savez(path, **members)
    with pytest.raises(DatasetError, match=f"gt_repeated_frames.*{says}"):
        load_dataset(path)


def test_gauss_markov_bias_beyond_the_bias_range_is_refused():
    """A stationary std above the constant bias's range would write a file the reader refuses."""
    from simgen.errors import ScenarioError

    with pytest.raises(ScenarioError, match="bias_correlation_time_s.*stationary std"):
        override(LOOP, imu__bias_walk_w=[10.0, 0.0, 0.0], imu__bias_correlation_time_s=1e6)
    override(LOOP, imu__bias_walk_w=[10.0, 0.0, 0.0])  # companion: the random walk of that intensity is allowed
