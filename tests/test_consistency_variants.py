"""Monte Carlo consistency of the SLAM filter variants on the same seeds: the harness flags the
standard EKF optimistic and passes the right-invariant EKF.

Fixed seeds (run seeds derive from the scenario's seed), so the verdicts are deterministic.
The figures in the docstrings were measured with ``visslam montecarlo
tests/data/mc_near_field.toml --runs N --mode slam --filter NAME``; the study is sized so
that every asserted verdict also holds at twice the runs, with margin.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from visslam.eval.montecarlo import consistency_checks, run_montecarlo
from visslam.filter.config import FilterConfig

NEAR_FIELD = Path(__file__).resolve().parent / "data" / "mc_near_field.toml"
RUNS = 60

pytestmark = [pytest.mark.slow, pytest.mark.filterwarnings("ignore::RuntimeWarning")]  # slow: Monte Carlo studies of the real filter


def checks(variant: str, runs: int = RUNS):
    name, _, chart = variant.partition(":")
    mc = run_montecarlo(NEAR_FIELD, runs, "slam", FilterConfig(variant=name, landmark_chart=chart or "cartesian"),
                        workers=1, progress=False)
    return {c.quantity: c for c in consistency_checks(mc, 0.01)}


def test_invariant_ekf_is_consistent_where_the_standard_ekf_is_optimistic():
    """Near field (landmarks within 20 m), 120 frames, 60 runs, same seeds for both filters.

    Worst-checkpoint pose ANEES, 99 % Bonferroni interval (10 checkpoints):

    ======  ==========================  ==============================  ==============================
    runs    quantity                    ekf                             inekf
    ======  ==========================  ==============================  ==============================
    60      pose (6)  [4.637, 7.582]    8.485 optimistic                5.373 consistent
    60      position  [2.067, 4.151]    4.865 optimistic                2.713 consistent
    60      rotation  [2.067, 4.151]    4.201 optimistic (2 % margin)   2.592 consistent
    120     pose (6)  [5.014, 7.095]    8.823 optimistic                5.488 consistent
    120     position  [2.318, 3.791]    4.845 optimistic                2.625 consistent
    120     rotation  [2.318, 3.791]    5.109 optimistic                2.644 consistent
    ======  ==========================  ==============================  ==============================

    The EKF's pose and position are asserted (margins 31 % and 34 % of the interval width at
    60 runs); its rotation, 2 % over the bound at 60 runs, is not. The invariant filter's
    margins are 25-31 % of the width at 60 runs and 21-23 % at 120. Not asserted: landmarks
    (inekf 2.949 in [2.889, 3.113] at 60 runs but 2.895, just pessimistic, at 120; pooled
    landmark samples of a run share its pose error, so the pooled interval is too narrow)
    and NIS (4.012 against the upper bound 4.015 at 60 runs).
    """
    ekf, inekf = checks("ekf"), checks("inekf")
    assert ekf["pose"].verdict == "optimistic" and ekf["position"].verdict == "optimistic"
    for q in ("pose", "position", "rotation"):
        assert inekf[q].verdict == "consistent", (q, inekf[q].anees)


MSCKF_RUNS = 20
MSCKF_COMPANION_RUNS = 5


def msckf_checks(runs: int, w_scale: float = 1.0):
    mc = run_montecarlo(NEAR_FIELD, runs, "slam", FilterConfig(variant="msckf", landmark_chart="inverse_depth"),
                        workers=1, progress=False, w_scale=w_scale)
    return {c.quantity: c for c in consistency_checks(mc, 0.01)}


def test_msckf_is_consistent_on_the_near_field_run():
    """The same near-field run through ``msckf`` (20 clones), worst-checkpoint ANEES, 99 %
    Bonferroni interval (10 checkpoints):

    ====  ==========================  ==========  ==========================  ==========
    runs  pose (6)                    margin      position / rotation (3)     margins
    ====  ==========================  ==========  ==========================  ==========
    20    4.906 in [3.773, 8.880]     22 %        2.386 / 1.876 in [1.517, 5.135]  24 / 10 %
    40    5.285 in [4.360, 7.967]     26 %        3.603 / 2.256 in [1.887, 4.440]  33 / 14 %
    ====  ==========================  ==========  ==========================  ==========

    NIS (mapped to 4 dof by tail probability): 3.975 in [3.78, 4.187] (20 runs), 4.043 (40).
    """
    v = msckf_checks(MSCKF_RUNS)
    for q in ("pose", "position", "rotation"):
        assert v[q].verdict == "consistent", (q, v[q].anees)


def test_companion_msckf_with_process_noise_x0_1_is_caught():
    """The same filter assuming a tenth of the process noise W (0.1 x; a filter that trusts its
    prediction too much): optimistic. Pose 58.0 against the upper bound 12.43 and NIS 6.83
    against 4.40 at 5 runs; 58.6 (bound 10.27) and 6.98 (4.28) at 10."""
    v = msckf_checks(MSCKF_COMPANION_RUNS, w_scale=0.1)
    assert v["pose"].verdict == "optimistic" and v["nis"].verdict == "optimistic"
