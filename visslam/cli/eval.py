"""``visslam eval RESULTS_DIR --truth DATA.npz``: errors, consistency verdicts and plots of one run."""

from __future__ import annotations

import argparse
import sys

from visslam.cli import argtypes
from visslam.errors import ConfigError, DatasetError


def _frame_deltas(text: str) -> tuple[int, ...]:
    """Comma-separated frame offsets, each >= 1."""
    return tuple(argtypes.positive_int(x) for x in text.split(","))


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="evaluate a run against ground truth (ATE, RPE, NEES/NIS verdicts, plots)",
                       description=__doc__)
    p.add_argument("results_dir", type=argtypes.path, metavar="RESULTS_DIR", help="directory with results.npz")
    p.add_argument("--truth", type=argtypes.path, required=True, metavar="DATA.npz", help="dataset with ground truth")
    p.add_argument("--plots", type=argtypes.path, default=None, metavar="DIR", help="where to write PNGs (default RESULTS_DIR)")
    p.add_argument("--no-plots", action="store_true", help="print the table only")
    p.add_argument("--align", choices=("none", "se3", "posyaw"), default="se3",
                   help="alignment for the second ATE row (the first is always unaligned)")
    p.add_argument("--segments", type=argtypes.positive_floats, default=(10.0, 20.0, 30.0, 40.0, 50.0), metavar="M,M,...",
                   help="RPE segment lengths in metres (default 10,20,30,40,50)")
    p.add_argument("--deltas", type=_frame_deltas, default=(1, 10), metavar="K,K,...",
                   help="RPE frame deltas (default 1,10)")
    p.add_argument("--alpha", type=argtypes.significance, default=0.01, help="significance of the chi-square tests (default 0.01)")
    p.add_argument("--checkpoints", type=argtypes.positive_int, default=10, metavar="K",
                   help="number of evenly spaced frames where pose NEES is tested (default 10, Bonferroni)")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from visslam.eval.consistency import default_checkpoints
    from visslam.eval.run_eval import evaluate_run, format_evaluation
    from visslam.io.npz import load_dataset
    from visslam.io.results import load_result

    if args.results_dir.is_file():  # the results file itself; plots go beside it
        results_path = args.results_dir
        args.results_dir = args.results_dir.parent
    elif args.results_dir.is_dir():
        results_path = args.results_dir / "results.npz"
    else:
        raise ConfigError(f"{args.results_dir}: not a directory (expected the --out DIR of visslam run, "
                          "or its results.npz)")
    if not args.no_plots and args.plots is not None:  # before the work, not after the table
        argtypes.check_can_create(args.plots, "--plots")
    result = load_result(results_path)
    dataset = load_dataset(args.truth)
    if dataset.ground_truth is None:
        raise DatasetError(args.truth, None, "has no ground truth (gt_* keys); eval needs a generated file")
    ev = evaluate_run(result, dataset.ground_truth, alpha=args.alpha, alignment=args.align,
                      segments_m=args.segments, frame_deltas=args.deltas,
                      checkpoints=default_checkpoints(result.n_frames, args.checkpoints),
                      observations=dataset.observations)
    variant = (f", filter {result.info.get('filter', 'ekf')}, landmarks {result.info.get('landmark_chart', 'cartesian')}"
               if result.mode == "slam" else "")
    print(f"{results_path}: mode {result.mode}{variant}, {result.n_frames} frames, "
          f"{int(result.landmark_initialized.sum())} landmarks mapped; truth {args.truth}")
    print(format_evaluation(ev), flush=True)
    if not args.no_plots:
        from visslam.plot.run_report import write_run_plots

        out = args.plots if args.plots is not None else args.results_dir
        try:
            for path in write_run_plots(result, dataset.ground_truth, ev, out, args.alpha):
                print(f"wrote {path}", file=sys.stderr)
        except OSError as exc:  # the table is already printed; say which folder failed
            raise ConfigError(f"{out}: cannot write plots ({exc.strerror or exc})") from None
    return 0
