"""``python -m tests.studies.seeds SCENARIO.toml --seeds 1-10 --filters ekf:cartesian,inekf:inverse_depth``

Accuracy over seeds (docs/consistency.md, "Low-parallax accuracy"): per seed and filter+chart,
ATE (align none and se3), final height error, map median and mean pose NEES, against dead
reckoning; one JSON line per seed on stdout. Not part of the test suite (minutes per scenario).
"""

from __future__ import annotations

import argparse
import json
import warnings

import numpy as np

from simgen.generate import generate
from simgen.scenario import load_scenario
from visslam.eval.metrics import ate, map_error
from visslam.eval.run_eval import pose_nees_blocks
from visslam.filter.config import FilterConfig
from visslam.filter.noise import from_dataset
from visslam.filter.predict import dead_reckoning
from visslam.filter.run import run_filter


def seed_range(text: str) -> list[int]:
    a, _, b = text.partition("-")
    return list(range(int(a), int(b or a) + 1))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tests.studies.seeds", description=__doc__.splitlines()[2])
    p.add_argument("scenario")
    p.add_argument("--seeds", type=seed_range, default=seed_range("1-10"), help="e.g. 1-10")
    p.add_argument("--filters", default="ekf:cartesian,inekf:inverse_depth", help="comma-separated filter:chart")
    args = p.parse_args(argv)
    warnings.simplefilter("ignore", RuntimeWarning)
    for seed in args.seeds:
        ds = generate(load_scenario(args.scenario), seed=seed)
        gt = ds.ground_truth
        dr = dead_reckoning(gt.world_T_imu[0], ds.twists_imu, ds.tau_s)
        row: dict[str, object] = {"seed": seed, "dr": ate(dr, gt.world_T_imu).position_rmse_m}
        for spec in args.filters.split(","):
            variant, _, chart = spec.partition(":")
            r = run_filter(ds, "slam", FilterConfig(noise=from_dataset(ds), variant=variant,
                                                   landmark_chart=chart or "inverse_depth"))
            row[spec] = dict(ate=ate(r.world_T_imu, gt.world_T_imu).position_rmse_m,
                             ate_se3=ate(r.world_T_imu, gt.world_T_imu, alignment="se3").position_rmse_m,
                             dz=float(r.positions_xyz[-1, 2] - gt.world_T_imu[-1, 2, 3]),
                             map_med=map_error(r.m_world, gt.m_world, r.landmark_initialized).median_m,
                             nees=float(np.mean(pose_nees_blocks(r, gt)["pose"])),
                             ms=1e3 * r.wall_time_s / r.n_frames)
        print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
