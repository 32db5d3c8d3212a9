"""A user's filter behind ``visslam montecarlo --command`` for the tests: the toolkit's own SLAM
filter run on the course npz it is given, its estimate written in the LEFT convention (so the
harness must convert it back). ``python byof_adapter.py INPUT OUTPUT``.

``BYOF_FAIL_RUN=k`` makes run k crash (exit 3 with a last stderr line); ``BYOF_NO_COVARIANCE=1``
writes the poses only; ``BYOF_SLEEP_S`` sleeps first (timeouts)."""

from __future__ import annotations

import os
import sys
import time



def main(inp: str, out: str) -> int:
    if os.environ.get("BYOF_FAIL_RUN") == os.environ.get("VISSLAM_RUN"):
        print("adapter: giving up on purpose", file=sys.stderr)
        return 3
    time.sleep(float(os.environ.get("BYOF_SLEEP_S", "0")))
    import numpy as np

    from visslam.core import se3
    from visslam.filter.config import FilterConfig
    from visslam.filter.noise import from_dataset
    from visslam.filter.run import run_filter
    from visslam.io.estimate import CovarianceConvention, Estimate, write_estimate
    from visslam.io.npz import load_dataset

    ds = load_dataset(inp)
    assert ds.ground_truth is None  # the harness never hands the truth to the filter
    r = run_filter(ds, "slam", FilterConfig(noise=from_dataset(ds)))
    A = se3.adjoint(r.world_T_imu)  # the left error is Ad(mu) times the right one
    P = np.moveaxis(A @ r.pose_covariance @ np.swapaxes(A, 1, 2), 0, -1)
    m = np.where(r.landmark_initialized[:, None], r.m_world, np.nan)
    C = np.where(r.landmark_initialized[:, None, None], r.landmark_covariance, np.nan)
    if os.environ.get("BYOF_NO_COVARIANCE"):
        est = Estimate(r.timestamps_s, np.moveaxis(r.world_T_imu, 0, -1))
    else:
        est = Estimate(r.timestamps_s, np.moveaxis(r.world_T_imu, 0, -1), P, CovarianceConvention.LEFT, m, C, r.nis,
                       float(r.info["gate_probability"]))
    write_estimate(out, est)
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
