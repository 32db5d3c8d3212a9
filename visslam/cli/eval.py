"""``visslam eval RESULTS_DIR --truth FILE``: errors, consistency verdicts and plots of one run.

The truth is a generated dataset (``.npz`` with ``gt_*`` keys) or external truth poses: a TUM
file (``t x y z qx qy qz qw``) or KITTI odometry poses (12 numbers per line), told apart by content.
"""

from __future__ import annotations

import argparse
import sys

import zipfile
from pathlib import Path

import numpy as np

from visslam.cli import argtypes
from visslam.errors import ConfigError, DatasetError
from visslam.eval.association import DEFAULT_MAX_DT_S
from visslam.filter.msckf import options as msckf_options

# the library's metrics.ALIGNMENTS and external_truth.TRUTH_FRAMES, spelled out so that the
# command line starts without importing scipy (tests/test_eval_truth.py checks they agree)
ALIGNMENTS = ("none", "se3", "sim3", "posyaw")
TRUTH_FRAMES = ("imu", "cam")


def _frame_deltas(text: str) -> tuple[int, ...]:
    """Comma-separated frame offsets, each >= 1."""
    return tuple(argtypes.positive_int(x) for x in text.split(","))


TRUTH_SIGMA_MAX = (1e4, np.pi)  # m, rad: beyond these the truth says nothing


def truth_sigma(text: str) -> tuple[float, float]:
    """``POS_M[,ROT_RAD]``: the truth's own position and rotation std (rotation default 0)."""
    parts = text.split(",")
    if len(parts) > 2:
        raise argparse.ArgumentTypeError(f"expected POS_M or POS_M,ROT_RAD, got {text!r}")
    values = tuple(argtypes.nonnegative_float(x) for x in parts) + (0.0,) * (2 - len(parts))
    for v, hi, unit in zip(values, TRUTH_SIGMA_MAX, ("m", "rad")):
        if v > hi:
            raise argparse.ArgumentTypeError(f"must be at most {hi:g} {unit}, got {v:g}")
    return values[0], values[1]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="evaluate a run against ground truth (ATE, RPE, NEES/NIS verdicts, plots)",
                       description=__doc__)
    p.add_argument("results_dir", type=argtypes.path, metavar="RESULTS_DIR", help="directory with results.npz, or a run file: results.npz, an estimate of any filter "
                        "(npz or text, docs/estimate-format.md), TUM or KITTI poses (errors only)")
    p.add_argument("--truth", type=argtypes.path, required=True, metavar="FILE",
                   help="ground truth: a generated dataset (.npz), a TUM file (t x y z qx qy qz qw) or KITTI "
                        "odometry poses (12 numbers per line), told apart by content")
    p.add_argument("--truth-frame", choices=TRUTH_FRAMES, default="imu",
                   help="what the truth poses are of: imu (default) or cam, the left camera (KITTI's poses "
                        "are cam0's), compared through the run's extrinsic: world_T_imu @ imu_T_cam")
    p.add_argument("--truth-times", type=argtypes.path, default=None, metavar="TIMES.txt",
                   help="time stamps of KITTI poses, one per line (KITTI's times.txt; relative times are "
                        "offset by the run's first time stamp); without it truth line k = run frame k")
    p.add_argument("--max-dt", type=argtypes.nonnegative_float, default=DEFAULT_MAX_DT_S, metavar="S",
                   help=f"largest time difference when pairing truth and run by time stamp (default "
                        f"{DEFAULT_MAX_DT_S:g} s, evo's t_max_diff)")
    p.add_argument("--truth-sigma", type=truth_sigma, default=(0.0, 0.0), metavar="POS_M[,ROT_RAD]",
                   help="the truth's own error (std per axis), added to the pose covariance before the NEES "
                        "(default 0)")
    p.add_argument("--plots", type=argtypes.path, default=None, metavar="DIR", help="where to write PNGs (default RESULTS_DIR)")
    p.add_argument("--no-plots", action="store_true", help="print the table only")
    p.add_argument("--align", choices=ALIGNMENTS, default="se3",
                   help="alignment for the second ATE row (the first is always unaligned; against external "
                        "truth, the truth re-anchored at the first pose): se3, sim3 (with scale), posyaw, none")
    p.add_argument("--segments", type=argtypes.positive_floats, default=(10.0, 20.0, 30.0, 40.0, 50.0), metavar="M,M,...",
                   help="RPE segment lengths in metres (default 10,20,30,40,50)")
    p.add_argument("--deltas", type=_frame_deltas, default=(1, 10), metavar="K,K,...",
                   help="RPE frame deltas (default 1,10)")
    p.add_argument("--alpha", type=argtypes.significance, default=0.01, help="significance of the chi-square tests (default 0.01)")
    p.add_argument("--checkpoints", type=argtypes.positive_int, default=10, metavar="K",
                   help="number of evenly spaced frames where pose NEES is tested (default 10, Bonferroni)")
    p.set_defaults(handler=run)


def is_dataset_file(path: Path) -> bool:
    """A generated dataset (zip archive or ``.npz`` name) rather than a text trajectory."""
    return path.suffix.lower() == ".npz" or (path.is_file() and zipfile.is_zipfile(path))


def run(args: argparse.Namespace) -> int:
    if args.results_dir.is_file():  # the results (or estimate) file itself; plots go beside it
        results_path = args.results_dir
        args.results_dir = args.results_dir.parent
    elif args.results_dir.is_dir():
        results_path = args.results_dir / "results.npz"
    else:
        raise ConfigError(f"{args.results_dir}: not a directory or file (expected the --out DIR of visslam run, "
                          "its results.npz, or an estimate file: npz, TUM with or without covariance, KITTI poses)")
    if not args.no_plots and args.plots is not None:  # before the work, not after the table
        argtypes.check_can_create(args.plots, "--plots")
    if is_dataset_file(args.truth):
        return _run_generated(args, results_path)
    return _run_external(args, results_path)


def _run_generated(args: argparse.Namespace, results_path: Path) -> int:
    """Against a generated file's ground truth (every frame, the landmarks too)."""
    from visslam.eval.consistency import default_checkpoints, truth_pose_covariance
    from visslam.eval.run_eval import evaluate_run, format_evaluation
    from visslam.io.npz import load_dataset

    if args.truth_frame != "imu":
        raise ConfigError(f"--truth-frame {args.truth_frame}: {args.truth} is a generated dataset, whose truth "
                          "is of the IMU (--truth-frame imu)")
    if args.truth_times is not None:
        raise ConfigError(f"--truth-times {args.truth_times}: only for KITTI poses; {args.truth} is a generated "
                          "dataset, paired frame by frame")
    from visslam.eval.estimate_result import load_run, prepare_for_dataset

    dataset = load_dataset(args.truth)
    if dataset.ground_truth is None:
        raise DatasetError(args.truth, None, "has no ground truth (gt_* keys); eval needs a generated file")
    result = load_run(results_path, dataset.timestamps_s)
    result = prepare_for_dataset(result, dataset.timestamps_s, dataset.observations.n_landmarks, results_path)
    Q = truth_pose_covariance(*args.truth_sigma) if any(args.truth_sigma) else None
    ev = evaluate_run(result, dataset.ground_truth, alpha=args.alpha, alignment=args.align,
                      segments_m=args.segments, frame_deltas=args.deltas,
                      checkpoints=default_checkpoints(result.n_frames, args.checkpoints),
                      observations=dataset.observations, truth_covariance=Q)
    print(f"{_describe(result, results_path)}; truth {args.truth}")
    print(format_evaluation(ev), flush=True)
    if not args.no_plots:
        from visslam.plot.run_report import write_run_plots

        _plots(args, lambda out: write_run_plots(result, dataset.ground_truth, ev, out, args.alpha))
    return 0


def _run_external(args: argparse.Namespace, results_path: Path) -> int:
    """Against external truth poses (TUM or KITTI): paired frames only, no landmark truth."""
    from visslam.eval.consistency import truth_pose_covariance
    from visslam.eval.estimate_result import load_run
    from visslam.eval.external_truth import evaluate_against_poses, format_truth_evaluation, pair_truth
    from visslam.io.trajectory_files import read_pose_file, read_times_file

    pose_file = read_pose_file(args.truth)
    times = read_times_file(args.truth_times) if args.truth_times is not None else None
    # KITTI estimate poses take the truth's times (line k = frame k), else the frame index
    result = load_run(results_path, times)
    if result.info.get("time_stamps") == "frame index" and pose_file.kind == "tum":
        raise ConfigError(f"{results_path}: KITTI poses have no time stamps to pair with the TUM truth "
                          f"{args.truth}; write the estimate as TUM lines (t x y z qx qy qz qw)")
    if args.truth_frame == "cam" and result.imu_T_cam is None:
        raise DatasetError(results_path, "imu_T_cam", "missing: --truth-frame cam compares camera poses through "
                                                      "the run's extrinsic (rerun visslam run to record it)")
    truth = pair_truth(pose_file, result.timestamps_s, body=args.truth_frame, max_dt_s=args.max_dt,
                       times_s=times, times_name=f"--truth-times {args.truth_times}")
    Q = truth_pose_covariance(*args.truth_sigma) if any(args.truth_sigma) else None
    ev = evaluate_against_poses(result, truth, alpha=args.alpha, alignment=args.align, segments_m=args.segments,
                                frame_deltas=args.deltas, checkpoint_count=args.checkpoints, truth_covariance=Q)
    kind = "TUM" if pose_file.kind == "tum" else "KITTI poses"
    print(f"{_describe(result, results_path)}; truth {args.truth} ({kind}, {pose_file.n_poses} poses)")
    print(format_truth_evaluation(ev), flush=True)
    if not args.no_plots:
        from visslam.plot.run_report import write_truth_plots

        _plots(args, lambda out: write_truth_plots(result, ev, out, args.alpha))
    return 0


def _describe(result, results_path: Path) -> str:
    if result.info.get("filter") == "external":
        conv = result.info.get("covariance_convention", "right")
        cov = (f"pose covariance {conv}" + (" (converted to right)" if conv != "right" else "")
               if result.info.get("pose_covariance") != "none" else "no pose covariance")
        return (f"{results_path}: estimate of an external filter, {result.n_frames} poses, {cov}, "
                f"{int(result.landmark_initialized.sum())} landmarks mapped")
    variant = (f", filter {result.info.get('filter', 'ekf')}, landmarks {result.info.get('landmark_chart', 'cartesian')}"
               f"{msckf_options.describe(result.info)}" if result.mode == "slam" else "")
    return (f"{results_path}: mode {result.mode}{variant}, {result.n_frames} frames, "
            f"{int(result.landmark_initialized.sum())} landmarks mapped")


def _plots(args: argparse.Namespace, write) -> None:
    out = args.plots if args.plots is not None else args.results_dir
    try:
        for path in write(out):
            print(f"wrote {path}", file=sys.stderr)
    except OSError as exc:  # the table is already printed; say which folder failed
        raise ConfigError(f"{out}: cannot write plots ({exc.strerror or exc})") from None
