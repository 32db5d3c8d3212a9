"""Robust and honest observations (issue 18 part 3): robust weights, validated landmark
initialization and per-observation noise, each a component chosen by name."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from visslam.core import se3
from visslam.core.stereo import StereoCamera, observe
from visslam.errors import ConfigError
from visslam.filter.config import FilterConfig, load_config
from visslam.filter.gate import (IDENTITY_WEIGHTS, ChiSquareGate, HuberWeights, StudentTWeights, robust_weights)
from visslam.filter.landmark_init import LandmarkInit
from visslam.filter.observation_noise import age_variance

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "loop_small.toml"
NIS = np.concatenate([np.linspace(0.0, 4.0, 41), np.geomspace(4.01, 1e6, 200)])


# --- weight functions --------------------------------------------------------------------
@pytest.mark.parametrize("k", [0.5, 1.345, 3.0, 10.0])
def test_huber_weight_is_one_within_its_threshold_then_k_over_e(k):
    w = HuberWeights(k).weights(NIS, 4)
    e = np.sqrt(NIS)
    assert np.all(w[e <= k] == 1.0)
    np.testing.assert_allclose(w[e > k], k / e[e > k], rtol=1e-12)
    assert np.all((w > 0) & (w <= 1)) and np.all(np.diff(w) <= 0)  # NIS is sorted: monotone decreasing
    assert w[-1] < w[np.searchsorted(e, k, side="right")]  # and strictly below 1 far out


@pytest.mark.parametrize("nu", [1.0, 3.0, 30.0])
def test_student_t_weight_decreases_and_caps_at_one(nu):
    w = StudentTWeights(nu).weights(NIS, 4)
    assert np.all((w > 0) & (w <= 1)) and np.all(np.diff(w) <= 0)
    assert np.all(w[NIS <= 4] == 1.0)  # (nu + d) / (nu + NIS) >= 1 there: capped
    big = NIS > 4
    np.testing.assert_allclose(w[big], (nu + 4) / (nu + NIS[big]), rtol=1e-12)


def test_student_t_tends_to_identity_as_nu_grows():
    dev = [np.max(1 - StudentTWeights(nu).weights(NIS[NIS < 100], 4)) for nu in (1e2, 1e4, 1e6, 1e9)]
    assert np.all(np.diff(dev) < 0) and dev[-1] < 1e-6


def test_robust_names_and_parameters_are_validated():
    assert robust_weights("none") is IDENTITY_WEIGHTS
    assert robust_weights("huber", huber_k=2.0) == HuberWeights(2.0)
    assert robust_weights("student-t", student_nu=4.0) == StudentTWeights(4.0)
    for options in ({"robust": "cauchy"}, {"robust": "huber", "huber_k": 0.0}, {"robust": "student-t", "student_nu": -1},
                    {"huber_k": "3"}, {"landmark_init": "lazy"}, {"observation_noise": "age", "age_step_px": [1, 2]},
                    {"observation_noise": "track"}, {"age_step_px": -0.1}):
        with pytest.raises(ConfigError):
            FilterConfig(**options)
    assert FilterConfig(age_step_px=0.2).age_step_px == (0.2,) * 4


def test_options_come_from_the_filter_table(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text('[filter]\nrobust = "student-t"\nstudent_nu = 4\nlandmark_init = "two-view"\n'
                 'observation_noise = "age"\nage_step_px = [0.2, 0.1, 0.2, 0.1]\n')
    c = load_config(p, FilterConfig())
    assert (c.robust, c.student_nu, c.landmark_init, c.observation_noise) == ("student-t", 4.0, "two-view", "age")
    assert c.robust_weights == StudentTWeights(4.0) and c.age_step_px == (0.2, 0.1, 0.2, 0.1)
    p.write_text('[filter]\nrobust = "huber"\nhuber_k = -2\n')
    with pytest.raises(ConfigError, match=f"{p}.*huber_k"):
        load_config(p, FilterConfig())


def test_age_variance_adds_a_step_per_frame():
    V = np.array([1.0, 0.25, 1.0, 0.25])
    out = age_variance(V, np.array([0, 1, 4]), (0.5, 0.0, 0.5, 0.0))
    np.testing.assert_allclose(out, [V, V + [0.25, 0, 0.25, 0], V + [1.0, 0, 1.0, 0]])


# --- the delayed agreement test on its own -----------------------------------------------
def camera():
    cam_T_imu = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1.0]])  # x forward -> z
    return StereoCamera(np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]), 0.5, se3.inverse(cam_T_imu))


def test_delayed_init_admits_an_agreeing_second_view_and_refuses_a_mismatch():
    cam, V = camera(), np.full(4, 1.0)
    rng = np.random.default_rng(0)
    m = np.column_stack([rng.uniform(8, 40, 50), rng.uniform(-5, 5, 50), rng.uniform(-2, 2, 50)])  # IMU frame 0
    u, tau = np.array([5.0, 0, 0, 0, 0, 0.05]), 0.1
    W = np.diag(np.square(tau * np.array([0.1, 0.05, 0.05, 0.005, 0.005, 0.005])))
    T1 = se3.exp(tau * u)  # the true motion: the measured twist exactly
    z0 = observe(cam, np.eye(4), m) + rng.normal(0, 1, (50, 4))
    z1 = observe(cam, T1, m) + rng.normal(0, 1, (50, 4))
    ids = np.arange(50)
    policy = LandmarkInit("delayed", cam, ChiSquareGate.from_probability(0.999), V, 1.0, 50)
    assert not np.any(policy.admit(0, ids, z0))  # first views are held
    policy.after_predict(u, tau, W)
    bad = z1.copy()
    bad[:25, [0, 2]] += 15.0  # half of them matched another feature, 15 px off
    admit = policy.admit(1, ids, bad)
    assert not np.any(admit[:25]) and np.count_nonzero(admit[25:]) >= 24
    # a refused pair holds the newest view: the mismatch is refused again, the next good one admitted
    policy.after_predict(u, tau, W)
    z2 = observe(cam, T1 @ T1, m) + rng.normal(0, 1, (50, 4))
    again = policy.admit(2, ids[:25], z2[:25])
    assert not np.any(again)  # the held mismatch and the good third view disagree
    policy.after_predict(u, tau, W)
    z3 = observe(cam, T1 @ T1 @ T1, m) + rng.normal(0, 1, (50, 4))
    assert np.count_nonzero(policy.admit(3, ids[:25], z3[:25])) >= 24  # two good views agree
    assert LandmarkInit("immediate", cam, ChiSquareGate(9.0), V, 1.0, 50).admit(0, ids, z0).all()


# --- the whole filter: a mismatched first observation never enters the map ---------------
@pytest.fixture(scope="module")
def corrupted():
    return corrupt(seed=4)


def corrupt(seed: int):
    """loop_small (80 frames, no outliers) with the first observation of every 4th column of
    three or more observations replaced by a mismatch (another feature 25 px away, disparity
    doubled); the mismatched columns and the first frame of each column."""
    from simgen.generate import generate
    from simgen.scenario import load_scenario, override
    from visslam.io.dataset import Observations

    ds = generate(override(load_scenario(SCENARIO), trajectory__n_frames=80), seed=seed)
    o = ds.observations
    first_row = np.full(o.n_landmarks, -1)
    first_row[o.landmark[::-1]] = np.arange(len(o))[::-1]
    counts = np.bincount(o.landmark, minlength=o.n_landmarks)
    bad_cols = np.flatnonzero(counts >= 3)[::4]
    z = o.z_px.copy()
    rows = first_row[bad_cols]
    d = z[rows, 0] - z[rows, 2]
    z[rows, 0] += 25.0
    z[rows, 1] -= 10.0
    z[rows, 3] -= 10.0
    z[rows, 2] = z[rows, 0] - 2.0 * d
    obs = Observations.from_arrays(o.frame, o.landmark, z, o.n_frames, o.n_landmarks)
    first_frame = np.full(o.n_landmarks, -1)
    first_frame[o.landmark[::-1]] = o.frame[::-1]
    return replace(ds, observations=obs), bad_cols, first_frame, counts


@pytest.fixture(scope="module")
def runs(corrupted):
    from visslam.filter.noise import from_dataset
    from visslam.filter.run import run_filter

    ds = corrupted[0]
    out = {li: run_filter(ds, "slam", FilterConfig(noise=from_dataset(ds), landmark_init=li))
           for li in ("two-view", "delayed")}
    # the course's rule (with the track policy split, the mismatch's landmark is mostly ended by
    # the next two rejections and the column's next landmark mapped instead: keep shows the rule)
    out["immediate"] = run_filter(ds, "slam", FilterConfig(noise=from_dataset(ds), landmark_init="immediate",
                                                            track_policy="keep"))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("policy", ["two-view", "delayed"])
def test_a_mismatched_first_observation_never_enters_the_map(corrupted, runs, policy):
    ds, bad, first, counts = corrupted
    r = runs[policy]
    mapped = r.landmark_initialized[bad]
    assert np.count_nonzero(mapped) >= 0.9 * bad.size  # the rest of the track is mapped
    assert np.all(r.landmark_init_frame[bad][mapped] > first[bad][mapped])  # never from the mismatch
    err = np.linalg.norm(r.m_world - ds.ground_truth.m_world, axis=1)
    good = r.landmark_initialized & ~np.isin(np.arange(err.size), bad)
    assert np.nanmax(err[bad][mapped]) < 10 * np.nanmax(err[good]) + 1.0


@pytest.mark.slow
def test_agreeing_first_observations_enter(corrupted, runs):
    ds, bad, first, counts = corrupted
    clean = np.setdiff1d(np.flatnonzero(counts >= 2), bad)
    two, delayed = runs["two-view"], runs["delayed"]
    assert np.mean(two.landmark_init_frame[clean] == first[clean]) > 0.98  # from the first view, kept
    assert np.mean(delayed.landmark_init_frame[clean] == first[clean] + 1) > 0.95  # one frame later
    assert np.all(two.landmark_initialized[counts == 1] == False)  # noqa: E712 (a lone view is never confirmed)


@pytest.mark.slow
def test_companion_immediate_init_maps_the_mismatches(corrupted, runs):
    """The same check on the course's rule fails: most mismatched columns are mapped from the
    mismatch, far from their point (so the tests above can fail)."""
    ds, bad, first, counts = corrupted
    r = runs["immediate"]
    from_mismatch = r.landmark_init_frame[bad] == first[bad]
    assert np.mean(from_mismatch) > 0.5
    err = np.linalg.norm(r.m_world - ds.ground_truth.m_world, axis=1)
    assert np.nanmedian(err[bad][from_mismatch]) > 10 * np.nanmedian(err[r.landmark_initialized])


def tail_share(result, truth) -> float:
    """Share of the mapped landmarks whose NEES exceeds the chi-square (3) 99 % quantile (1 %
    expected when consistent; the pooled ANEES of ~100 landmarks correlated through the pose is
    too noisy for a single run, the tail is not)."""
    from visslam.eval import consistency as C

    lm = C.landmark_nees(result.m_world, truth.m_world, result.landmark_covariance, result.landmark_initialized)
    return C.pooled_test(lm, 3, "landmark", 0.01).tail_fraction


@pytest.mark.slow
@pytest.mark.parametrize("policy", ["two-view", "delayed"])
def test_validated_init_leaves_no_landmark_tail(corrupted, runs, policy):
    """Seed 4: two-view 2.3 %, delayed 0 % of ~90 landmarks above q99 (seeds 5-7: 0 %); a
    consistent filter exceeds 6 % with probability 2e-4. The companion below: 21-23 % (seeds 4-7)."""
    assert tail_share(runs[policy], corrupted[0].ground_truth) < 0.06


@pytest.mark.slow
def test_companion_the_course_rule_has_the_tail(corrupted, runs):
    assert tail_share(runs["immediate"], corrupted[0].ground_truth) > 0.15


def test_the_flags_reach_the_config_and_bad_values_name_the_flag():
    from types import SimpleNamespace

    from visslam.cli.main import build_parser
    from visslam.cli.run import build_config

    args = build_parser().parse_args(["run", "x.npz", "--robust", "huber", "--huber-k", "2", "--landmark-init",
                                      "delayed", "--observation-noise", "age", "--age-step-px", "0.1,0.2,0.1,0.2"])
    c = build_config(args, SimpleNamespace(noise=None))
    assert (c.robust, c.huber_k, c.landmark_init, c.observation_noise, c.age_step_px) == \
        ("huber", 2.0, "delayed", "age", (0.1, 0.2, 0.1, 0.2))
    assert build_config(build_parser().parse_args(["run", "x.npz"]), SimpleNamespace(noise=None)).landmark_init == "two-view"
    bad = build_parser().parse_args(["run", "x.npz", "--age-step-px", "1,2"])
    with pytest.raises(ConfigError, match="^--age-step-px: "):
        build_config(bad, SimpleNamespace(noise=None))


def _prediction(rng, L=5):
    from visslam.filter.measurement import MeasurementPrediction

    H = rng.normal(size=(L, 3, 6))
    return MeasurementPrediction(np.zeros((L, 3)), H, slice(0, 6), None, None, np.array([1.0, 0.5, 1.0]))


def test_weights_scale_the_noise_in_the_update():
    """Huber beyond every NIS is the Gaussian update exactly; a Student-t weight shrinks an
    outlier's pull; the update with weights w equals the Gaussian update with R / w."""
    from visslam.filter.update import gated_update

    rng = np.random.default_rng(1)
    A = rng.normal(size=(6, 6))
    P = A @ A.T + np.eye(6)
    pred = _prediction(rng)
    r = rng.normal(size=(5, 3))
    r[0] *= 30.0  # one outlier
    gate, zero = ChiSquareGate(float("inf")), np.zeros(5)
    dx0, P0, out = gated_update(P, pred, r, zero, gate)
    dx1, P1, _ = gated_update(P, pred, r, zero, gate, robust=HuberWeights(1e5))
    np.testing.assert_array_equal(dx0, dx1)
    np.testing.assert_array_equal(P0, P1)
    t = StudentTWeights(3.0)
    dxt, Pt, _ = gated_update(P, pred, r, zero, gate, robust=t, nis_dof=3)
    w = t.weights(out.nis, 3)
    assert w[0] < 0.1 and np.all(w[1:] > w[0])
    dxr, Pr, _ = gated_update(P, pred.with_noise(np.broadcast_to(pred.R, (5, 3)) / w[:, None]), r, zero, gate)
    np.testing.assert_allclose(dxt, dxr, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(Pt, Pr, rtol=1e-10, atol=1e-12)
    assert np.linalg.norm(dxt) < np.linalg.norm(dx0)  # the outlier pulls less
