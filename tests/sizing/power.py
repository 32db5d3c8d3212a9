"""Power of the SLAM consistency check, by bootstrap: how often a study of R runs flags the
standard EKF SLAM optimistic, estimated by resampling the runs of one large study.

    .venv/bin/python -m tests.sizing.power [--runs 120] [--runs-tested 20,30,60] [--workers 2] SCENARIO

Prints, per tested run count, the share of 400 resampled studies whose pose, position and
rotation verdicts are optimistic (docs/consistency.md, "How the statistical tests are sized").
The estimate leans optimistic for R close to the size of the large study (resampling repeats
runs).
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

from visslam.eval import consistency as C
from visslam.eval.montecarlo import run_montecarlo
from visslam.eval.run_eval import POSE_DOF

BLOCKS = ("pose", "position", "rotation")


def bootstrap_power(pose_nees: np.ndarray, runs: int, draws: int = 400, seed: int = 0) -> dict[str, float]:
    """Share of ``draws`` resampled studies of ``runs`` runs flagged optimistic, per pose block.

    Parameters
    ----------
    pose_nees : (R, 3, N) per-run NEES of pose, position, rotation (a study's ``pose_nees``)
    """
    rng = np.random.default_rng(seed)
    hits = dict.fromkeys(BLOCKS, 0)
    for _ in range(draws):
        idx = rng.integers(0, pose_nees.shape[0], runs)
        for i, b in enumerate(BLOCKS):
            hits[b] += C.checkpoint_test(pose_nees[idx, i], POSE_DOF[b], b).verdict == "optimistic"
    return {b: h / draws for b, h in hits.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.sizing.power", description=__doc__.splitlines()[0])
    parser.add_argument("scenario")
    parser.add_argument("--runs", type=int, default=120, help="runs of the study that is resampled")
    parser.add_argument("--runs-tested", default="20,30,60", help="run counts whose power is estimated")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--filter", default="ekf", help="SLAM filter variant (default ekf)")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore", RuntimeWarning)
    from visslam.filter.config import FilterConfig

    mc = run_montecarlo(args.scenario, args.runs, "slam", FilterConfig(variant=args.filter), workers=args.workers,
                        progress=False)
    print(f"{args.scenario}: bootstrap over {args.runs} runs, share of studies flagged optimistic")
    for r in (int(x) for x in args.runs_tested.split(",")):
        p = bootstrap_power(mc.pose_nees, r)
        print(f"  {r:4d} runs: " + ", ".join(f"{b} {p[b]:.3f}" for b in BLOCKS))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
