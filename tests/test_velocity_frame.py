"""Level-frame (heading-only) velocities end to end: the maths and its Jacobian, every filter
variant's covariance against sampled errors, dead reckoning, simgen's level files and hills,
the velocity-frame doctor (simgen and the real files), and the options that choose the frame."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from simgen.generate import generate
from simgen.scenario import load_scenario, override
from simgen.errors import ScenarioError
from visslam.cli.main import main
from visslam.core import level, se3, so3
from visslam.diagnostics.velocity_frame import diagnose
from visslam.errors import ConfigError
from visslam.eval.metrics import ate
from visslam.filter import velocity_frame as vf
from visslam.filter.config import FilterConfig, load_config
from visslam.filter.noise import from_dataset
from visslam.filter.predict import dead_reckoning
from visslam.filter.run import flip_extrinsic, initial_pose, run_filter
from visslam.filter.slam import SlamFilter
from visslam.io.npz import load_dataset, save_dataset

DATA = Path(__file__).resolve().parent / "data"
HILLS = DATA / "hills_level.toml"  # a car on 2 m hills, level-frame velocities, 120 s
MC_HILLS = DATA / "mc_hills_level.toml"  # near-field loop on hills, level-frame velocities, 24 s
NAMES = ("ekf", "fej", "inekf", "ekf:inverse_depth", "fej:inverse_depth", "inekf:inverse_depth")

angles = st.floats(-np.pi, np.pi, allow_nan=False)
tilts = st.floats(-1.4, 1.4, allow_nan=False)  # pitch within 80 deg: the heading is defined
speeds = st.floats(-30.0, 30.0, allow_nan=False)


def rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    return level.rz(yaw) @ so3.exp([0.0, pitch, 0.0]) @ so3.exp([roll, 0.0, 0.0])


# --- the maths --------------------------------------------------------------------------------

@given(angles, tilts, angles, speeds, speeds, speeds)
def test_body_velocity_jacobian_matches_finite_differences(yaw, pitch, roll, vx, vy, vz):
    """d v_body / d phi for R exp(phi^), against central differences over random poses."""
    R, v = rotation(yaw, pitch, roll), np.array([vx, vy, vz])
    J = level.body_velocity_jacobian(R, v)
    h = 1e-6
    fd = np.stack([(level.body_velocity(R @ so3.exp(h * e), v) - level.body_velocity(R @ so3.exp(-h * e), v)) / (2 * h)
                   for e in np.eye(3)], axis=1)
    assert np.allclose(J, fd, atol=1e-6 * (1 + np.abs(v).max()) / np.cos(pitch) ** 2)
    v1, J1 = level.body_velocity_and_jacobian(R, v)  # the single-pose path of the batch's factors
    assert np.allclose(v1, level.body_velocity(R, v), atol=1e-12 * (1 + np.abs(v).max()))
    assert np.allclose(J1, J, atol=1e-12 * (1 + np.abs(J).max()))


@given(angles, tilts, angles, speeds, speeds, speeds, angles)
def test_level_frame_is_the_pose_without_roll_and_pitch(yaw, pitch, roll, vx, vy, vz, alpha):
    """v_body = R_tilt' v_level (with R = Rz(yaw) R_tilt), its inverse, and a turn about world z
    changes nothing (the Jacobian annihilates it: heading stays unobservable)."""
    R, v = rotation(yaw, pitch, roll), np.array([vx, vy, vz])
    tilt = so3.exp([0.0, pitch, 0.0]) @ so3.exp([roll, 0.0, 0.0])
    assert np.allclose(level.body_velocity(R, v), tilt.T @ v, atol=1e-9 * (1 + np.abs(v).max()))
    assert np.allclose(level.level_velocity(R, level.body_velocity(R, v)), v, atol=1e-9 * (1 + np.abs(v).max()))
    assert np.allclose(level.body_velocity(level.rz(alpha) @ R, v), level.body_velocity(R, v),
                       atol=1e-9 * (1 + np.abs(v).max()))
    assert np.allclose(level.body_velocity_jacobian(R, v) @ R.T @ [0.0, 0.0, 1.0], 0.0, atol=1e-8 * (1 + np.abs(v).max()))


def test_companion_the_jacobian_check_catches_a_missing_heading_term():
    """Without the yaw term (d v_body / d phi = v_body^ only) the finite differences disagree."""
    R, v = rotation(0.3, 0.2, -0.1), np.array([10.0, 0.5, 1.0])
    h = 1e-6
    fd = np.stack([(level.body_velocity(R @ so3.exp(h * e), v) - level.body_velocity(R @ so3.exp(-h * e), v)) / (2 * h)
                   for e in np.eye(3)], axis=1)
    assert np.abs(so3.hat(level.body_velocity(R, v)) - fd).max() > 1.0


def test_body_frame_is_the_seed_formulation_untouched():
    """"body" hands the measured twist and W through as the same objects and no Jacobian: the
    filter computes exactly what it did before the option existed."""
    T, u, W = se3.exp(np.arange(6) / 10.0), np.arange(6.0), np.diag(np.arange(1.0, 7.0))
    assert vf.body_twist("body", T, u) is u and vf.body_noise("body", T, W) is W
    assert vf.jacobian_function("body", u, 0.1) is None and vf.twist_jacobian("body", T, u) is None
    with pytest.raises(ConfigError, match="velocity_frame"):
        vf.body_twist("auto", T, u)  # "auto" is resolved before a filter runs


def test_level_noise_is_rotated_into_the_body_frame():
    T = np.eye(4)
    T[:3, :3] = rotation(0.4, 0.3, 0.2)
    iso = np.diag([0.1, 0.1, 0.1, 1e-4, 1e-4, 1e-4])
    assert vf.body_noise("level", T, iso) is iso  # C (s I) C' = s I: left exactly as it is
    W = np.diag([0.2, 0.05, 0.01, 1e-4, 2e-4, 3e-4])
    C = level.level_to_body(T[:3, :3])
    out = vf.body_noise("level", T, W)
    assert np.allclose(out[:3, :3], C @ W[:3, :3] @ C.T) and np.allclose(out[3:, 3:], W[3:, 3:])


# --- the filter -------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def hills_noiseless():
    sc = override(load_scenario(MC_HILLS), camera__noise_sigma_px=0.0, imu__noise_sigma_v=[0.0] * 3,
                  imu__noise_sigma_w=[0.0] * 3)
    return generate(sc, seed=7)


@pytest.fixture(scope="module")
def hills():
    return generate(load_scenario(MC_HILLS), seed=8)


def test_level_dead_reckoning_is_exact_on_noiseless_level_data(hills_noiseless):
    """simgen writes the level velocity of the pose each step starts from; the model inverts it."""
    gt = hills_noiseless.ground_truth
    assert gt.velocity_frame == "level"
    T = dead_reckoning(gt.world_T_imu[0], hills_noiseless.twists_imu, hills_noiseless.tau_s, "level")
    assert np.abs(T[:, :3, 3] - gt.world_T_imu[:, :3, 3]).max() < 1e-9
    T_body = dead_reckoning(gt.world_T_imu[0], hills_noiseless.twists_imu, hills_noiseless.tau_s)
    assert np.abs(T_body[:, 2, 3] - gt.world_T_imu[:, 2, 3]).max() > 0.5  # the wrong frame: metres of height


def config(dataset, name: str, **kw) -> FilterConfig:
    variant, _, chart = name.partition(":")
    return FilterConfig(noise=from_dataset(dataset), variant=variant, landmark_chart=chart or "cartesian", **kw)


def harness_errors(variant, state, dx):
    true = variant.correct(state, dx, state.P)
    return true.world_T_imu, variant.landmark_points(true)


def sampled_prediction_errors(flt, dataset, k0: int, steps: int, jacobian: bool, scale: float, n: int = 2000):
    """Errors of the predicted state against true states sampled from the filter's own P at
    frame k0 and moved by the exact level model for ``steps`` frames, and the covariances the
    variant reports for them (pose, landmarks), scaled."""
    var, s = flt.variant, flt.state
    P = s.P.copy()
    P[3:5, 3:5] += 0.05**2 * np.eye(2)  # a large roll/pitch uncertainty (before scaling): the tilt term dominates
    s = dataclasses.replace(s, P=P)
    pred = s
    for k in range(k0, k0 + steps):
        u, tau = dataset.twists_imu[k], float(dataset.tau_s[k])
        mu = pred.world_T_imu
        pred = var.predict(pred, vf.body_twist("level", mu, u), tau, np.zeros((6, 6)),
                           vf.jacobian_function("level", u, tau) if jacobian else None)
    rng = np.random.default_rng(0)
    L = np.linalg.cholesky(s.P + 1e-18 * np.eye(s.P.shape[0]))
    true = [harness_errors(var, s, scale * (L @ rng.normal(size=L.shape[0]))) for _ in range(n)]
    T = np.stack([t for t, _ in true])
    for k in range(k0, k0 + steps):  # the true motion: the level velocity at the true tilt
        u = dataset.twists_imu[k]
        u_body = np.concatenate([level.body_velocity(T[:, :3, :3], u[:3]), np.broadcast_to(u[3:], (n, 3))], axis=1)
        T = T @ se3.exp(float(dataset.tau_s[k]) * u_body)
    xi = se3.log(se3.inverse(pred.world_T_imu) @ T)
    e = np.stack([m for _, m in true]) - var.landmark_points(pred)
    return xi, e, var.pose_covariance(pred) * scale**2, var.landmark_covariances(pred) * scale**2


def covariance_mismatch(samples, P) -> float:
    """Largest ``|C - P|`` over the elements, each in units of ``sqrt(P_ii P_jj)`` (C the sample
    covariance of samples (n, d)): marginals and correlations, not the near-null directions a
    whitening would amplify (with W = 0 the tilt makes translation and rotation nearly collinear)."""
    C = np.cov(np.asarray(samples).T)
    s = np.sqrt(np.diag(P))
    return float(np.abs((C - P) / np.outer(s, s)).max())


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_level_prediction_covariance_reproduces_sampled_errors(hills, name):
    """Every variant's predicted covariance (its own error, converted to the harness's) is the
    covariance of the errors of true states moved by the level model: the tilt enters the
    position through D = J_r(tau u) tau U. Samples scaled into the linear regime (first order)."""
    flt = SlamFilter(hills, config(hills, name, velocity_frame="level"), initial_pose(hills))
    for k in range(40):
        flt.step(k)
    xi, e, P_pose, P_lm = sampled_prediction_errors(flt, hills, 39, 20, jacobian=True, scale=1e-3)
    assert covariance_mismatch(xi, P_pose) < 0.15  # a sample correlation spreads by ~ 1 / sqrt(2000) = 0.022
    for j in range(0, e.shape[1], max(1, e.shape[1] // 5)):
        assert covariance_mismatch(e[:, j], P_lm[j]) < 0.15, j


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ekf", "inekf:inverse_depth"])
def test_companion_prediction_without_the_tilt_jacobian_fails_the_check(hills, name):
    """The same check with U left out (the body-frame covariance beside a level mean): caught."""
    flt = SlamFilter(hills, config(hills, name, velocity_frame="level"), initial_pose(hills))
    for k in range(40):
        flt.step(k)
    xi, _, P_pose, _ = sampled_prediction_errors(flt, hills, 39, 20, jacobian=False, scale=1e-3, n=1000)
    assert covariance_mismatch(xi, P_pose) > 0.3  # twice the bound the model passes (1.0 ekf, 0.4 inekf)


@pytest.mark.slow
def test_slam_level_on_noiseless_level_data_stays_on_the_truth(hills_noiseless):
    gt = hills_noiseless.ground_truth
    for name in ("ekf", "inekf:inverse_depth"):
        r = run_filter(hills_noiseless, "slam", config(hills_noiseless, name, velocity_frame="level"))
        assert ate(r.world_T_imu, gt.world_T_imu).position_rmse_m < 1e-3, name
        assert r.info["velocity_frame"] == "level" and r.info["velocity_frame_used"] == "level"


def test_mapping_and_predict_use_the_velocity_frame(hills_noiseless):
    gt = hills_noiseless.ground_truth
    cfg = config(hills_noiseless, "inekf", velocity_frame="level")
    pred = run_filter(hills_noiseless, "predict", cfg)
    assert np.abs(pred.world_T_imu[:, :3, 3] - gt.world_T_imu[:, :3, 3]).max() < 1e-9
    assert np.all(np.isfinite(pred.pose_covariance))
    body = run_filter(hills_noiseless, "predict", dataclasses.replace(cfg, velocity_frame="body"))
    assert ate(body.world_T_imu, gt.world_T_imu).position_rmse_m > 0.3
    m = run_filter(hills_noiseless, "mapping", cfg)
    ok = m.landmark_initialized
    assert np.abs(m.m_world[ok] - gt.m_world[ok]).max() < 1e-6  # mapped from the exact level dead reckoning


# --- simgen -----------------------------------------------------------------------------------

def test_level_files_record_their_frame_and_measure_noise_in_it(tmp_path):
    ds = generate(load_scenario(MC_HILLS), seed=1)
    gt = ds.ground_truth
    # the truth is in the file's frame: measured = true + noise, key by key
    assert np.std(ds.linear_velocity_imu - gt.linear_velocity_imu) == pytest.approx(0.05, rel=0.1)
    # ... and it is the body twist of the poses seen from the level frame of the step's first pose
    T = gt.world_T_imu
    v_body = se3.log(se3.inverse(T[:-1]) @ T[1:])[:, :3] / np.diff(ds.timestamps_s)[:, None]
    assert np.allclose(level.body_velocity(T[:-1, :3, :3], gt.linear_velocity_imu[:-1]), v_body, atol=1e-9)
    back = load_dataset(save_dataset(ds, tmp_path / "level.npz"))
    assert back.ground_truth.velocity_frame == "level"
    with np.load(tmp_path / "level.npz") as f:
        assert str(f["gt_velocity_frame"]) == "level"


def test_body_files_keep_their_keys(tmp_path):
    """The default writes no velocity-frame key: today's files keep their bytes."""
    sc = override(load_scenario(MC_HILLS), imu__velocity_frame="body", trajectory__hill_amplitude_m=0.0)
    with np.load(save_dataset(generate(sc, seed=1), tmp_path / "body.npz")) as f:
        assert "gt_velocity_frame" not in f.files


def test_hills_pitch_the_vehicle_along_its_path():
    ds = generate(load_scenario(HILLS), seed=1)
    T = ds.ground_truth.world_T_imu
    assert 1.9 < T[:, 2, 3].max() <= 2.0 and -2.0 <= T[:, 2, 3].min() < -1.9
    pitch = np.degrees(np.arcsin(-T[:, 2, 0]))
    assert 6.5 < np.abs(pitch).max() < 7.5  # atan(2 pi 2 / 100)
    v_body = se3.log(se3.inverse(T[:-1]) @ T[1:])[:, :3]
    assert np.abs(v_body[:, 2]).max() < 1e-2 * np.abs(v_body[:, 0]).max()  # a ground vehicle: along its nose


def test_hills_refuse_what_they_cannot_model():
    sc = load_scenario(HILLS)
    with pytest.raises(ScenarioError, match="hill_amplitude_m"):
        override(sc, trajectory__kind="helix")
    with pytest.raises(ScenarioError, match="urban canyon"):
        override(sc, landmarks__urban_canyon=True)
    with pytest.raises(ScenarioError, match="velocity_frame"):
        override(sc, imu__velocity_frame="world")


# --- the doctor -------------------------------------------------------------------------------

DOCTOR_SEEDS = (1, 2, 3)


@pytest.mark.slow
@pytest.mark.parametrize("seed", DOCTOR_SEEDS)
def test_doctor_finds_level_velocities_on_hills_and_body_ones_too(seed):
    """Level-frame velocities planted on a hilly drive are found, and the same drive written in
    the body frame is called body (no false alarm); the slope is 1 and 0 within its interval."""
    sc = load_scenario(HILLS)
    lv = diagnose(generate(sc, seed=seed))
    assert lv.verdict == "level" and lv.slope_low < 1.0 < lv.slope_high, lv.summary()
    bd = diagnose(generate(override(sc, imu__velocity_frame="body"), seed=seed))
    assert bd.verdict == "body" and bd.slope_low < 0.0 < bd.slope_high, bd.summary()


@pytest.mark.slow
@pytest.mark.parametrize("seed", DOCTOR_SEEDS)
def test_doctor_cannot_tell_on_a_flat_drive(seed):
    """Level velocities on flat ground look like body ones: never a false "level"."""
    r = diagnose(generate(override(load_scenario(HILLS), trajectory__hill_amplitude_m=0.0), seed=seed))
    assert r.verdict == "inconclusive" and r.fix == ""
    line = r.describe()
    assert line.startswith("velocity frame: inconclusive (") and "\n" not in line and "auto runs body" in line


def test_doctor_needs_data():
    ds = generate(override(load_scenario(HILLS), trajectory__n_frames=20), seed=1)
    r = diagnose(ds)
    assert r.verdict == "inconclusive" and "too little data" in r.reason and "nan" not in r.describe()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["0027.npz", "03.npz"])
def test_doctor_on_the_real_files_is_not_a_false_level(real_data_dir, name):
    """Both real drives are flat for the attitudes at hand: the check says it cannot tell (their
    velocities are OXTS level-frame ones, so "body" would be wrong; "level" would be a guess)."""
    ds = load_dataset(real_data_dir / name)
    if name == "03.npz":
        ds = flip_extrinsic(ds)  # vision's pitch goes through the extrinsic: the doctor's own fix first
    r = diagnose(ds)
    assert r.verdict == "inconclusive", r.summary()


# --- options ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def hills_file(tmp_path_factory):
    return save_dataset(generate(load_scenario(HILLS), seed=1), tmp_path_factory.mktemp("vf") / "hills.npz")


@pytest.mark.slow
def test_run_auto_applies_the_doctors_verdict_and_says_so(hills_file, tmp_path, capsys):
    assert main(["run", str(hills_file), "--mode", "predict", "-q", "-o", str(tmp_path / "auto")]) == 0
    err, out = capsys.readouterr()[::-1]
    assert "velocity frame auto: level (doctor: level" in err
    assert "velocity_frame: auto: level" in out
    from visslam.io.results import load_result

    info = load_result(tmp_path / "auto" / "results.npz").info
    assert info["velocity_frame_used"] == "level" and info["velocity_frame"].startswith("auto: level")
    assert main(["run", str(hills_file), "--mode", "predict", "-q", "--velocity-frame", "body"]) == 0
    err, out = capsys.readouterr()[::-1]
    assert "velocity frame" not in err and "velocity_frame: body" in out
    ate_body = float(out.split("ATE position RMSE ")[1].split()[0])
    assert main(["run", str(hills_file), "--mode", "predict", "-q", "--velocity-frame", "level"]) == 0
    ate_level = float(capsys.readouterr().out.split("ATE position RMSE ")[1].split()[0])
    assert ate_level < 0.5 * ate_body


@pytest.mark.slow
def test_config_file_and_flag_precedence(hills_file, tmp_path, capsys):
    toml = tmp_path / "c.toml"
    toml.write_text('[filter]\nvelocity_frame = "body"\n')
    assert load_config(toml, FilterConfig()).velocity_frame == "body"
    assert main(["run", str(hills_file), "--mode", "predict", "-q", "--config", str(toml)]) == 0
    assert "velocity_frame: body" in capsys.readouterr().out
    assert main(["run", str(hills_file), "--mode", "predict", "-q", "--config", str(toml),
                 "--velocity-frame", "level"]) == 0
    assert "velocity_frame: level" in capsys.readouterr().out
    toml.write_text('[filter]\nvelocity_frame = "sideways"\n')
    assert main(["run", str(hills_file), "--mode", "predict", "-q", "--config", str(toml)]) == 2
    err = capsys.readouterr().err
    assert "velocity_frame" in err and "sideways" in err and "Traceback" not in err


@pytest.mark.slow
def test_doctor_cli_prints_the_velocity_frame_line(hills_file, capsys):
    assert main(["doctor", str(hills_file)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert any(ln.startswith("velocity frame: level (") and "--velocity-frame level" in ln for ln in lines)


@pytest.mark.slow
@given(angles, tilts, angles, st.floats(-20.0, 20.0, allow_nan=False), st.floats(-1.0, 1.0, allow_nan=False))
def test_step_error_is_the_first_order_motion_of_a_tilted_pose(yaw, pitch, roll, speed, yaw_rate):
    """One level step from ``mu exp(d^)`` lands at ``mu' exp(((Ad(exp(-tau u)) + D) d)^)`` to
    first order, D = J_r(tau u) tau U, for each axis of d (central differences)."""
    mu = np.eye(4)
    mu[:3, :3], mu[:3, 3] = rotation(yaw, pitch, roll), [3.0, -2.0, 1.0]
    u, tau, h = np.array([speed, 0.3, -0.5, 0.05, -0.04, yaw_rate]), 0.1, 1e-6
    F = se3.transition(vf.body_twist("level", mu, u), tau) + vf.step_error("level", mu, u, tau)

    def step(T):
        return T @ se3.exp(tau * vf.body_twist("level", T, u))

    for i, e in enumerate(np.eye(6)):
        fd = (se3.log(se3.inverse(step(mu)) @ step(mu @ se3.exp(h * e)))
              - se3.log(se3.inverse(step(mu)) @ step(mu @ se3.exp(-h * e)))) / (2 * h)
        assert np.allclose(F[:, i], fd, atol=1e-6 * (1 + abs(speed)) / np.cos(pitch) ** 2), i


def test_companion_the_step_check_needs_the_right_jacobian():
    """With D = tau U (no J_r) the same check fails: the level world velocity does not depend on
    the tilt, so the first-order tilt terms cancel and J_r - I is what is left."""
    mu = np.eye(4)
    mu[:3, :3] = rotation(0.3, 0.2, 0.1)
    u, tau, h = np.array([10.0, 0.3, -0.5, 0.05, -0.04, 0.6]), 0.1, 1e-6
    F = se3.transition(vf.body_twist("level", mu, u), tau) + tau * vf.twist_jacobian("level", mu, u)

    def step(T):
        return T @ se3.exp(tau * vf.body_twist("level", T, u))

    e = np.eye(6)[4]  # a pitch error
    fd = (se3.log(se3.inverse(step(mu)) @ step(mu @ se3.exp(h * e)))
          - se3.log(se3.inverse(step(mu)) @ step(mu @ se3.exp(-h * e)))) / (2 * h)
    tol = 1e-6 * (1 + 10.0) / np.cos(0.2) ** 2  # the tolerance the exact D passes with
    assert np.abs(F[:, 4] - fd).max() > 100 * tol
