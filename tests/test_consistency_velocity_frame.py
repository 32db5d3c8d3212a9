"""Monte Carlo on a hilly drive whose file gives level-frame (heading-only) velocities: the level
model is consistent, and the body model on the same data is caught (optimistic, metres of error).

Fixed seeds (run seeds spawned from the scenario's); sized in docs/consistency.md, "How the
statistical tests are sized" (python -m tests.sizing --only velocity).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from visslam.eval.montecarlo import consistency_checks, run_montecarlo
from visslam.filter.config import FilterConfig

MC_HILLS = Path(__file__).resolve().parent / "data" / "mc_hills_level.toml"  # 24 s, 2 m hills, level velocities
RUNS = 20
ATE_RATIO = 10.0  # the body model's mean ATE over the level model's, at least

pytestmark = [pytest.mark.slow, pytest.mark.filterwarnings("ignore::RuntimeWarning")]  # slow: Monte Carlo studies of the real filter


def study(mode: str, velocity_frame: str):
    return run_montecarlo(MC_HILLS, RUNS, mode, FilterConfig(velocity_frame=velocity_frame), workers=1,
                          progress=False)


def verdicts(mc):
    return {c.quantity: c.verdict for c in consistency_checks(mc)}


@pytest.fixture(scope="module")
def slam_level():
    return study("slam", "level")


@pytest.fixture(scope="module")
def slam_body():
    return study("slam", "body")


def test_level_model_slam_is_consistent_on_hilly_level_data(slam_level):
    """The default filter with --velocity-frame level: pose, position, rotation consistent."""
    v = verdicts(slam_level)
    assert (v["pose"], v["position"], v["rotation"]) == ("consistent",) * 3, v
    assert slam_level.info["velocity_frame"] == "level"


def test_companion_the_body_model_on_the_same_data_is_caught(slam_level, slam_body):
    """The same runs read as body-frame velocities: optimistic by orders of magnitude, and the
    height error shows in the ATE."""
    v = verdicts(slam_body)
    assert v["pose"] == "optimistic" and v["position"] == "optimistic", v
    assert np.mean(slam_body.ate_position_m) > ATE_RATIO * np.mean(slam_level.ate_position_m)


def test_level_dead_reckoning_is_consistent_and_the_body_one_is_not():
    """Predict mode (variant-free): the covariance with the tilt Jacobian is consistent."""
    assert verdicts(study("predict", "level")) == {"pose": "consistent", "position": "consistent",
                                                   "rotation": "consistent"}
    assert verdicts(study("predict", "body"))["position"] == "optimistic"
