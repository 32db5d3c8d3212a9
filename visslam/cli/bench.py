"""``visslam bench FILE...``: time the filter on whole files (every frame, every feature).

Prints per file the median over ``--repeats`` runs of the filter's wall time, ms/frame,
frames/s, the real-time factor (data duration / wall time), the CPU time (less affected by
other processes on a shared machine) and the peak memory (the process's peak resident set
so far, loading included: an upper bound for each file).
"""

from __future__ import annotations

import argparse
import resource
import statistics
import sys
import time
from dataclasses import replace

from visslam.cli import argtypes
from visslam.filter.result import MODES


def register(sub: argparse._SubParsersAction) -> None:
    from visslam.cli.run import add_filter_options

    p = sub.add_parser("bench", help="time the filter on dataset files (ms/frame, real-time factor, memory)")
    p.add_argument("files", nargs="+", type=argtypes.path, help="course npz files (real or generated)")
    p.add_argument("--mode", choices=MODES, default="slam", help="filter mode (default slam)")
    p.add_argument("--repeats", "--repeat", type=argtypes.positive_int, default=3, help="runs per file; the median is reported (default 3)")
    add_filter_options(p)
    p.set_defaults(handler=handle, poses=None)


def handle(args: argparse.Namespace) -> int:
    from visslam.cli.run import build_config
    from visslam.filter.run import resolve_extrinsic, resolve_velocity_frame, run_filter
    from visslam.io.npz import load_dataset

    header = (f"{'file':<22} {'frames':>6} {'obs/fr':>6} {'load s':>6} {'wall s':>7} {'ms/frame':>8} "
              f"{'frames/s':>8} {'RT x':>6} {'cpu s':>6} {'peak RSS MB':>11}")
    print(f"visslam bench: mode {args.mode}, median of {args.repeats} runs")
    print(header)
    for path in args.files:
        t0 = time.perf_counter()
        ds = load_dataset(path)
        t_load = time.perf_counter() - t0
        config = build_config(args, ds)
        t0 = time.perf_counter()
        ds, fix = resolve_extrinsic(ds, config.fix_extrinsic)  # once, outside the timed runs
        frame, frame_info = resolve_velocity_frame(ds, config.velocity_frame)
        t_fix = time.perf_counter() - t0
        config = replace(config, fix_extrinsic="none", velocity_frame=frame)
        walls, cpus = [], []
        for _ in range(args.repeats):
            c0 = time.process_time()
            walls.append(run_filter(ds, args.mode, config).wall_time_s)
            cpus.append(time.process_time() - c0)
        rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # kB on Linux
        wall = statistics.median(walls)
        N = ds.n_frames
        duration = float(ds.timestamps_s[-1] - ds.timestamps_s[0])
        print(f"{path.name:<22} {N:>6} {len(ds.observations) / N:>6.1f} {t_load:>6.2f} {wall:>7.2f} "
              f"{1e3 * wall / N:>8.2f} {N / wall:>8.0f} {duration / wall:>6.1f} {statistics.median(cpus):>6.2f} {rss_mb:>11.0f}")
        print(f"{'':<22} runs {', '.join(f'{w:.2f}' for w in walls)} s; extrinsic {fix}, velocity frame "
              f"{frame_info} ({t_fix:.2f} s)", file=sys.stderr)
    return 0
