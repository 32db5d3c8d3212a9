"""``visslam benchmark FILE --truth POSES --out DIR``: every estimator on one file against its truth.

Runs each row as ``visslam run`` or ``visslam smooth`` would (dead reckoning, every SLAM variant x
landmark chart, the course's EKF on the file as given, the batch), scores each as ``visslam eval
--truth POSES`` does, prints one table and writes benchmark.md, benchmark.csv, rows/NAME.tum and
topview.png into DIR as one set.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from collections.abc import Callable
from pathlib import Path

from visslam.cli import argtypes
from visslam.errors import ConfigError
from visslam.eval.association import DEFAULT_MAX_DT_S

BENCHMARK_SET = ("benchmark.md", "benchmark.csv", "topview.png", "rows")


def register(sub: argparse._SubParsersAction) -> None:
    from visslam.cli.eval import TRUTH_FRAMES, truth_sigma
    from visslam.cli.run import add_filter_options

    p = sub.add_parser("benchmark", help="every estimator on one file against its truth poses: one table, "
                                         "trajectories, top view", description=__doc__)
    p.add_argument("file", help="course npz file (format A or B, real or generated)")
    p.add_argument("--truth", type=argtypes.path, required=True, metavar="FILE",
                   help="truth poses: a TUM file (t x y z qx qy qz qw) or KITTI odometry poses (12 numbers per line)")
    p.add_argument("--truth-frame", choices=TRUTH_FRAMES, default="imu",
                   help="what the truth poses are of: imu (default) or cam, the left camera (KITTI's are cam0's), "
                        "compared through each run's extrinsic")
    p.add_argument("--truth-times", type=argtypes.path, default=None, metavar="TIMES.txt",
                   help="time stamps of KITTI poses (times.txt); without it truth line k = run frame k")
    p.add_argument("--max-dt", type=argtypes.nonnegative_float, default=DEFAULT_MAX_DT_S, metavar="S",
                   help=f"largest time difference when pairing by time stamp (default {DEFAULT_MAX_DT_S:g} s)")
    p.add_argument("--truth-sigma", type=truth_sigma, default=(0.0, 0.0), metavar="POS_M[,ROT_RAD]",
                   help="the truth's own error (std per axis), added to the pose covariance before the NEES (default 0)")
    p.add_argument("-o", "--out", type=argtypes.path, required=True, metavar="DIR",
                   help="write benchmark.md, benchmark.csv, rows/NAME.tum and topview.png here")
    p.add_argument("--rows", default=None, metavar="NAME,NAME,...",
                   help="rows to run, in this order (default all: predict, FILTER-CHART for every --filter and "
                        "--landmark-chart of visslam run, e.g. inekf-inverse_depth (the default) or ekf-cartesian, "
                        "course-ekf, batch)")
    p.add_argument("--no-batch", action="store_true", help="leave out the batch row (visslam smooth, minutes)")
    p.add_argument("-q", "--quiet", action="store_true", help="no line per row on stderr")
    add_filter_options(p, choose_variant=False)  # each row sets its own filter and chart
    p.set_defaults(handler=handle)


def _dests(add: Callable[[argparse.ArgumentParser], None]) -> set[str]:
    """The option names (dests) an ``add_*_options`` function defines."""
    p = argparse.ArgumentParser(add_help=False)
    add(p)
    return {a.dest for a in p._actions}


def row_configs(args: argparse.Namespace, rows, dataset) -> list:
    """Each row's FilterConfig on ``dataset``, built by ``visslam run``'s ``build_config`` from the
    options given (``args``, with :func:`add_filter_options`'s dests) and the row's overrides."""
    from visslam.cli.run import add_filter_options, add_noise_options, build_config
    from visslam.eval import benchmark as B

    run_options, noise_options = _dests(add_filter_options), _dests(add_noise_options)
    return [build_config(argparse.Namespace(**B.row_options(vars(args), r, run_options, noise_options)), dataset)
            for r in rows]


def row_progress(prog: str):
    """A :func:`visslam.eval.benchmark.run_rows` callback printing one line per row on stderr."""
    def report(score) -> None:
        print(f"{prog}: {score.name}: ATE se3 {score.ate_m:.3f} m, {score.wall_s:.1f} s; extrinsic "
              f"{score.fix_extrinsic}", file=sys.stderr, flush=True)
    return report


def handle(args: argparse.Namespace) -> int:
    from visslam.cli.eval import is_dataset_file
    from visslam.cli.run import prepare_out_dir
    from visslam.eval import benchmark as B
    from visslam.eval.consistency import truth_pose_covariance
    from visslam.eval.external_truth import format_pairing, pair_truth
    from visslam.io.npz import load_dataset
    from visslam.io.trajectory_files import read_pose_file, read_times_file

    t_start = time.perf_counter()
    rows = B.select_rows(args.rows, batch=not args.no_batch)
    if B.BATCH in rows:
        from visslam.batch.gtsam_module import require_gtsam

        require_gtsam()
    if is_dataset_file(args.truth):
        raise ConfigError(f"--truth {args.truth}: a generated dataset; the benchmark scores against truth poses "
                          "(TUM or KITTI), e.g. its gt_world_T_imu written as TUM (visslam.io.results.save_tum)")
    dataset = load_dataset(args.file)
    pose_file = read_pose_file(args.truth)
    if args.truth_times is not None and pose_file.kind == "tum":
        raise ConfigError(f"--truth-times {args.truth_times}: {args.truth} is a TUM file, which carries its own "
                          "time stamps; a times file goes with KITTI poses")
    times = read_times_file(args.truth_times) if args.truth_times is not None else None
    truth = pair_truth(pose_file, dataset.timestamps_s, body=args.truth_frame, max_dt_s=args.max_dt, times_s=times,
                       times_name=f"--truth-times {args.truth_times}")
    Q = truth_pose_covariance(*args.truth_sigma) if any(args.truth_sigma) else None
    configs = row_configs(args, rows, dataset)  # every option error before any work
    prepare_out_dir(args.out)

    load_before = os.getloadavg()
    results, evaluations, scores = B.run_rows(rows, configs, dataset, truth, Q,
                                              on_row=None if args.quiet else row_progress("visslam benchmark"))
    load_after = os.getloadavg()

    frame = "the left camera" if args.truth_frame == "cam" else "the IMU"
    title = f"visslam benchmark: {Path(args.file).name} against {args.truth.name} (poses of {frame})"
    table = B.format_table(scores)
    total = time.perf_counter() - t_start
    notes = [format_pairing(truth) + f"; truth path {evaluations[0].drift.path_m:.1f} m",
             "ATE se3: position and rotation RMSE after aligning each estimate onto the truth (Umeyama, no scale, "
             "evo -a); origin: the truth re-anchored at the first pair (evo --align_origin); KITTI: the devkit's "
             "odometry error over 100..800 m; final drift after the origin alignment, in % of the truth path",
             B.nees_intervals(scores) + (f"; truth sigma {args.truth_sigma[0]:g} m, {args.truth_sigma[1]:g} rad "
                                         "added" if Q is not None else ""),
             "ms/frame: the estimator's own time (the result's, without the extrinsic check); wall: the row's run, "
             f"extrinsic check and evaluation; the whole benchmark {total:.1f} s",
             f"topview.png: positions x-y of {frame} after the se3 alignment of the ATE (the run's world: the IMU "
             "at frame 0)"]
    machine = B.machine_lines(load_before, load_after, _extra_versions(rows, B.BATCH))
    command_line = " ".join(shlex.quote(a) for a in getattr(args, "command_line", ["visslam", "benchmark"]))
    md = B.benchmark_markdown(title, command_line, table, notes, B.row_lines(rows, scores, results), machine)
    truth_xy, tracks = B.topview_tracks(evaluations)
    labels = [B.legend_label(s) for s in scores]
    write_outputs(args.out, md, B.format_csv(scores), rows, results, truth_xy, list(zip(labels, tracks)),
                  f"{Path(args.file).name}: every row se3-aligned onto the truth ({frame})")
    print("\n".join([title, "", table, "", *notes, *machine[:2],
                     f"wrote {args.out}/benchmark.md, benchmark.csv, topview.png, rows/*.tum"]))
    return 0


def _extra_versions(rows, batch_row) -> dict[str, str]:
    if batch_row not in rows:
        return {}
    from visslam.batch.gtsam_module import gtsam_version

    return {"gtsam": gtsam_version()}


def write_outputs(out: Path, md: str, csv_text: str, rows, results, truth_xy, tracks, title: str) -> None:
    """Write the set into ``out`` as one unit (:func:`visslam.io.output_set.commit_output_set`).

    Raises
    ------
    ConfigError
        one line naming the folder when a write fails (e.g. disk full).
    """
    from visslam.io.output_set import commit_output_set
    from visslam.io.results import save_tum
    from visslam.plot.benchmark import save_benchmark_topview

    def write(folder: Path) -> None:
        (folder / "benchmark.md").write_text(md)
        (folder / "benchmark.csv").write_text(csv_text)
        (folder / "rows").mkdir()
        for row, result in zip(rows, results):
            save_tum(folder / "rows" / f"{row.name}.tum", result.timestamps_s, result.world_T_imu)
        save_benchmark_topview(folder / "topview.png", truth_xy, tracks, title=title)

    try:
        commit_output_set(out, write, BENCHMARK_SET)
    except OSError as exc:
        raise ConfigError(f"--out {out}: writing the benchmark failed ({exc.strerror or exc})") from None
