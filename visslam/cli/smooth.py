"""``visslam smooth DATA.npz --out DIR``: the batch MAP reference over every pose and landmark (GTSAM)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from visslam.cli import argtypes


def register(sub: argparse._SubParsersAction) -> None:
    from visslam.cli.run import add_noise_options

    p = sub.add_parser("smooth", help="batch MAP reference (GTSAM Levenberg-Marquardt) over all poses and landmarks",
                       description=__doc__)
    p.add_argument("file", help="course npz file (format A or B, real or generated)")
    p.add_argument("-o", "--out", type=argtypes.path, default=None, metavar="DIR",
                   help="write results.npz, trajectory.tum and topview.png here")
    p.add_argument("--init", type=argtypes.path, default=None, metavar="FILE_OR_DIR",
                   help="start from a filter's results.npz (or the --out DIR of visslam run); default dead reckoning")
    p.add_argument("--gate-probability", type=argtypes.probability, default=None, metavar="P",
                   help="probability of the iterated chi-square gate per observation (3 dof; default 0.999)")
    p.add_argument("--no-gate", action="store_true", help="one LM solve with every observation (e.g. with --kernel)")
    p.add_argument("--kernel", choices=("none", "huber", "cauchy"), default="none",
                   help="robust kernel on the stereo factors (default none; the gate handles outliers)")
    p.add_argument("--kernel-threshold", type=argtypes.positive_float, default=2.796, metavar="K",
                   help="kernel threshold on the whitened residual norm (default 2.796 = sqrt(chi2(3) 95%%))")
    p.add_argument("--max-rounds", type=argtypes.positive_int, default=10, metavar="R",
                   help="gate rounds (LM solves) at most (default 10)")
    p.add_argument("--max-iterations", type=argtypes.positive_int, default=100, metavar="I",
                   help="LM iterations per round at most (default 100)")
    p.add_argument("--marginals", choices=("all", "poses", "none"), default="all",
                   help="marginal covariances to compute (default all; landmarks take most of the time)")
    p.add_argument("-q", "--quiet", action="store_true", help="no per-round lines on stderr")
    add_noise_options(p)
    p.set_defaults(handler=handle)


def resolve_init_path(path: Path) -> Path:
    """``DIR`` -> ``DIR/results.npz``; a file stays itself."""
    return path / "results.npz" if path.is_dir() else path


def batch_lines(info: dict[str, str]) -> list[str]:
    """Summary lines of the solver (from the result's ``info``)."""
    return [
        (f"batch: {info['solver']}; {info['gate_rounds']} gate round(s) ({info['round_iterations']} iterations"
         f"{'' if info['gate_converged'] == 'True' else ', gate not settled'}), final cost {info['final_cost']}, "
         f"{info['rejected']} observations rejected ({info['gate']})"),
        (f"init {info['init']}; landmarks {info['landmark_init']}; time: init {info['time_init_s']} s, factors "
         f"{info['time_factors_s']} s, solve {info['time_solve_s']} s, marginals ({info['marginals']}) "
         f"{info['time_marginals_s']} s"),
    ]


def handle(args: argparse.Namespace) -> int:
    from visslam.batch.gtsam_module import require_gtsam

    require_gtsam()  # before any work: without the extra this is one line
    from visslam.batch.smoother import SmoothOptions, smooth
    from visslam.cli.run import build_config, prepare_out_dir, report_checks, summary_lines, write_outputs
    from visslam.filter.predict import dead_reckoning
    from visslam.filter.run import initial_pose
    from visslam.io.npz import load_dataset
    from visslam.io.results import load_result

    dataset = load_dataset(args.file)
    config = build_config(args, dataset)
    options = SmoothOptions(kernel=args.kernel, kernel_threshold=args.kernel_threshold, gate=not args.no_gate,
                            max_rounds=args.max_rounds, max_iterations=args.max_iterations, marginals=args.marginals)
    init = init_name = None
    if args.init is not None:
        init_path = resolve_init_path(args.init)
        init, init_name = load_result(init_path), str(init_path)
    if args.out is not None:
        prepare_out_dir(args.out)

    def report(r) -> None:
        if not args.quiet:
            print(f"visslam smooth: round: {r.iterations} iterations, cost {r.error:.4f}, {r.accepted} observations,"
                  f" {r.time_s:.1f} s", file=sys.stderr, flush=True)

    result = smooth(dataset, config, options, init=init, init_name=init_name or "", report=report)
    report_checks("visslam smooth", config, result.info)
    dr = dead_reckoning(initial_pose(dataset), dataset.twists_imu, dataset.tau_s, result.info["velocity_frame_used"])
    if args.out is not None:
        write_outputs(args.out, result, dataset, dr, title=f"{Path(args.file).name}: batch")
    lines = summary_lines(result, dataset, dr) + batch_lines(result.info)
    if args.out is not None:
        lines.append(f"wrote {args.out}/results.npz, trajectory.tum, topview.png")
    print("\n".join(lines))
    return 0

