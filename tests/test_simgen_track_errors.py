"""simgen's ``[track_errors]`` (simgen.track_errors) and its fit (simgen.fit_tracks): off by default
and byte-identical then; each component, measured from the stored noise-free pixels, does what its
field says (each with a companion on a wrong model); the truth keys round-trip and are checked; the
fit recovers known parameters and says "no drift, no jumps" of an i.i.d. file."""

from __future__ import annotations

import hashlib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from simgen.fit_tracks import fit_track_errors
from simgen.generate import STREAMS, generate
from simgen.scenario import TrackErrorsConfig, load_scenario, override
from simgen.track_errors import ar1_along, segment_cumsum, track_errors, track_order
from visslam.errors import DatasetError
from visslam.eval.pixel_errors import pixel_errors
from visslam.io.npz import load_dataset, save_dataset

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios"

# sha256 of the files main (8a53601, before [track_errors]) wrote for these presets with their own
# seeds: `save_dataset(generate(sc, format=F), path, format=F)`, kitti03_like cut to 300 frames.
DEFAULT_DIGESTS = {
    ("loop_small", "A"): "1a080d104dce607f6c9131e664541f98ed1f227a0c553d8418af2620a533faad",
    ("loop_small", "B"): "87d076be8d1642dd9cea85f95f851c419134ecc142d3ecd1a972401935452039",
    ("kitti03_like", "A"): "f523c1a50fd3d92ce8df9d52e63e9fe50a55ce76a3f062fe42687b38ce0d2709",
    ("kitti03_like", "B"): "89f26ddb5af172433aef934a84ed68d32ab00e3cdb63c82ce01a687a23e82547",
}


def scenario(name: str = "kitti03_like", n: int | None = None, **track_errors):
    changes = {f"track_errors__{k}": v for k, v in track_errors.items()}
    if n is not None:
        changes["trajectory__n_frames"] = n
    return override(load_scenario(SCEN / f"{name}.toml"), camera__noise_sigma_px=0.0,
                    camera__outlier_fraction=0.0, **changes)


def errors_by_track(d):
    """Errors ``z - z_true`` (P, 4) sorted by column then frame, and their ages."""
    o = d.observations
    order, age = track_order(o.frame, o.landmark)
    return (o.z_px - d.ground_truth.z_px)[order], age, d.ground_truth.jumped[order]


def lagged(age, L=1):
    """Row indices i (sorted order) whose row i + L is the same track L frames later."""
    i = np.arange(age.size - L)
    return i[age[i + L] == age[i] + L]


# ------------------------------------------------------------------ off = today's files


@pytest.mark.parametrize("name,fmt", sorted(DEFAULT_DIGESTS))
def test_defaults_are_byte_identical_to_the_files_before_the_model(name, fmt, tmp_path):
    sc = load_scenario(SCEN / f"{name}.toml")
    if name == "kitti03_like":
        sc = override(sc, trajectory__n_frames=300)
    assert not sc.track_errors.active
    path = save_dataset(generate(sc, format=fmt), tmp_path / "d.npz", format=fmt)
    assert hashlib.sha256(path.read_bytes()).hexdigest() == DEFAULT_DIGESTS[name, fmt]
    with np.load(path, allow_pickle=False) as z:
        assert not {"gt_features", "gt_jumped"} & set(z.files)


@pytest.mark.slow
def test_explicit_zero_model_is_off_and_the_stream_comes_after_the_old_ones(tmp_path):
    sc = load_scenario(SCEN / "loop_small.toml")
    zero = override(sc, track_errors__white_sigma_px=0.0, track_errors__drift_step_px=0.0,
                    track_errors__jump_rate_per_frame=0.0, track_errors__white_dof=3.0)
    a = save_dataset(generate(sc), tmp_path / "a.npz")
    b = save_dataset(generate(zero), tmp_path / "b.npz")
    np.testing.assert_array_equal(load_dataset(a).observations.z_px, load_dataset(b).observations.z_px)
    with np.load(b, allow_pickle=False) as z:
        assert "gt_features" not in z.files  # off: no truth key either
    assert STREAMS[:7] == ("map", "trajectory", "motion", "pixel", "tracks", "outliers", "bias")
    assert STREAMS.index("track_errors") > STREAMS.index("render_texture")  # render's children 7, 8 kept


@pytest.mark.slow
def test_same_seed_same_file_and_another_seed_another(tmp_path):
    sc = scenario("loop_small", white_sigma_px=0.5, drift_step_px=0.2, jump_rate_per_frame=0.01)
    a = save_dataset(generate(sc, seed=4), tmp_path / "a.npz", layout="sparse")
    b = save_dataset(generate(sc, seed=4), tmp_path / "b.npz", layout="sparse")
    c = save_dataset(generate(sc, seed=5), tmp_path / "c.npz", layout="sparse")
    assert a.read_bytes() == b.read_bytes() != c.read_bytes()


def test_the_model_changes_only_the_pixels():
    base = generate(scenario("loop_small"))
    on = generate(scenario("loop_small", white_sigma_px=0.5, drift_step_px=0.2, jump_rate_per_frame=0.01))
    np.testing.assert_array_equal(base.observations.frame, on.observations.frame)
    np.testing.assert_array_equal(base.observations.landmark, on.observations.landmark)
    np.testing.assert_array_equal(base.linear_velocity_imu, on.linear_velocity_imu)
    np.testing.assert_array_equal(base.observations.z_px, on.ground_truth.z_px)  # noise-free: the pixels before
    assert not np.array_equal(base.observations.z_px, on.observations.z_px)


# ------------------------------------------------------------------ truth keys


@pytest.mark.slow
@pytest.mark.parametrize("layout", ["dense", "sparse"])
def test_true_pixels_and_jump_flags_round_trip(layout, tmp_path):
    d = generate(scenario("loop_small", drift_step_px=0.2, jump_rate_per_frame=0.02))
    path = save_dataset(d, tmp_path / "d.npz", layout=layout)
    with np.load(path, allow_pickle=False) as z:
        assert ({"gt_features", "gt_jumped"} if layout == "dense" else {"gt_obs_features", "gt_obs_jumped"}) <= set(z.files)
    back = load_dataset(path).ground_truth
    np.testing.assert_array_equal(back.z_px, d.ground_truth.z_px)
    np.testing.assert_array_equal(back.jumped, d.ground_truth.jumped)
    assert back.jumped.any() and not back.jumped.all()
    e = pixel_errors(load_dataset(path))
    assert e.extrinsic == "stored pixels"
    np.testing.assert_allclose(e.error_px, d.observations.z_px - d.ground_truth.z_px, atol=0)


@pytest.mark.parametrize("key,value,message", [
    ("gt_obs_features", lambda P: np.zeros((3, P)), "'gt_obs_features': shape"),
    ("gt_obs_features", lambda P: np.full((4, P), np.nan), "'gt_obs_features': has non-finite"),
    ("gt_obs_jumped", lambda P: np.zeros(P), "'gt_obs_jumped': dtype float64, expected bool"),
    ("gt_obs_jumped", lambda P: np.zeros(P + 1, bool), "'gt_obs_jumped': shape"),
])
def test_bad_sparse_truth_keys_are_refused_naming_the_key(key, value, message, tmp_path):
    d = generate(scenario("loop_small", n=60, drift_step_px=0.2))
    path = save_dataset(d, tmp_path / "d.npz", layout="sparse")
    with np.load(path, allow_pickle=False) as z:
        members = {k: z[k] for k in z.files}
    members[key] = value(len(d.observations))
    bad = tmp_path / "bad.npz"
    np.savez(bad, **members)
    with pytest.raises(DatasetError, match=message):
        load_dataset(bad)


@pytest.mark.parametrize("key,value,message", [
    ("gt_features", lambda M, N: np.zeros((4, M, N + 1)), "'gt_features': shape"),
    ("gt_features", lambda M, N: np.full((4, M, N), np.inf), "'gt_features': has non-finite"),
    ("gt_jumped", lambda M, N: np.zeros((M, N), np.int8), "'gt_jumped': dtype int8, expected bool"),
])
def test_bad_dense_truth_keys_are_refused_naming_the_key(key, value, message, tmp_path):
    d = generate(scenario("loop_small", n=60, drift_step_px=0.2))
    path = save_dataset(d, tmp_path / "d.npz")
    with np.load(path, allow_pickle=False) as z:
        members = {k: z[k] for k in z.files}
    members[key] = value(d.n_landmarks, d.n_frames)
    bad = tmp_path / "bad.npz"
    np.savez(bad, **members)
    with pytest.raises(DatasetError, match=message):
        load_dataset(bad)


# ------------------------------------------------------------------ each component, from the truth


@pytest.mark.slow
def test_random_walk_drift_starts_at_zero_and_its_variance_grows_with_age():
    """drift_step 0.3 px/frame, drift_ar 1: Var e(a) = 0.09 a, steps of std 0.3, lag-1 autocorrelation
    of e high. Companion: the same numbers for an i.i.d. white part of the same size say 'no drift'."""
    e, age, _ = errors_by_track(generate(scenario(drift_step_px=0.3)))
    assert np.all(e[age == 0] == 0.0)
    for a in (1, 5, 10):
        assert np.var(e[age == a, 0]) == pytest.approx(0.09 * a, rel=0.12)  # >= 900 tracks per age
    i = lagged(age)
    assert np.std(e[i + 1] - e[i]) == pytest.approx(0.3, rel=0.03)
    w, wage, _ = errors_by_track(generate(scenario(white_sigma_px=0.3)))
    assert np.var(w[wage == 10, 0]) == pytest.approx(np.var(w[wage == 1, 0]), rel=0.12)  # flat: no growth
    j = lagged(wage)
    old = i[age[i] > 3]
    assert abs(np.corrcoef(w[j, 0], w[j + 1, 0])[0, 1]) < 0.05
    assert np.corrcoef(e[old, 0], e[old + 1, 0])[0, 1] > 0.8


@pytest.mark.slow
def test_ar1_drift_levels_off_at_its_stationary_spread():
    """drift_ar 0.8: Var e(a) -> 0.09 / (1 - 0.64) = 0.25 and the lag-1 autocorrelation of e at age >= 15
    is 0.8; a random walk (the wrong model) has neither."""
    e, age, _ = errors_by_track(generate(scenario(drift_step_px=0.3, drift_ar=0.8)))
    old = age >= 15
    assert np.var(e[old, 0]) == pytest.approx(0.25, rel=0.12)
    i = lagged(age)
    i = i[age[i] >= 15]
    assert np.corrcoef(e[i, 0], e[i + 1, 0])[0, 1] == pytest.approx(0.8, abs=0.04)
    rw, rage, _ = errors_by_track(generate(scenario(drift_step_px=0.3)))
    assert np.var(rw[rage >= 15, 0]) > 2 * 0.25


def test_ar1_recursion_matches_a_loop():
    age = np.array([0, 1, 2, 3, 0, 1, 0])
    step = np.arange(7.0)[:, None] * np.ones((1, 4))
    d = ar1_along(step, age, 0.5)
    want = [0, 1, 0.5 * 1 + 2, 0.5 * 2.5 + 3, 0, 5, 0]
    np.testing.assert_allclose(d[:, 0], want)
    np.testing.assert_allclose(ar1_along(step, age, 1.0)[:, 0], [0, 1, 3, 6, 0, 5, 0])
    np.testing.assert_allclose(segment_cumsum(np.ones(7), age), [1, 2, 3, 4, 1, 2, 1])


@pytest.mark.slow
def test_student_t_white_part_has_its_tails():
    """white_dof 5: each channel's excess kurtosis is 6 / (5 - 4) = 6 (sample values near it with
    65000 draws: the estimator of a dof-5 t is noisy, checked to > 3); a Gaussian white part has ~0."""
    e, age, _ = errors_by_track(generate(scenario(white_sigma_px=0.5, white_dof=5.0)))
    g, _, _ = errors_by_track(generate(scenario(white_sigma_px=0.5)))
    kt = stats.kurtosis(e[:, 0])
    assert kt > 3.0 and abs(stats.kurtosis(g[:, 0])) < 0.1
    # the scale: the t's MAD is scale * t.ppf(0.75, 5)
    assert np.median(np.abs(e[:, 0])) == pytest.approx(0.5 * stats.t.ppf(0.75, 5), rel=0.03)


@pytest.mark.slow
def test_jump_hazard_grows_with_age_as_declared():
    """rate 0.01, growth 1: h(a) = 0.01 a. Measured from gt_jumped (the first jumped row of a track
    is where it jumped); per age with >= 2000 observations at risk. Companion: growth 0 is flat."""
    def hazard(**kw):
        _, age, jumped = errors_by_track(generate(scenario(**kw)))
        prev = np.zeros_like(jumped)
        prev[1:] = jumped[:-1] & (age[1:] > 0)
        at_risk = ~prev
        new = jumped & at_risk
        return {a: new[at_risk & (age == a)].mean() for a in (1, 3, 6)}

    h = hazard(jump_rate_per_frame=0.01, jump_rate_growth=1.0)
    for a, p in h.items():
        assert p == pytest.approx(0.01 * a, rel=0.3), (a, p)
    flat = hazard(jump_rate_per_frame=0.01)
    assert flat[6] < 0.02 < h[6]


@pytest.mark.slow
def test_a_jump_is_a_step_kept_for_the_rest_of_the_track():
    """Left steps at jumps are >= jump_min_px long, mean jump_min + jump_scale; uR moves with uL up to
    the disparity change, vR with vL exactly; after the jump the offset stays (no drift, no white)."""
    e, age, jumped = errors_by_track(generate(scenario(jump_rate_per_frame=0.02, jump_min_px=4.0, jump_scale_px=6.0,
                                                       jump_disparity_sigma_px=1.5)))
    i = lagged(age)
    d = e[i + 1] - e[i]
    at = np.any(np.abs(d) > 1e-9, axis=1)  # the restarted cumulative sum leaves ~1e-14 elsewhere
    length = np.hypot(d[at, 0], d[at, 1])
    assert length.min() >= 4.0 - 1e-9 and np.mean(length) == pytest.approx(10.0, rel=0.1)
    np.testing.assert_allclose(d[at, 3], d[at, 1], atol=1e-9)
    assert np.std(d[at, 0] - d[at, 2]) == pytest.approx(1.5, rel=0.15)
    assert np.all(jumped[i + 1][at]) and np.all(np.abs(e[~jumped]) < 1e-9)  # flagged, and the rest is exact
    assert np.all(jumped[i + 1][jumped[i]])  # once jumped, stays jumped


@pytest.mark.slow
def test_left_right_correlation_as_declared():
    """lr_correlation [0.6, 0.98] for the white part and the drift steps; 0 gives none."""
    e, age, _ = errors_by_track(generate(scenario(white_sigma_px=0.5, drift_step_px=0.3,
                                                  lr_correlation=[0.6, 0.98])))
    i = lagged(age)
    d = e[i + 1] - e[i]
    assert np.corrcoef(e[:, 0], e[:, 2])[0, 1] == pytest.approx(0.6, abs=0.03)
    assert np.corrcoef(d[:, 1], d[:, 3])[0, 1] == pytest.approx(0.98, abs=0.01)
    assert np.median(np.abs(e[:, 1] - e[:, 3])) < 0.3 * np.median(np.abs(e[:, 1]))  # vR near a copy: sqrt(2 (1 - rho)) = 0.2
    z, _, _ = errors_by_track(generate(scenario(white_sigma_px=0.5, drift_step_px=0.3)))
    assert abs(np.corrcoef(z[:, 0], z[:, 2])[0, 1]) < 0.03


def test_cost_is_linear_no_loop_over_observations(monkeypatch):
    """The drift recursion loops once per age, never per observation or per track."""
    import simgen.track_errors as te

    cfg = TrackErrorsConfig(drift_step_px=(0.3,) * 4, drift_ar=0.9)
    frame = np.concatenate([np.arange(50)] * 400)
    column = np.repeat(np.arange(400), 50)
    calls = []
    real = te.np.searchsorted
    monkeypatch.setattr(te.np, "searchsorted", lambda *a, **k: calls.append(1) or real(*a, **k))
    err, _ = track_errors(cfg, frame, column, np.random.default_rng(0))
    assert err.shape == (20000, 4) and len(calls) == 1  # one grouping by age, 49 vectorised steps


# ------------------------------------------------------------------ the fit


KNOWN = dict(white_sigma_px=[0.5, 0.4, 0.5, 0.4], drift_step_px=[0.3, 0.2, 0.3, 0.2], drift_ar=0.9,
             lr_correlation=[0.7, 0.95], jump_rate_per_frame=0.005, jump_rate_growth=0.5, jump_scale_px=6.0,
             jump_disparity_sigma_px=2.0)


@pytest.fixture(scope="module")
def known_fit():
    d = generate(scenario(**KNOWN))
    return fit_track_errors(d, d.ground_truth.world_T_imu)


@pytest.mark.slow
def test_fit_recovers_the_parameters_of_a_generated_file(known_fit):
    """kitti03_like (1010 frames, 65000 observations) with known parameters, fitted from the
    stored true pixels. Measured: white 0.49-0.50 / 0.39, step 0.30 / 0.20, ar 0.93, rho 0.70 / 0.95,
    rate 0.0048, growth 0.48, scale 6.1, disparity 2.2; the tolerances are about twice those misses."""
    c = known_fit
    np.testing.assert_allclose(c.white_sigma_px, KNOWN["white_sigma_px"], rtol=0.06)
    np.testing.assert_allclose(c.drift_step_px, KNOWN["drift_step_px"], rtol=0.1)
    assert c.drift_ar == pytest.approx(0.9, abs=0.07)
    np.testing.assert_allclose(c.lr_correlation, KNOWN["lr_correlation"], atol=0.03)
    assert c.jump_rate_per_frame == pytest.approx(0.005, rel=0.3)
    assert c.jump_rate_growth == pytest.approx(0.5, abs=0.2)
    assert c.jump_min_px + c.jump_scale_px == pytest.approx(3.0 + 6.0, rel=0.1)
    assert c.jump_disparity_sigma_px == pytest.approx(2.0, rel=0.25)
    assert c.white_dof == 0.0  # Gaussian white part
    parsed = override(load_scenario(SCEN / "loop_small.toml"),
                      **{f"track_errors__{f}": list(v) if isinstance(v, tuple) else v
                         for f, v in vars(c).items()})
    assert parsed.track_errors == c  # a valid [track_errors] section (what simgen twin writes)


@pytest.mark.slow
def test_fit_of_a_random_walk_says_ar_one_and_of_ar_says_below():
    rw = generate(scenario(n=500, drift_step_px=0.3, white_sigma_px=0.3))
    ar = generate(scenario(n=500, drift_step_px=0.3, white_sigma_px=0.3, drift_ar=0.7))
    assert fit_track_errors(rw, None).drift_ar > 0.95
    assert fit_track_errors(ar, None).drift_ar < 0.8


@pytest.mark.slow
def test_fit_finds_student_tails_and_no_tails_in_a_gaussian():
    t3 = generate(scenario(n=500, white_sigma_px=0.5, white_dof=3.0))
    g = generate(scenario(n=500, white_sigma_px=0.5))
    c = fit_track_errors(t3, None)
    assert 2.3 < c.white_dof < 4.0
    assert c.white_sigma_px[0] == pytest.approx(0.5, rel=0.15)  # 0.558: MAD variances of t draws do not add up
    dof_g = fit_track_errors(g, None).white_dof
    assert dof_g == 0.0 or dof_g > 20


@pytest.mark.slow
def test_fit_of_an_iid_file_says_no_drift_and_no_jumps():
    """The default model (i.i.d. Gaussian, no outliers) held against one fitted point per column with
    the true poses: drift ~0, no jumps, white sigma ~ the file's 1 / 0.22 px."""
    sc = override(load_scenario(SCEN / "kitti03_like.toml"), trajectory__n_frames=150, camera__outlier_fraction=0.0)
    d = generate(sc)
    c = fit_track_errors(d, d.ground_truth.world_T_imu, method="points")
    assert max(c.drift_step_px) < 0.06
    assert c.jump_rate_per_frame < 1e-3
    assert c.white_sigma_px[0] == pytest.approx(1.0, rel=0.1) and c.white_sigma_px[1] == pytest.approx(0.22, rel=0.15)
    assert c.white_dof == 0.0 or c.white_dof > 20


@pytest.mark.slow
def test_points_method_on_a_file_with_jumps_finds_them():
    """Companion of the i.i.d. case: the same held against fitted points with jumps on sees them."""
    sc = scenario(n=300, white_sigma_px=0.5, jump_rate_per_frame=0.01)
    d = generate(sc)
    c = fit_track_errors(d, d.ground_truth.world_T_imu, method="points")
    assert c.jump_rate_per_frame == pytest.approx(0.01, rel=0.4)


def test_fit_refuses_truth_method_without_true_pixels():
    d = generate(override(load_scenario(SCEN / "loop_small.toml"), trajectory__n_frames=60))
    with pytest.raises(ValueError, match="noise-free pixels"):
        fit_track_errors(d, d.ground_truth.world_T_imu, method="truth")


def test_white_dof_between_zero_and_one_is_refused():
    from simgen.errors import ScenarioError

    with pytest.raises(ScenarioError, match="track_errors.white_dof"):
        override(load_scenario(SCEN / "loop_small.toml"), track_errors__white_dof=0.5)
    assert replace(TrackErrorsConfig(), white_dof=1.0).white_dof == 1.0


@pytest.mark.slow
def test_row_check_ends_each_track_at_its_first_row_difference_beyond_the_limit():
    """[track_errors] max_row_diff_px: no observation beyond the limit, every column still one
    contiguous run starting at its first frame, columns renumbered in first-frame order, the
    truth aligned (its true pixels, jump flags and landmarks follow the kept rows)."""
    kw = dict(white_sigma_px=[0.2, 0.4, 0.2, 0.4], drift_step_px=[0.1, 0.1, 0.1, 0.1], lr_correlation=[0.9, 0.0])
    free = generate(scenario("loop_small", 200, **kw), seed=3)
    cut = generate(override(scenario("loop_small", 200, **kw, max_row_diff_px=1.0), tracks__min_length_frames=3),
                   seed=3)
    row = lambda d: np.abs(d.observations.z_px[:, 1] - d.observations.z_px[:, 3])  # noqa: E731
    assert (row(free) > 1.0).mean() > 0.02  # without the check the limit is crossed: the test has a case
    assert row(cut).max() <= 1.0
    o = cut.observations
    order, age = track_order(o.frame, o.landmark)
    f, c = o.frame[order], o.landmark[order]
    same = c[1:] == c[:-1]
    assert np.all(f[1:][same] == f[:-1][same] + 1)  # contiguous runs
    first = f[np.r_[True, ~same]]
    assert np.all(np.diff(first) >= 0)  # columns in order of their first frame
    assert np.bincount(o.landmark).min() >= 3
    gt = cut.ground_truth
    # the true pixels are the true landmarks' projections from the true poses: rows, columns and truth agree
    from visslam.core.stereo import observe

    z_hat = observe(cut.camera, gt.world_T_imu[o.frame], gt.m_world[o.landmark])
    np.testing.assert_allclose(gt.z_px, z_hat, atol=1e-6)
    assert cut.observations.n_landmarks < free.observations.n_landmarks


# ------------------------------------------------------------------ anchored files (visslam track output)

ANCHORED = dict(white_sigma_px=[0.0, 0.0, 0.3, 0.2], drift_step_px=[0.2, 0.15, 0.2, 0.15], lr_correlation=[1.0, 1.0])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_landmarks_fit_finds_a_white_part_on_the_right_only(seed):
    """A file shaped like ``visslam track``'s: the left error 0 at age 0 (no left white part), the
    right match with its own white error, held against its true landmarks (method "landmarks",
    now absolute with the left's age-0 rows left out). Measured on seeds 0-2: white right
    0.294-0.297 / 0.195-0.197, left <= 0.032, steps 0.197-0.202 / 0.149-0.156."""
    d = generate(override(scenario(n=500, **ANCHORED), seed=seed))
    c = fit_track_errors(d, None, method="landmarks")
    np.testing.assert_allclose(c.white_sigma_px[2:], [0.3, 0.2], rtol=0.08)
    assert max(c.white_sigma_px[:2]) < 0.08
    np.testing.assert_allclose(c.drift_step_px, ANCHORED["drift_step_px"], rtol=0.08)


def test_first_match_outliers_are_counted():
    """The right match's gross errors at age 0 (where the left is exact) as the outlier share; 0 without."""
    from simgen.fit_tracks import first_match_outlier_fraction

    d = generate(override(scenario(n=500, **ANCHORED), camera__outlier_fraction=0.01))
    assert first_match_outlier_fraction(d) == pytest.approx(0.01, rel=0.4)  # 0.0081 (seeds 1, 2: 0.0074, 0.0119)
    assert first_match_outlier_fraction(generate(scenario(n=200, **ANCHORED))) == 0.0



@pytest.mark.slow
def test_a_file_with_track_errors_states_the_robust_sigma_of_its_non_jumped_errors():
    """noise_sigma_pixel of a [track_errors] file: what a front end measured against its truth would
    state (visslam track does the same), not the camera's white sigma (0 here: a filter reading 0
    rejected every observation); the outlier fraction is the share jumped or replaced."""
    d = generate(scenario("loop_small", 150, drift_step_px=[0.2, 0.1, 0.2, 0.1], jump_rate_per_frame=0.02), seed=1)
    gt = d.ground_truth
    e = d.observations.z_px - gt.z_px
    bad = gt.jumped | gt.outlier
    want = [1.4826 * np.median(np.abs(e[~bad, c] - np.median(e[~bad, c]))) for c in range(4)]
    np.testing.assert_allclose(d.noise.sigma_pixel, want, rtol=1e-12)
    assert np.all(d.noise.sigma_pixel > 0.05)  # the camera's sigma is 0 in this scenario
    assert d.noise.outlier_fraction == pytest.approx(bad.mean())
    assert 0.05 < d.noise.outlier_fraction < 0.9


@pytest.mark.slow
def test_white_noise_of_a_pixel_is_not_read_as_jumps():
    """1 px i.i.d. noise on all four channels makes lag-1 left steps over 3 px common (2-D sigma
    1.4 px); the jump threshold rises to JUMP_SIGMAS robust sigmas of those steps, so the fit says
    no jumps (at the fixed 3 px it read 0.8 % per frame on this file)."""
    sc = override(load_scenario(SCEN / "loop_small.toml"), trajectory__n_frames=200, camera__outlier_fraction=0.0,
                  imu__noise_sigma_v=[0.3, 0.3, 0.3], imu__noise_sigma_w=[0.02, 0.02, 0.02])
    d = generate(sc, seed=2)
    assert list(d.noise.sigma_pixel) == [1.0, 1.0, 1.0, 1.0]
    c = fit_track_errors(d, d.ground_truth.world_T_imu)
    assert c.jump_rate_per_frame < 1e-3
