"""visslam.testing: check_consistency / assert_consistent on a user's filter_fn, and the strategies.

The oracle filter here perturbs the true poses and landmarks by errors drawn from a covariance it
then reports (claimed = true: consistent) or reports ten times too small (optimistic), as the
synthetic cases of tests/test_consistency_stats.py do; 10x is far outside any interval here.
Margins (tests/sizing's definition; /tmp scripts are not kept): with 10 runs every row of the
consistent oracle holds by >= 21 % of its interval width (right and left conventions alike), with
20 runs by >= 24 %; the 0.1x claim is optimistic by >= 646 % (pose, position, rotation, landmark)
and >= 866 % with 20 runs, its NIS consistent by 39 % and 34 %. No verdict changes with 2N.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings

from visslam.core import se3
from visslam.errors import ConfigError
from visslam.eval.montecarlo import load_montecarlo
from visslam.io.estimate import CovarianceConvention, Estimate
from visslam.testing import ConsistencyError, assert_consistent, check_consistency
from visslam.testing import strategies as vst

SCENARIO = vst.scenario_text(seed=11, kind="loop", n_frames=20, speed_mps=5.0, sigma_v=0.05, sigma_w=0.005,
                             sigma_px=1.0, max_range_m=15.0, max_per_frame=15)
P_POSE = np.diag([0.04, 0.04, 0.04, 1e-4, 1e-4, 1e-4])  # [v; w]
P_LM = np.diag([0.09, 0.09, 0.25])


def oracle(claim: float = 1.0, convention: str = "right", nis_scale: float = 1.0):
    """filter_fn whose errors are drawn from P (seeded by the dataset's own seed) and which
    reports ``claim * P`` (in ``convention``); NIS drawn chi2(4) times ``nis_scale``."""
    def filter_fn(d):
        rng = np.random.default_rng(d.seed)
        T = d.ground_truth.world_T_imu
        N, M = T.shape[0], d.ground_truth.m_world.shape[0]
        e = rng.multivariate_normal(np.zeros(6), P_POSE, size=N)
        mu = T @ se3.exp(-e) if convention == "right" else se3.exp(-e) @ T  # T_true = mu exp(e) / exp(e) mu
        m = d.ground_truth.m_world - rng.multivariate_normal(np.zeros(3), P_LM, size=M)
        return Estimate(d.timestamps_s, np.moveaxis(mu, 0, -1), np.repeat((claim * P_POSE)[..., None], N, axis=2),
                        CovarianceConvention(convention), m, np.repeat((claim * P_LM)[None], M, axis=0),
                        nis_scale * rng.chisquare(4, size=50))
    return filter_fn


@pytest.fixture(scope="module")
def consistent():
    return check_consistency(oracle(1.0), SCENARIO, runs=10, alpha=0.01, label="oracle")


@pytest.mark.slow
def test_the_verdict_table_of_a_consistent_filter(consistent):
    assert consistent.verdicts == {q: "consistent" for q in ("pose", "position", "rotation", "landmark", "nis")}
    assert consistent.ok and not consistent.failures()
    assert consistent.required() == ("pose", "position", "rotation", "landmark", "nis")
    text = str(consistent)
    assert text.startswith(f"oracle on {SCENARIO.name}\n")
    assert "10 runs" in text and "consistency (alpha = 0.01)" in text
    rows = [r for r in (line.split() for line in text.splitlines())
            if r[:1] in (["pose"], ["landmark"], ["nis"]) and r[1].isdigit()]  # the table's rows, not the notes
    assert [r[0] for r in rows] == ["pose", "landmark", "nis"]
    assert all(r[-1] == "consistent" or "Bonferroni)" in r[-1] for r in rows)


@pytest.mark.slow
def test_the_study_round_trips_as_a_montecarlo_file(consistent, tmp_path):
    path = consistent.save(tmp_path / "oracle.npz")
    mc = load_montecarlo(path)
    assert mc.n_runs == 10 and mc.info["label"] == "oracle"
    np.testing.assert_array_equal(mc.pose_nees, consistent.study.pose_nees)


@pytest.mark.slow
def test_assert_consistent_raises_with_the_whole_table_on_an_overconfident_filter():
    with pytest.raises(ConsistencyError) as caught:
        assert_consistent(oracle(0.1), SCENARIO, runs=10, label="overconfident")
    msg = str(caught.value)
    assert msg.startswith(f"overconfident is not consistent on {SCENARIO.name} (pose: optimistic; position: "
                          "optimistic; rotation: optimistic; landmark: optimistic):")
    assert "quantity" in msg and "interval" in msg and "nis" in msg  # the table, every row
    assert caught.value.result.verdicts["nis"] == "consistent"
    # the quantities asked for decide: the NIS alone passes
    assert assert_consistent(oracle(0.1), SCENARIO, runs=10, quantities=("nis",)).verdicts["pose"] == "optimistic"


@pytest.mark.slow
def test_a_left_convention_is_converted_not_misjudged():
    r = check_consistency(oracle(1.0, "left"), SCENARIO, runs=10)
    assert r.verdicts["pose"] == "consistent"


def test_a_zero_covariance_is_not_a_pass(tmp_path):
    def certain(d):
        T = np.moveaxis(d.ground_truth.world_T_imu @ se3.exp(np.full(6, 1e-3)), 0, -1)
        return Estimate(d.timestamps_s, T, np.zeros((6, 6, d.n_frames)))
    with pytest.raises(ConsistencyError, match=r"pose: n/a"):
        assert_consistent(certain, SCENARIO, runs=2)


def test_a_malformed_estimate_names_the_run_and_seed():
    with pytest.raises(ConfigError, match=r"<estimate of run 0 \(seed \d+\)>: key 'time_stamps': 3 poses but the dataset has 20 frames"):
        check_consistency(lambda d: Estimate(d.timestamps_s[:3], np.repeat(np.eye(4)[..., None], 3, axis=2)),
                          SCENARIO, runs=1)
    with pytest.raises(ConfigError, match=r"the filter returned dict, expected visslam.io.estimate.Estimate"):
        check_consistency(lambda d: {}, SCENARIO, runs=1)


@settings(max_examples=4)
@given(vst.datasets(vst.scenarios(max_frames=30)))
def test_drawn_scenarios_generate_small_datasets_with_landmarks(d):
    assert 20 <= d.n_frames <= 30 and d.ground_truth is not None
    assert d.n_landmarks > 0 and len(d.observations) > 0
    np.testing.assert_allclose(d.ground_truth.world_T_imu[0], np.eye(4), atol=1e-12)  # where filters start
