"""``visslam montecarlo SCENARIO.toml --runs N --mode MODE``: a Monte Carlo consistency study.

``--command 'PROGRAM ARGS {input} {output}'`` runs your own filter instead (any language): on each
run's dataset (``{input}``, a course-format npz without ground truth) it writes its estimate to
``{output}`` (docs/estimate-format.md), scored like the built-in filters; a failing run is one
line in the summary."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from visslam.cli import argtypes
from visslam.cli.argtypes import check_can_create
from visslam.cli.run import add_track_policy_options, add_variant_options, add_velocity_frame_option
from visslam.errors import ConfigError
from visslam.filter.result import MODES


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("montecarlo", help="Monte Carlo study: ATE, RPE, ANEES with chi-square verdicts",
                       description=__doc__.replace("``", ""))
    p.add_argument("scenario", type=argtypes.path, metavar="SCENARIO.toml", help="scenario file of the generator (simgen)")
    p.add_argument("--runs", type=argtypes.positive_int, required=True, help="number of runs N")
    p.add_argument("--mode", choices=MODES, default=None, help="filter mode of every run (built-in filter)")
    p.add_argument("--command", dest="user_command", default=None, metavar="'CMD {input} {output}'",
                   help="your own filter, run once per run instead of --mode: {input} is replaced by the run's "
                        "dataset (course npz, no ground truth), {output} by the estimate file it must write "
                        "(docs/estimate-format.md); split like a shell line, no shell")
    p.add_argument("--timeout", type=argtypes.positive_float, default=None, metavar="S",
                   help="with --command: wall-time limit of one run (killed after it; the run counts as failed)")
    p.add_argument("--serve", action="store_true",
                   help="with --command: the program is started once per worker and kept, reading one line "
                        "'INPUT<TAB>OUTPUT<TAB>RUN<TAB>SEED' per run on stdin and answering one line 'ok' (or "
                        "'error: WHY') on stdout; spares an interpreter its start-up on every run")
    p.add_argument("--input-layout", choices=("dense", "sparse"), default="dense",
                   help="with --command: observations in {input} as the course's dense features (4, M, N) "
                        "(default) or as the sparse obs_* keys (linear in the observations, for long runs)")
    p.add_argument("--output-name", default="estimate.npz", metavar="NAME",
                   help="with --command: the file name {output} stands for (default estimate.npz; npz or text, "
                        "told by content)")
    p.add_argument("--workers", type=argtypes.positive_int, default=None, help="local processes (default: CPU count)")
    p.add_argument("--redraw-map", action="store_true", help="draw a new map per run (default: fixed map)")
    p.add_argument("--dask", default=None, metavar="ADDRESS|local",
                   help="run on a Dask cluster (scheduler address, or 'local' for a LocalCluster)")
    p.add_argument("--generator", default=None, help="entry point in visslam.generators (default: the installed one)")
    p.add_argument("--config", type=argtypes.path, default=None, metavar="TOML", help="filter config ([noise], [filter])")
    p.add_argument("--poses", choices=("deadreckoning", "truth"), default=None,
                   help="pose source in mapping mode")
    add_variant_options(p)
    add_track_policy_options(p)
    add_velocity_frame_option(p)
    p.add_argument("--scale-w", type=argtypes.noise_scale, default=1.0, metavar="S",
                   help="multiply the dataset's matched process noise W, in [1e-6, 100] "
                        "(to see the harness catch a mistuned filter)")
    p.add_argument("--scale-v", type=argtypes.noise_scale, default=1.0, metavar="S",
                   help="multiply the dataset's matched pixel noise V, in [1e-6, 100]")
    p.add_argument("--alpha", type=argtypes.significance, default=0.01, help="family-wise significance (default 0.01)")
    p.add_argument("-o", "--out", type=argtypes.path, default=None, metavar="FILE.npz",
                   help="results (default montecarlo_<scenario>_<mode>.npz in the current directory)")
    p.add_argument("--plots", type=argtypes.path, default=None, metavar="DIR", help="write ANEES/NIS PNGs into DIR")
    p.add_argument("-q", "--quiet", "--no-progress", dest="no_progress", action="store_true",
                   help="no progress bar")
    p.add_argument("--checkpoints", type=argtypes.positive_int, default=10, metavar="K",
                   help="number of evenly spaced frames where pose NEES is tested (default 10, Bonferroni)")
    p.set_defaults(handler=run)


def _check_writable(folder: Path, what: str) -> None:
    """Fail before a long study, not after it, when ``folder`` cannot take the outputs
    (nothing is created: a study that fails leaves no empty folder)."""
    check_can_create(folder, what)


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from visslam.cli.run import variant_options, velocity_frame_choice, with_observation_options
    from visslam.eval.consistency import default_checkpoints
    from visslam.eval.montecarlo import consistency_checks, format_summary, run_montecarlo, save_montecarlo
    from visslam.filter.config import FilterConfig, load_config
    from visslam.filter.noise import noise_overrides_from_toml, read_toml

    external = None
    if args.user_command is not None:
        from visslam.eval.external_filter import parse_command

        if args.mode is not None:
            raise ConfigError("--command runs your filter instead of a built-in mode: give one of --mode, --command")
        external = parse_command(args.user_command, args.timeout, args.output_name, args.input_layout, args.serve)
    elif args.mode is None:
        raise ConfigError("give --mode MODE (a built-in filter) or --command 'CMD {input} {output}' (your own)")
    elif args.timeout is not None or args.serve:
        raise ConfigError(f"{'--timeout' if args.timeout is not None else '--serve'}: only with --command "
                          "(the built-in filters run in this toolkit)")
    config = FilterConfig()
    overrides: dict = {}
    if args.config is not None:
        config = load_config(args.config, config)  # validates both tables, keeps [filter]
        overrides = noise_overrides_from_toml(read_toml(args.config), args.config)  # on each run's own noise
    if args.poses is not None:
        config = replace(config, poses=args.poses)
    config = with_observation_options(config.with_options(variant_options(args), source="command line"), args)
    config = config.with_options({"velocity_frame": velocity_frame_choice(args, args.config)}, source="--velocity-frame")
    stem = f"montecarlo_{args.scenario.stem}_{args.mode}" + (f"_{config.variant}_{config.landmark_chart}"
                                                               if args.mode == "slam" else "")
    if external is not None:
        stem = f"montecarlo_{args.scenario.stem}_external_{Path(external.label).stem}"
    out = args.out if args.out is not None else Path(f"{stem}.npz")
    if out.is_dir():
        raise ConfigError(f"{out}: is a directory; --out names the results file (FILE.npz)")
    _check_writable(out.resolve().parent, "--out")
    if args.plots is not None:
        _check_writable(args.plots, "--plots")
    mc = run_montecarlo(args.scenario, args.runs, args.mode, config, noise_overrides=overrides, workers=args.workers,
                        redraw_map=args.redraw_map, dask=args.dask, generator=args.generator,
                        w_scale=args.scale_w, v_scale=args.scale_v, progress=not args.no_progress, external=external)
    checks = consistency_checks(mc, args.alpha, default_checkpoints(mc.timestamps_s.shape[0], args.checkpoints))
    print(format_summary(mc, checks), flush=True)  # first: a failed write must not hide the results
    try:
        save_montecarlo(mc, out, checks)
        print(f"wrote {out}", file=sys.stderr)
        if args.plots is not None:
            from visslam.plot.montecarlo import write_montecarlo_plots

            for p in write_montecarlo_plots(mc, args.plots, args.alpha):
                print(f"wrote {p}", file=sys.stderr)
    except OSError as exc:
        raise ConfigError(f"cannot write the study's outputs: {exc.strerror or exc} ({exc.filename or out})") from None
    return 0
