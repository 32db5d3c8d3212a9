"""``simgen`` command line: ``generate`` a dataset file, ``preview`` a top view, ``render``
stereo images, ``bench`` / ``bench-render`` timing.

Any :class:`visslam.errors.VisslamError` (a bad scenario, a bad file) becomes one line on
stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from visslam.cli import argtypes
from visslam.cli.argtypes import positive_int
from visslam.errors import ConfigError
from visslam.progress import Progress

_SEED_MAX = 2**63 - 1  # seeds are stored as int64 in the file


def seed_type(text: str) -> int:
    """A seed: an integer in [0, 2**63 - 1] (argparse turns a bad one into one line, exit 2)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if not 0 <= v <= _SEED_MAX:
        raise argparse.ArgumentTypeError(f"must be in [0, {_SEED_MAX}], got {v}")
    return v


def _check_output(path: str) -> None:
    """Fail before any work when the output path cannot be a file."""
    if Path(path).is_dir():
        raise ConfigError(f"-o {path}: is a directory (expected an output file name)")


def _generate(args: argparse.Namespace) -> int:
    from simgen.generate import generate
    from simgen.scenario import load_scenario
    from visslam.io.npz import save_dataset

    scenario = load_scenario(args.scenario)
    _check_output(args.output)
    fmt = (args.format or scenario.output.format).upper()
    with Progress(100, "generate", enabled=not args.quiet, counts=False) as bar:
        dataset = generate(scenario, args.seed, map_seed=args.map_seed, progress=bar, format=fmt)
        bar.note(f"writing {args.output}")
        path = save_dataset(dataset, args.output, format=fmt, layout=scenario.output.layout)
    o = dataset.observations
    print(
        f"{path}: format {fmt} {scenario.output.layout}, {dataset.n_frames} frames, "
        f"{dataset.n_landmarks} landmark columns, "
        f"{len(o)} observations ({len(o) / max(dataset.n_frames, 1):.1f} per frame), seed {dataset.seed}"
    )
    return 0


def _preview(args: argparse.Namespace) -> int:
    from simgen.preview import preview
    from simgen.scenario import load_scenario

    from visslam.errors import ConfigError

    _check_output(args.output)
    if not str(args.output).lower().endswith(".png"):  # the preview is a PNG: never PNG bytes under .jpg
        raise ConfigError(f"-o {args.output}: the preview is written as PNG; name it *.png")
    scenario = load_scenario(args.scenario)
    path = preview(scenario, args.output, seed=args.seed)
    print(path)
    return 0


def _bench(args: argparse.Namespace) -> int:
    from simgen.bench import bench, bench_scenario
    from simgen.scenario import load_scenario

    scenario = bench_scenario(load_scenario(args.scenario), args.frames, args.layout)
    for line in bench(scenario, args.repeat, args.seed, args.write):
        print(line, flush=True)
    return 0


def _render_options(args: argparse.Namespace):
    from simgen.render.sequence import RenderOptions

    return RenderOptions(
        noise_sigma_grey=args.noise,
        blur_sigma_px=args.blur,
        texture_seed=args.texture_seed,
        use_embree=False if args.no_embree else None,
    )


def parse_frames(text: str | None, n_frames: int) -> tuple[int, int]:
    """The half-open range ``--frames A:B`` (either end may be omitted) within ``[0, n_frames]``;
    None = every frame. Raises :class:`ConfigError` naming ``--frames``."""
    if text is None:
        return 0, n_frames
    try:
        a, b = argtypes.split_frame_range(text)
    except ValueError:
        raise ConfigError(f"--frames {text!r}: expected A:B (half-open range of frame indices, e.g. 0:100)") from None
    a = 0 if a is None else a
    b = n_frames if b is None else b
    if not 0 <= a < b <= n_frames:
        raise ConfigError(f"--frames {text}: need 0 <= A < B <= {n_frames} (the scenario has {n_frames} frames)")
    return a, b


def _render(args: argparse.Namespace) -> int:
    from simgen.render.sequence import prepare, render_to_dir
    from simgen.render.writer import check_output_dir
    from simgen.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    out = check_output_dir(args.output, overwrite=args.overwrite)
    frames = parse_frames(args.frames, scenario.trajectory.n_frames)
    seed = scenario.seed if args.seed is None else args.seed
    options = _render_options(args)
    setup = prepare(scenario, seed, args.map_seed, options)
    n = frames[1] - frames[0]
    with Progress(n, "render", enabled=not args.quiet) as bar:
        m = render_to_dir(
            scenario, out, seed, map_seed=args.map_seed, frames=frames, options=options, setup=setup,
            threads=args.threads, progress=bar.update,
        )
    print(
        f"{out}: frames {m['frames'][0]}:{m['frames'][1]} of {m['n_frames']} "
        f"({m['width_px']} x {m['height_px']}, {m['ray_engine']}), seed {seed}"
    )
    return 0


def _bench_render(args: argparse.Namespace) -> int:
    from simgen.render.bench import bench_render
    from simgen.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    frames = parse_frames(args.frames, scenario.trajectory.n_frames)
    seed = scenario.seed if args.seed is None else args.seed
    for line in bench_render(scenario, seed, _render_options(args), frames, args.pairs, args.repeat, args.threads):
        print(line, flush=True)
    return 0


def load_truth(args: argparse.Namespace, dataset):
    """The truth of ``--truth`` paired with ``dataset``'s frames as ``visslam eval --truth`` pairs
    it (TUM by time stamp, KITTI by ``--truth-times`` or frame index), or None without ``--truth``."""
    from visslam.cli.eval import is_dataset_file
    from visslam.eval.external_truth import pair_truth
    from visslam.io.trajectory_files import read_pose_file, read_times_file

    if args.truth is None:
        for flag, value in (("--truth-times", args.truth_times), ("--truth-frame", args.truth_frame)):
            if value is not None:
                raise ConfigError(f"{flag} {value}: needs --truth FILE")
        return None
    if is_dataset_file(args.truth):
        raise ConfigError(f"--truth {args.truth}: a dataset file; expected truth poses (TUM or KITTI poses)")
    pose_file = read_pose_file(args.truth)
    times = read_times_file(args.truth_times) if args.truth_times is not None else None
    return pair_truth(pose_file, dataset.timestamps_s, body=args.truth_frame or "imu", max_dt_s=args.max_dt,
                      times_s=times, times_name=f"--truth-times {args.truth_times}")


def _twin(args: argparse.Namespace) -> int:
    from simgen.twin import build_twin
    from visslam.io.atomic import atomic_write
    from visslam.io.npz import load_dataset

    _check_output(args.output)
    dataset = load_dataset(args.file)
    truth = load_truth(args, dataset)
    twin = build_twin(dataset, truth, seed=args.seed, iterations=args.iterations, source=Path(args.file).name)
    data = twin.text.encode("utf-8")
    path = atomic_write(args.output, lambda fh: fh.write(data))
    for line in twin.notes:
        print(line)
    last = twin.fit[-1]
    print("fit (twin at seed {}): ".format(args.seed) + ", ".join(f"{k} {v:.3g}" for k, v in last.items()))
    print(f"wrote {path}")
    return 0


SIMCHECK_SET = ("simcheck.md", "simcheck.csv")


def _simcheck(args: argparse.Namespace) -> int:
    import shlex

    from simgen import simcheck as S
    from simgen.generate import generate
    from simgen.scenario import load_scenario
    from visslam.cli.benchmark import row_configs, row_progress
    from visslam.cli.run import prepare_out_dir
    from visslam.eval import benchmark as B
    from visslam.io.npz import load_dataset

    if args.truth is None:
        raise ConfigError("--truth FILE: required (the real file's truth poses)")
    rows = B.select_rows(args.rows, batch=not args.no_batch)
    if B.BATCH in rows:
        from visslam.batch.gtsam_module import require_gtsam

        require_gtsam()
    scenario = load_scenario(args.twin)
    real = S.as_real(load_dataset(args.file))  # a generated "real" file runs as a real one would
    truth = load_truth(args, real)
    configs = row_configs(args, rows, real)  # every option error before any work
    prepare_out_dir(args.out)
    progress = None if args.quiet else row_progress("simgen simcheck (real)")
    _, _, real_scores = B.run_rows(rows, configs, real, truth, on_row=progress)
    first = scenario.seed if args.seed is None else args.seed
    seeds = [first + i for i in range(args.seeds)]
    twin_scores = []
    fmt = scenario.output.format
    for seed in seeds:
        twin = generate(scenario, seed, format=fmt)
        run_on = S.as_real(twin)
        progress = None if args.quiet else row_progress(f"simgen simcheck (twin seed {seed})")
        _, _, scores = B.run_rows(rows, row_configs(args, rows, run_on), run_on, S.twin_truth(twin), on_row=progress)
        twin_scores.append(scores)
    sim_rows = S.combine(real_scores, twin_scores)
    rk = S.ranking(sim_rows)
    table = S.format_table(sim_rows, len(seeds))
    command_line = " ".join(shlex.quote(a) for a in ["simgen", *getattr(args, "argv", ["simcheck"])])
    notes = [f"real: {Path(args.file).name} against {args.truth.name} ({args.truth_frame or 'imu'} poses, "
             f"{truth.n_pairs} pairs); twin: {Path(args.twin).name}, seeds {', '.join(map(str, seeds))}, against "
             "its own truth (IMU poses, every frame); both run without truth and noise parameters (a real file's "
             "defaults)",
             "ATE: se3-aligned position RMSE; drift: final position error after the origin alignment, in % of "
             "the truth path; twin columns: the mean over the seeds; ratio = real / twin",
             *S.format_ranking(rk), S.verdict(sim_rows, rk)]
    md = "\n".join([f"# simgen simcheck: {Path(args.file).name} vs its twin {Path(args.twin).name}", "", "```",
                    command_line, "```", "", table, "", *notes]) + "\n"
    csv_text = S.format_csv(sim_rows)

    def write(folder: Path) -> None:
        (folder / "simcheck.md").write_text(md)
        (folder / "simcheck.csv").write_text(csv_text)

    from visslam.io.output_set import commit_output_set

    try:
        commit_output_set(args.out, write, SIMCHECK_SET)
    except OSError as exc:
        raise ConfigError(f"--out {args.out}: writing the check failed ({exc.strerror or exc})") from None
    print("\n".join([table, "", *notes, f"wrote {args.out}/simcheck.md, simcheck.csv"]))
    return 0


def add_truth_options(p: argparse.ArgumentParser) -> None:
    """``--truth``, ``--truth-frame``, ``--truth-times``, ``--max-dt`` as ``visslam eval`` has them."""
    from visslam.cli.eval import TRUTH_FRAMES
    from visslam.eval.association import DEFAULT_MAX_DT_S

    p.add_argument("--truth", type=argtypes.path, default=None, metavar="FILE",
                   help="truth poses: a TUM file (t x y z qx qy qz qw) or KITTI odometry poses (12 numbers per line)")
    p.add_argument("--truth-frame", choices=TRUTH_FRAMES, default=None,
                   help="what the truth poses are of: imu (default) or cam, the left camera (KITTI's are cam0's), "
                        "carried to the IMU by the file's extrinsic after the doctor's fixes")
    p.add_argument("--truth-times", type=argtypes.path, default=None, metavar="TIMES.txt",
                   help="time stamps of KITTI poses (times.txt); without it truth line k = frame k")
    p.add_argument("--max-dt", type=argtypes.nonnegative_float, default=DEFAULT_MAX_DT_S, metavar="S",
                   help=f"largest time difference when pairing by time stamp (default {DEFAULT_MAX_DT_S:g} s)")


def build_parser() -> argparse.ArgumentParser:
    """The ``simgen`` parser with its ``generate``, ``preview`` and ``bench`` commands."""
    from importlib.metadata import PackageNotFoundError, version

    p = argparse.ArgumentParser(
        prog="simgen", description="synthetic stereo + IMU datasets from scenario files"
    )
    try:
        v = version("visslam")  # simgen ships in the visslam distribution
    except PackageNotFoundError:
        v = "unknown"
    p.add_argument("--version", action="version", version=f"simgen {v}")
    sub = p.add_subparsers(dest="command", required=True)
    g = sub.add_parser("generate", help="write the dataset of a scenario as a course npz file")
    g.add_argument("scenario", help="scenario TOML file")
    g.add_argument("-o", "--output", "--out", required=True, help="output .npz (written atomically)")
    g.add_argument("--seed", type=seed_type, default=None, help="seed (default: the scenario's)")
    g.add_argument(
        "--map-seed",
        type=seed_type,
        default=None,
        help="seed of the map and trajectory only (noise and tracks follow --seed)",
    )
    g.add_argument(
        "--format",
        type=str.upper,
        choices=["A", "B"],
        default=None,
        help="course format (default: the scenario's [output] format)",
    )
    g.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    g.set_defaults(handler=_generate)
    tw = sub.add_parser("twin", help="write a scenario whose generated file resembles a given (real) file")
    tw.add_argument("file", help="course npz file (format A or B)")
    add_truth_options(tw)
    tw.add_argument("-o", "--output", "--out", required=True, help="output scenario .toml (written atomically)")
    tw.add_argument("--seed", type=seed_type, default=0, help="the twin's seed, which the count fit generates with "
                                                              "(default 0)")
    tw.add_argument("--iterations", type=positive_int, default=6,
                    help="rounds of the count fit (one generation each; default 6)")
    tw.set_defaults(handler=_twin)
    sc = sub.add_parser("simcheck", help="the benchmark's rows on a real file and on its twin: ATE and drift "
                                         "side by side, ratios, rankings")
    sc.add_argument("file", help="the real course npz file")
    sc.add_argument("--twin", type=argtypes.path, required=True, metavar="TWIN.toml",
                    help="its twin scenario (simgen twin)")
    add_truth_options(sc)
    sc.add_argument("-o", "--out", type=argtypes.path, required=True, metavar="DIR",
                    help="write simcheck.md and simcheck.csv here (as one set)")
    sc.add_argument("--seeds", type=positive_int, default=1, help="twin files generated, seeds SEED.. (default 1)")
    sc.add_argument("--seed", type=seed_type, default=None, help="first twin seed (default: the scenario's)")
    sc.add_argument("--rows", default=None, metavar="NAME,NAME,...",
                    help="benchmark rows to run (default all; see visslam benchmark --rows)")
    sc.add_argument("--no-batch", action="store_true", help="leave out the batch row (minutes on a real file)")
    sc.add_argument("-q", "--quiet", action="store_true", help="no line per row on stderr")
    from visslam.cli.run import add_filter_options

    add_filter_options(sc, choose_variant=False)  # each row sets its own filter and chart
    sc.set_defaults(handler=_simcheck)
    v = sub.add_parser("preview", help="draw a top view (trajectory, landmarks, buildings, observations)")
    v.add_argument("scenario", help="scenario TOML file")
    v.add_argument("-o", "--output", "--out", required=True, help="output image (.png)")
    v.add_argument("--seed", type=seed_type, default=None, help="seed (default: the scenario's)")
    v.set_defaults(handler=_preview)
    b = sub.add_parser("bench", help="time generation of a scenario (median wall time, peak memory)")
    b.add_argument("scenario", help="scenario TOML file")
    b.add_argument("--repeats", "--repeat", dest="repeat", type=positive_int, default=3,
                   help="number of runs; the median is reported (default 3)")
    b.add_argument("--seed", type=seed_type, default=None, help="seed (default: the scenario's)")
    b.add_argument("--frames", type=positive_int, default=None,
                   help="override trajectory.n_frames (the sparse layout beyond the dense maximum)")
    b.add_argument("--write", action="store_true", help="also write the file (to a temporary folder)")
    b.add_argument("--layout", choices=["dense", "sparse"], default=None,
                   help="layout of --write (default: the scenario's; sparse beyond the dense maximum)")
    b.set_defaults(handler=_bench)
    r = sub.add_parser(
        "render", help="render rectified stereo images and depth of a scenario's ground truth into a folder"
    )
    r.add_argument("scenario", help="scenario TOML file")
    r.add_argument(
        "-o", "--output", "--out", required=True, help="output folder (left/, right/, depth/, render.json)"
    )
    _render_arguments(r)
    r.add_argument(
        "--map-seed",
        type=seed_type,
        default=None,
        help="seed of the map and trajectory only (as simgen generate --map-seed)",
    )
    r.add_argument("--frames", default=None, metavar="A:B", help="render frames A..B-1 only (default: all)")
    r.add_argument(
        "--overwrite", action="store_true", help="write into a folder that already holds a rendering"
    )
    r.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    r.set_defaults(handler=_render)
    br = sub.add_parser(
        "bench-render", help="time simgen render: median seconds per stereo pair incl. writing"
    )
    br.add_argument("scenario", help="scenario TOML file")
    _render_arguments(br)
    br.add_argument("--pairs", type=positive_int, default=10, help="consecutive pairs per run (default 10)")
    br.add_argument("--repeats", "--repeat", dest="repeat", type=positive_int, default=3, help="runs, spread over the frames (default 3)")
    br.add_argument("--frames", default=None, metavar="A:B", help="spread the runs over frames A..B-1")
    br.set_defaults(handler=_bench_render)
    return p


def _render_arguments(p: argparse.ArgumentParser) -> None:
    from simgen.render.sequence import RenderOptions

    d = RenderOptions()
    p.add_argument("--seed", type=seed_type, default=None, help="seed (default: the scenario's)")
    p.add_argument(
        "--noise",
        type=argtypes.nonnegative_float,
        default=d.noise_sigma_grey,
        metavar="SIGMA_GREY",
        help=f"std of Gaussian image noise in grey levels (default {d.noise_sigma_grey:g}; 0 = none)",
    )
    p.add_argument(
        "--blur",
        type=argtypes.nonnegative_float,
        default=d.blur_sigma_px,
        metavar="SIGMA_PX",
        help=f"std of the Gaussian blur in pixels (default {d.blur_sigma_px:g}; 0 = none)",
    )
    p.add_argument(
        "--texture-seed",
        type=seed_type,
        default=None,
        help="seed of the surface texture (default: derived from --map-seed, else --seed)",
    )
    p.add_argument("--no-embree", action="store_true", help="cast rays with trimesh's intersector (slow)")
    p.add_argument(
        "--threads",
        type=positive_int,
        default=1,
        help="threads shading image bands (default 1; 2 can help when both cores are free)",
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``simgen`` with ``argv`` (default: ``sys.argv[1:]``); returns the exit status."""
    from visslam.cli.entry import run_command, unwind_on_termination

    unwind_on_termination()  # SIGTERM / SIGHUP clean up like Ctrl-C
    parser = build_parser()
    args = parser.parse_args(argv)
    argtypes.check_single_values(parser, args)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # for reports
    return run_command("simgen", args)


if __name__ == "__main__":
    sys.exit(main())
