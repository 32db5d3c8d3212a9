"""NEES/ANEES statistics on synthetic Gaussian errors: the verdicts must come out right."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from visslam.core import se3
from visslam.eval import consistency as C


def _random_spd(rng: np.random.Generator, n: int) -> np.ndarray:
    A = rng.normal(size=(n, n))
    return A @ A.T + 0.1 * np.eye(n)


def _pose_runs(rng, runs, frames, true_scale, claimed_scale):
    """Poses whose right-perturbation error is drawn from true_scale * P, claimed as claimed_scale * P."""
    P = _random_spd(rng, 6) * 1e-3
    L = np.linalg.cholesky(true_scale * P)
    gt = se3.exp(rng.normal(size=(runs, frames, 6)))
    xi = rng.normal(size=(runs, frames, 6)) @ L.T
    est = gt @ se3.inverse(se3.exp(xi))  # log(est^-1 gt) = xi
    cov = np.broadcast_to(claimed_scale * P, (runs, frames, 6, 6))
    return est, gt, cov


def test_pose_error_is_right_perturbation():
    rng = np.random.default_rng(0)
    mu = se3.exp(rng.normal(size=(5, 6)))
    xi = rng.normal(0, 0.1, (5, 6))
    np.testing.assert_allclose(C.pose_error(mu, mu @ se3.exp(xi)), xi, atol=1e-10)


def test_nees_matches_direct_formula_and_blocks():
    rng = np.random.default_rng(1)
    P = np.array([_random_spd(rng, 6) for _ in range(7)])
    e = rng.normal(size=(7, 6))
    direct = [x @ np.linalg.inv(S) @ x for x, S in zip(e, P)]
    np.testing.assert_allclose(C.nees(e, P), direct, rtol=1e-10)
    mu = se3.exp(rng.normal(size=(7, 6)))
    gt = mu @ se3.exp(e * 0.01)
    xi = C.pose_error(mu, gt)
    rot = [x[3:] @ np.linalg.inv(S[3:, 3:]) @ x[3:] for x, S in zip(xi, P)]
    np.testing.assert_allclose(C.pose_nees(mu, gt, P, "rotation"), rot, rtol=1e-9)


def test_nees_is_nan_for_singular_or_nonfinite_covariance():
    P = np.zeros((3, 6, 6))
    P[1] = np.eye(6)
    P[2] = np.eye(6)
    e = np.ones((3, 6))
    e[2, 0] = np.nan
    out = C.nees(e, P)
    assert np.isnan(out[0]) and out[1] == pytest.approx(6.0) and np.isnan(out[2])


def test_interval_formula():
    lo, hi = C.chi2_interval(6, 50, 0.01)
    assert lo == pytest.approx(chi2.ppf(0.005, 300) / 50)
    assert hi == pytest.approx(chi2.ppf(0.995, 300) / 50)
    assert lo < 6 < hi


# Sizes of the synthetic studies; margins and verdicts with twice the runs or samples are in
# docs/consistency.md ("How the statistical tests are sized"): python -m tests.sizing
POSE_RUNS = 50
MATCHED_SEEDS = range(4)  # x 3 blocks
LANDMARKS = 400
LANDMARK_SEEDS = range(12)
NIS_SAMPLES = 200_000
TAIL_SAMPLES = 100_000


def matched_check(seed: int, block: str, runs: int = POSE_RUNS) -> C.ConsistencyCheck:
    """Checkpoint test (alpha 0.001, 5 checkpoints) of errors drawn from the claimed covariance."""
    rng = np.random.default_rng(seed)
    est, gt, cov = _pose_runs(rng, runs, 20, 1.0, 1.0)
    dof = 6 if block == "pose" else 3
    a = np.array([C.pose_nees(e, g, p, block) for e, g, p in zip(est, gt, cov)])
    return C.checkpoint_test(a, dof, block, alpha=0.001, checkpoints=np.arange(0, 20, 4))


@pytest.mark.parametrize("block", ["pose", "position", "rotation"])
@pytest.mark.parametrize("seed", MATCHED_SEEDS)
def test_matched_errors_are_consistent(seed, block):
    check = matched_check(seed, block)
    assert check.verdict == "consistent", check


MIS_CLAIMED = [
    (1.0, 0.1, "optimistic"),   # covariance claimed 10x too small
    (1.0, 10.0, "pessimistic"),  # 10x too large
    (1.5, 1.0, "optimistic"),   # mild overconfidence is still caught with 50 runs
]


def mis_claimed_check(true_scale: float, claimed_scale: float, runs: int = POSE_RUNS) -> C.ConsistencyCheck:
    rng = np.random.default_rng(7)
    est, gt, cov = _pose_runs(rng, runs, 20, true_scale, claimed_scale)
    a = np.array([C.pose_nees(e, g, p) for e, g, p in zip(est, gt, cov)])
    return C.checkpoint_test(a, 6, "pose")


@pytest.mark.parametrize("true_scale,claimed_scale,expected", MIS_CLAIMED)
def test_mis_claimed_covariance_is_caught(true_scale, claimed_scale, expected):
    assert mis_claimed_check(true_scale, claimed_scale).verdict == expected


def test_bonferroni_widens_interval():
    a = np.random.default_rng(3).chisquare(6, size=(20, 100))
    one = C.checkpoint_test(a, 6, "pose", checkpoints=np.array([50]))
    ten = C.checkpoint_test(a, 6, "pose", checkpoints=np.arange(5, 100, 10))
    assert ten.lo < one.lo and ten.hi > one.hi
    assert ten.lo == pytest.approx(C.chi2_interval(6, 20, 0.001)[0])


def test_checkpoints_skip_untestable_frames():
    a = np.random.default_rng(4).chisquare(3, size=(10, 30))
    a[:, 0] = np.nan  # e.g. frame 0 with zero covariance
    c = C.checkpoint_test(a, 3, "position", checkpoints=np.array([0, 10, 20]))
    np.testing.assert_array_equal(c.checkpoints, [10, 20])
    assert C.checkpoint_test(np.full((3, 5), np.nan), 3, "x").verdict == "n/a"


def landmark_checks(seed: int, M: int = LANDMARKS) -> tuple[C.ConsistencyCheck, ...]:
    """Pooled landmark tests of errors drawn from P (10 landmarks not initialized), claimed as
    P (alpha 0.001), 0.1 P and 10 P."""
    rng = np.random.default_rng(seed)
    P = np.array([_random_spd(rng, 3) for _ in range(M)])
    e = np.einsum("mij,mj->mi", np.linalg.cholesky(P), rng.normal(size=(M, 3)))
    true = rng.normal(size=(M, 3)) * 20
    est = true - e
    init = np.ones(M, bool)
    init[:10] = False
    return (C.pooled_test(C.landmark_nees(est, true, P, init), 3, "landmark", 0.001),
            C.pooled_test(C.landmark_nees(est, true, 0.1 * P), 3, "landmark"),
            C.pooled_test(C.landmark_nees(est, true, 10 * P), 3, "landmark"))


@pytest.mark.parametrize("seed", LANDMARK_SEEDS)
def test_landmark_pooled_verdicts(seed):
    ok, small, large = landmark_checks(seed)
    assert ok.verdict == "consistent" and ok.n == LANDMARKS - 10
    assert small.verdict == "optimistic"
    assert large.verdict == "pessimistic"


def gated_nis_checks(samples: int = NIS_SAMPLES) -> tuple[C.ConsistencyCheck, ...]:
    """chi2(4) samples cut at a gate of 0.95, tested ignoring the gate, with it, and x3 with it."""
    rng = np.random.default_rng(5)
    g = 0.95  # a strong gate makes the truncation visible
    x = rng.chisquare(4, samples)
    x = x[x < chi2.ppf(g, 4)]
    return (C.pooled_test(x, 4, "nis"), C.pooled_test(x, 4, "nis", gate_probability=g),
            C.pooled_test(3 * x, 4, "nis", gate_probability=g))


def test_gated_nis_is_not_called_pessimistic():
    ignored, gated, inflated = gated_nis_checks()
    assert ignored.verdict == "pessimistic"  # ignoring the gate is wrong
    assert gated.verdict == "consistent"
    assert inflated.verdict == "optimistic"


def test_anees_over_time_counts_runs():
    a = np.random.default_rng(6).chisquare(6, size=(8, 5))
    a[0, 2] = np.nan
    mean, lo, hi, n = C.anees_over_time(a, 6)
    assert n[2] == 7 and n[0] == 8
    assert mean[2] == pytest.approx(np.nanmean(a[:, 2]))
    assert (lo[2], hi[2]) == pytest.approx(C.chi2_interval(6, 7))


def tail_samples(samples: int = TAIL_SAMPLES) -> tuple[np.ndarray, np.ndarray]:
    """chi2(3) samples, and a copy with 0.2 % of them replaced by wild values (1e4)."""
    x = np.random.default_rng(8).chisquare(3, samples)
    wild = x.copy()
    wild[:samples // 500] = 1e4
    return x, wild


def test_tail_fraction_separates_wild_values_from_an_overconfident_bulk():
    x, wild = tail_samples()
    assert C.tail_fraction(x, 3) == pytest.approx(0.01, abs=0.002)
    c = C.pooled_test(wild, 3, "landmark")  # the mean explodes, the tail share barely moves
    assert c.verdict == "optimistic" and c.tail_fraction < 0.015
    assert C.pooled_test(10 * x, 3, "landmark").tail_fraction > 0.5
