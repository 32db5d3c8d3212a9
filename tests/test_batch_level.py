"""The batch with level-frame velocities: the custom between factor's Jacobians, the truth on
noiseless data, and the batch beating the body model on hilly level-frame data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

gtsam = pytest.importorskip("gtsam")

from simgen.generate import generate  # noqa: E402
from simgen.scenario import load_scenario, override  # noqa: E402
from visslam.batch.level_between import between_error  # noqa: E402
from visslam.batch.smoother import SmoothOptions, smooth  # noqa: E402
from visslam.core import se3  # noqa: E402
from visslam.eval.metrics import ate  # noqa: E402
from visslam.filter.config import FilterConfig  # noqa: E402
from visslam.filter.noise import from_dataset  # noqa: E402

MC_HILLS = Path(__file__).resolve().parent / "data" / "mc_hills_level.toml"
TO_GTSAM = np.r_[3:6, 0:3]
small = st.floats(-0.5, 0.5, allow_nan=False)


@pytest.mark.slow
@given(st.lists(small, min_size=12, max_size=12), st.lists(st.floats(-10, 10, allow_nan=False), min_size=6,
                                                        max_size=6))
def test_level_between_jacobians_match_finite_differences(x, u):
    """de/dT1 (with the motion's own dependence on T1's tilt) and de/dT2, for GTSAM's right
    perturbations T exp(d^) in its [w; v] order, against central differences."""
    T1 = se3.exp(np.array(x[:6]) * [10, 10, 10, 1, 1, 1])
    T2 = T1 @ se3.exp(np.array(x[6:]))
    u, tau = np.array(u), 0.1
    _, H1, H2 = between_error(T1, T2, u, tau, "level", jacobians=True)
    h = 1e-6

    def perturbed(T, d):  # GTSAM tangent [w; v] -> the project's [v; w]
        return T @ se3.exp(d[TO_GTSAM])

    for H, which in ((H1, 0), (H2, 1)):
        fd = np.empty((6, 6))
        for i, e in enumerate(np.eye(6)):
            a = [T1, T2]
            b = [T1, T2]
            a[which], b[which] = perturbed(a[which], h * e), perturbed(b[which], -h * e)
            fd[:, i] = (between_error(*a, u, tau, "level")[0] - between_error(*b, u, tau, "level")[0]) / (2 * h)
        assert np.allclose(H, fd, atol=1e-5), which


def test_companion_without_the_tilt_term_the_jacobian_check_fails():
    """Leaving the motion's tilt dependence out of de/dT1 (the body-frame Jacobian): caught."""
    T1 = se3.exp(np.array([1.0, 2.0, 0.5, 0.1, 0.15, 0.3]))
    T2 = T1 @ se3.exp(np.array([1.0, 0.0, 0.05, 0.0, 0.0, 0.05]))
    u = np.array([10.0, 0.0, 1.0, 0.0, 0.0, 0.5])
    _, H1_level, _ = between_error(T1, T2, u, 0.1, "level", jacobians=True)
    _, H1_body, _ = between_error(T1, T2, u, 0.1, "body", jacobians=True)  # no U: the plain between factor
    assert np.abs(H1_level - H1_body).max() > 0.5


@pytest.fixture(scope="module")
def hills_noiseless():
    sc = override(load_scenario(MC_HILLS), trajectory__n_frames=100, camera__noise_sigma_px=0.0,
                  imu__noise_sigma_v=[0.0] * 3, imu__noise_sigma_w=[0.0] * 3)
    return generate(sc, seed=7)


@pytest.mark.slow
def test_noiseless_level_batch_recovers_the_truth(hills_noiseless):
    gt = hills_noiseless.ground_truth
    config = FilterConfig(noise=from_dataset(hills_noiseless), velocity_frame="level")
    r = smooth(hills_noiseless, config, SmoothOptions(marginals="none"))
    assert np.abs(r.world_T_imu[:, :3, 3] - gt.world_T_imu[:, :3, 3]).max() < 1e-6
    assert r.info["velocity_frame"] == "level" and r.info["gate_converged"] == "True"


@pytest.mark.slow
def test_level_batch_beats_the_body_model_on_hilly_level_data():
    ds = generate(override(load_scenario(MC_HILLS), trajectory__n_frames=150), seed=3)
    gt = ds.ground_truth
    errors = {}
    for frame in ("level", "body"):
        r = smooth(ds, FilterConfig(noise=from_dataset(ds), velocity_frame=frame), SmoothOptions(marginals="none"))
        errors[frame] = ate(r.world_T_imu, gt.world_T_imu).position_rmse_m
    assert errors["level"] < 0.2 * errors["body"], errors
