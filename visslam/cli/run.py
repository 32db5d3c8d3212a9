"""``visslam run DATA.npz --mode predict|mapping|slam --out DIR``: run a filter on a file."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from visslam.cli import argtypes
from visslam.errors import ConfigError, DatasetError
from visslam.filter.result import MODES, FilterResult
from visslam.io.dataset import Dataset


def _defaults() -> str:
    from visslam.filter import noise

    return (f"{noise.DEFAULT_SIGMA_LINEAR_VELOCITY:g} m/s, {noise.DEFAULT_SIGMA_ANGULAR_VELOCITY:g} rad/s, "
            f"{noise.DEFAULT_SIGMA_PIXEL:g} px")


def add_noise_options(p: argparse.ArgumentParser) -> None:
    """Options shared by ``run``, ``bench`` and ``smooth``: config file, noise overrides, extrinsic fix."""
    p.add_argument("--config", type=argtypes.path, default=None, metavar="TOML",
                   help="config file: [noise] sigma_linear_velocity, sigma_angular_velocity, sigma_pixel "
                        "(1 or 3/4 values); [filter] variant, landmark_chart, covariance_update, "
                        "gate_probability, min_disparity_px, min_depth_m, fix_extrinsic, velocity_frame, "
                        "initial_pose_sigma, track_policy, split_after, landmark_init, robust, huber_k, student_nu, "
                        "observation_noise, age_step_px, msckf_window, msckf_min_track. "
                        f"Files without noise parameters (the real ones) default to {_defaults()}")
    p.add_argument("--sigma-v", type=argtypes.floats, default=None, metavar="S[,S,S]",
                   help="linear velocity noise std per sample (m/s), 1 or 3 values")
    p.add_argument("--sigma-w", type=argtypes.floats, default=None, metavar="S[,S,S]",
                   help="angular velocity noise std per sample (rad/s), 1 or 3 values")
    p.add_argument("--sigma-px", type=argtypes.floats, default=None, metavar="S[,S,S,S]",
                   help="pixel noise std (px) of uL,vL,uR,vR, 1 or 4 values")
    from visslam.filter.config import EXTRINSIC_FIXES

    p.add_argument("--fix-extrinsic", choices=EXTRINSIC_FIXES, default=None,
                   help="extrinsic fixes: auto (the doctor's rotation and translation checks decide; default), none, "
                        "flip (mirrored rotation), invert-translation (t <- -R t on the stored matrix), or both")
    add_velocity_frame_option(p)


def add_velocity_frame_option(p: argparse.ArgumentParser) -> None:
    """``--velocity-frame``: shared by run, bench, smooth and montecarlo."""
    p.add_argument("--velocity-frame", choices=("auto", "body", "level"), default=None,
                   help="frame of the file's linear velocities: body (the course's convention), level "
                        "(heading-only, KITTI's OXTS vf/vl/vu) or auto (the velocity-frame doctor decides, "
                        "body when it cannot tell; default), or the config file's [filter] velocity_frame")


def velocity_frame_choice(args: argparse.Namespace, config_path) -> str:
    """``--velocity-frame``, else the config file's ``[filter] velocity_frame``, else "auto"."""
    from visslam.filter.noise import read_toml

    if getattr(args, "velocity_frame", None) is not None:
        return args.velocity_frame
    if config_path is not None:
        value = read_toml(config_path).get("filter", {}).get("velocity_frame")
        if value is not None:
            return value
    return "auto"


def add_filter_options(p: argparse.ArgumentParser, *, choose_variant: bool = True) -> None:
    """Options shared by ``run``, ``bench`` and ``benchmark``: :func:`add_noise_options`, the
    filter's gate and :func:`add_variant_options` (without ``--filter`` and ``--landmark-chart``
    when ``choose_variant`` is False: ``benchmark``'s rows choose them)."""
    add_noise_options(p)
    p.add_argument("--gate-probability", type=argtypes.unit_interval, default=None, metavar="P",
                   help="chi-square gate probability of the per-landmark NIS test (default 0.999)")
    p.add_argument("--min-disparity", type=argtypes.nonnegative_float, default=None, metavar="PX",
                   help="skip observations with disparity at or below this (default 1 px)")
    add_variant_options(p, choose_variant=choose_variant)
    add_track_policy_options(p)


def add_track_policy_options(p: argparse.ArgumentParser) -> None:
    """``--track-policy``, ``--split-after`` and the msckf window options: shared by run, bench and montecarlo."""
    from visslam.filter.track_policy import DEFAULT_SPLIT_AFTER, DEFAULT_TRACK_POLICY, TRACK_POLICIES

    p.add_argument("--track-policy", choices=TRACK_POLICIES, default=None,
                   help=f"what consecutive gate rejections of a landmark mean: split (its column changed "
                        f"feature: end the landmark, start a new one) or keep; default {DEFAULT_TRACK_POLICY}")
    p.add_argument("--split-after", type=argtypes.positive_int, default=None, metavar="N",
                   help=f"consecutive rejections that split a column (default {DEFAULT_SPLIT_AFTER})")
    p.add_argument("--msckf-window", dest="msckf_window", type=argtypes.positive_int, default=None, metavar="N",
                   help="msckf only: pose clones in the sliding window, 2-100 (default 20)")
    p.add_argument("--msckf-min-track", dest="msckf_min_track", type=argtypes.positive_int, default=None,
                   metavar="N", help="msckf only: observations a feature track needs to be used, 2-100 (default 3)")
    add_observation_options(p)


def add_observation_options(p: argparse.ArgumentParser) -> None:
    """``--landmark-init``, ``--robust`` (``--huber-k``, ``--student-nu``), ``--observation-noise``
    (``--age-step-px``): shared by run, bench and montecarlo."""
    from visslam.filter.gate import ROBUST_WEIGHTS
    from visslam.filter.landmark_init import DEFAULT_LANDMARK_INIT, LANDMARK_INITS
    from visslam.filter.observation_noise import OBSERVATION_NOISES

    p.add_argument("--landmark-init", choices=LANDMARK_INITS, default=None,
                   help="when a new landmark enters the state: immediate (its first observation), two-view "
                        "(initialized from its first observation, mapped only once its first update passes the "
                        "gate) or delayed (the first observation held until a second one agrees); "
                        f"default {DEFAULT_LANDMARK_INIT}")
    p.add_argument("--robust", choices=ROBUST_WEIGHTS, default=None,
                   help="robust weights of the accepted observations: none (Gaussian; default), huber, student-t")
    p.add_argument("--huber-k", type=argtypes.positive_float, default=None, metavar="K",
                   help="Huber threshold in standard deviations of the whitened innovation (default 3)")
    p.add_argument("--student-nu", type=argtypes.positive_float, default=None, metavar="NU",
                   help="Student-t degrees of freedom (default 5)")
    p.add_argument("--observation-noise", choices=OBSERVATION_NOISES, default=None,
                   help="each observation's pixel noise: constant (default) or age (V + age * step^2)")
    p.add_argument("--age-step-px", type=argtypes.floats, default=None, metavar="S[,S,S,S]",
                   help="drift step per frame (px) of uL,vL,uR,vR for --observation-noise age, 1 or 4 values")


def add_variant_options(p: argparse.ArgumentParser, *, choose_variant: bool = True) -> None:
    """``--filter``, ``--covariance-update`` and ``--landmark-chart``: shared by run, bench and
    montecarlo (``--covariance-update`` only when ``choose_variant`` is False)."""
    from visslam.filter.charts import CHARTS
    from visslam.filter.names import RENAMED_VARIANTS, renamed_variant_hint
    from visslam.filter.update import COVARIANCE_FORMS
    from visslam.filter.variants import DEFAULT_VARIANT, VariantName

    if choose_variant:
        p.add_argument("--filter", dest="variant", choices=argtypes.Renamed([v.value for v in VariantName], RENAMED_VARIANTS),
                       action=argtypes.RefuseRenamed, hint=renamed_variant_hint, default=None,
                       help=f"SLAM filter variant: ekf (standard), fej (first-estimate Jacobians), inekf "
                            f"(invariant EKF), msckf (sliding window, no map); default {DEFAULT_VARIANT} or the "
                            f"config file's [filter] variant")
    p.add_argument("--covariance-update", choices=COVARIANCE_FORMS, default=None,
                   help="covariance form of the SLAM update (default symmetric; joseph is the reference form)")
    if choose_variant:
        p.add_argument("--landmark-chart", choices=tuple(CHARTS), default=None,
                       help="SLAM landmark coordinates: anchored inverse depth (default) or world points "
                            "(cartesian); or the config file's [filter] landmark_chart")


def variant_options(args: argparse.Namespace) -> dict[str, object]:
    """The variant and track-policy flags that were given, as FilterConfig options."""
    return {k: v for k in ("variant", "covariance_update", "landmark_chart", "track_policy", "split_after",
                           "msckf_window", "msckf_min_track")
            if (v := getattr(args, k, None)) is not None}


OBSERVATION_FLAGS = (("landmark_init", "--landmark-init"), ("robust", "--robust"), ("huber_k", "--huber-k"),
                     ("student_nu", "--student-nu"), ("observation_noise", "--observation-noise"),
                     ("age_step_px", "--age-step-px"))


def with_observation_options(config, args: argparse.Namespace):
    """``config`` with the flags of :func:`add_observation_options` that were given, one at a
    time so that an error names the flag."""
    for field_name, flag in OBSERVATION_FLAGS:
        if (value := getattr(args, field_name, None)) is not None:
            config = config.with_options({field_name: value}, source=flag)
    return config


def build_config(args: argparse.Namespace, dataset: Dataset):
    """Noise from the dataset (or defaults) <- TOML file <- command-line flags."""
    from visslam.filter.config import FilterConfig, load_config
    from visslam.filter.noise import from_dataset, read_toml

    config = FilterConfig(noise=from_dataset(dataset))
    toml_fix = None
    if args.config is not None:
        config = load_config(args.config, config)
        toml_fix = read_toml(args.config).get("filter", {}).get("fix_extrinsic")
    noise = config.noise
    for field_name, flag, value in (("sigma_linear_velocity", "--sigma-v", args.sigma_v),
                                    ("sigma_angular_velocity", "--sigma-w", args.sigma_w),
                                    ("sigma_pixel", "--sigma-px", args.sigma_px)):
        if value is None:
            continue
        try:
            noise = noise.with_overrides({field_name: value}, source="cli", origin=flag)
        except ConfigError as exc:  # name the flag the user typed, not the internal field
            raise ConfigError(str(exc).replace(f"noise field '{field_name}'", "value")) from None
    config = replace(config, noise=noise)
    for field_name, flag, value in (("fix_extrinsic", "--fix-extrinsic", args.fix_extrinsic or toml_fix or "auto"),
                                    ("velocity_frame", "--velocity-frame", velocity_frame_choice(args, args.config)),
                                    ("gate_probability", "--gate-probability", getattr(args, "gate_probability", None)),
                                    ("min_disparity_px", "--min-disparity", getattr(args, "min_disparity", None)),
                                    ("poses", "--poses", getattr(args, "poses", None))):
        if value is not None:  # one at a time, so an error names the flag that was typed
            config = config.with_options({field_name: value}, source=flag)
    return with_observation_options(config.with_options(variant_options(args), source="command line"), args)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run the EKF (predict, mapping or slam) on a dataset file")
    p.add_argument("file", help="course npz file (format A or B, real or generated)")
    p.add_argument("--mode", choices=MODES, default="slam", help="predict, mapping or slam (default slam)")
    p.add_argument("--poses", choices=("deadreckoning", "truth"), default=None,
                   help="mapping mode: hold poses at dead reckoning (default) or the file's ground truth")
    p.add_argument("-o", "--out", type=argtypes.path, default=None, metavar="DIR",
                   help="write results.npz, trajectory.tum and topview.png here")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    add_filter_options(p)
    p.set_defaults(handler=handle)


def summary_lines(result: FilterResult, dataset: Dataset, dead_reckoning: np.ndarray | None) -> list[str]:
    """The one-screen summary printed at the end of a run (frames/s, landmarks mapped, ATE).

    Parameters
    ----------
    result : FilterResult
    dataset : Dataset the run used (ground truth, when present, gives the ATE lines)
    dead_reckoning : (N, 4, 4) dead-reckoned poses to compare with, or None
    """
    N, M = result.n_frames, int(result.landmark_initialized.shape[0])
    duration = float(dataset.timestamps_s[-1] - dataset.timestamps_s[0]) if N > 1 else 0.0
    wall = result.wall_time_s
    variant = ""
    if result.mode == "slam" and "filter" in result.info:
        variant = f", filter {result.info['filter']}, landmarks {result.info.get('landmark_chart', 'cartesian')}"
    lines = [
        f"mode {result.mode}{variant}: {N} frames, {len(dataset.observations)} observations, {M} landmarks",
        (f"time {wall:.2f} s: {1e3 * wall / max(N, 1):.2f} ms/frame, {N / max(wall, 1e-9):.0f} frames/s, "
         f"real-time factor {duration / max(wall, 1e-9):.1f}x"),
        (f"landmarks mapped {int(result.landmark_initialized.sum())}/{M}; observations: "
         f"{int(result.n_updates.sum())} updates, {int(result.n_initialized.sum())} initializations, "
         f"{int(result.n_rejected.sum())} rejected by the gate, "
         + (f"{int(result.n_split.sum())} split their track, " if result.n_split is not None else "")
         + f"{int(result.n_skipped.sum())} skipped"),
    ]
    if result.nis.size:
        lines.append(f"mean NIS {float(np.mean(result.nis)):.2f} (4 expected when consistent)")
    for key in ("noise", "fix_extrinsic", "velocity_frame", "track_policy", "landmark_init", "robust", "observation_noise"):
        if key in result.info:
            lines.append(f"{key}: {result.info[key]}")
            if result.info[key].startswith("auto") and f"{key}_s" in result.info:
                lines[-1] += f"; check took {result.info[f'{key}_s']} s (not in the time above)"
    p = result.world_T_imu[-1, :3, 3]
    lines.append(f"final position [{p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}] m")
    gt = dataset.ground_truth
    if gt is not None:
        from visslam.eval.metrics import ate

        lines.append(f"ATE position RMSE {ate(result.world_T_imu, gt.world_T_imu).position_rmse_m:.3f} m"
                     + (f" (dead reckoning {ate(dead_reckoning, gt.world_T_imu).position_rmse_m:.3f} m)"
                        if dead_reckoning is not None else ""))
    return lines


RUN_SET = ("results.npz", "trajectory.tum", "topview.png")


def prepare_out_dir(out: Path) -> None:
    """Check, before any work, that the output set can be committed at ``out`` (so a run is
    never lost at the end). Nothing is created: the folder appears only with a complete set.

    Raises
    ------
    ConfigError
        one line naming the folder when it cannot be created or written.
    """
    argtypes.check_can_create(out, "--out")
    argtypes.check_can_create(out.resolve().parent, "--out")  # the set is staged beside the folder


def write_outputs(out: Path, result: FilterResult, dataset: Dataset, dead_reckoning_world_T_imu: np.ndarray,
                  title: str) -> None:
    """Write ``results.npz``, ``trajectory.tum`` and ``topview.png`` into ``out`` as one unit
    (:func:`visslam.io.output_set.commit_output_set`): a reader sees the previous set or this one.

    Raises
    ------
    ConfigError
        one line naming the folder when a write fails (e.g. disk full).
    """
    from visslam.io.output_set import commit_output_set
    from visslam.io.results import save_result, save_tum
    from visslam.plot.run_report import PLOT_NAMES  # eval's plots of the old run go with it
    from visslam.plot.topview import save_topview  # matplotlib only when a plot is wanted

    gt = dataset.ground_truth

    def write(folder: Path) -> None:
        save_result(result, folder / "results.npz")
        save_tum(folder / "trajectory.tum", result.timestamps_s, result.world_T_imu)
        save_topview(folder / "topview.png", result, dead_reckoning_world_T_imu=dead_reckoning_world_T_imu,
                     gt_world_T_imu=None if gt is None else gt.world_T_imu,
                     gt_m_world=None if gt is None else gt.m_world, title=title)

    try:
        commit_output_set(out, write, RUN_SET + PLOT_NAMES)
    except OSError as exc:
        raise ConfigError(f"--out {out}: writing the results failed ({exc.strerror or exc})") from None


def report_checks(prog: str, config, info: dict[str, str]) -> None:
    """Say on stderr what the automatic checks decided (extrinsic fix, velocity frame)."""
    if config.fix_extrinsic == "auto":
        print(f"{prog}: extrinsic {info['fix_extrinsic']}", file=sys.stderr)
    if config.velocity_frame == "auto":
        print(f"{prog}: velocity frame {info['velocity_frame']}", file=sys.stderr)


def handle(args: argparse.Namespace) -> int:
    from visslam.filter.predict import dead_reckoning
    from visslam.filter.run import initial_pose, run_filter
    from visslam.io.npz import load_dataset
    from visslam.progress import Progress

    if args.poses == "truth" and args.mode != "mapping":
        raise ConfigError("--poses applies to --mode mapping only")
    dataset = load_dataset(args.file)
    config = build_config(args, dataset)
    if args.mode == "mapping" and config.poses == "truth" and dataset.ground_truth is None:
        raise DatasetError(args.file, "gt_world_T_imu", "mapping with --poses truth needs ground truth")
    if args.out is not None:  # last check before the run
        prepare_out_dir(args.out)
    with Progress(dataset.n_frames, args.mode, enabled=not args.quiet) as bar:
        result = run_filter(dataset, args.mode, config, progress=lambda done, total: bar.update(done))
    report_checks("visslam run", config, result.info)
    if args.mode != "slam" and args.variant is not None:
        print(f"visslam run: note: --filter {config.variant} has no effect in {args.mode} mode "
              "(every variant predicts and maps alike)", file=sys.stderr)
    dr = dead_reckoning(initial_pose(dataset), dataset.twists_imu, dataset.tau_s, result.info["velocity_frame_used"])
    if args.out is not None:
        write_outputs(args.out, result, dataset, dr, title=f"{Path(args.file).name}: {args.mode}")
    lines = summary_lines(result, dataset, dr if args.mode != "predict" else None)
    if args.out is not None:
        lines.append(f"wrote {args.out}/results.npz, trajectory.tum, topview.png")
    else:
        lines.append("nothing written (give --out DIR to keep results.npz, trajectory.tum and topview.png)")
    print("\n".join(lines))
    return 0
