"""Monte Carlo consistency study: many (generate, filter, evaluate) runs of one scenario.

Per-run seeds are derived from the scenario's seed with :class:`numpy.random.SeedSequence`
(``spawn``), so a study is reproducible and independent of the number of workers. The map is
fixed (``map_seed`` = the scenario seed) unless it is redrawn per run. The generator is found
through the ``visslam.generators`` entry-point group (visslam never imports a generator by
name); it is called as ``generate(scenario_path, seed=..., map_seed=...) -> Dataset``.

Runs execute in local processes (``concurrent.futures``) or on a Dask cluster; each worker
returns only small arrays (NEES series, NIS, error summaries), never datasets.

The filter of a run is a built-in one (``mode``) or the user's own (``external``: a program
run on each dataset, or a Python plugin, :mod:`visslam.eval.external_filter`), whose estimate
is scored by the same code. A failing user filter is one line per run
(:attr:`MonteCarloResult.failures`); the other runs still count.
"""

from __future__ import annotations

import math
import os
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from visslam.errors import ConfigError, DatasetError, VisslamError
from visslam.eval import consistency as C
from visslam.eval import metrics
from visslam.eval.executors import map_dask, map_local
from visslam.eval.external_filter import CommandFilter, PluginFilter, RunFailed, stop_programs
from visslam.eval.run_eval import (POSE_DOF, checks_table, clean_landmark_nees, gate_probability, landmark_chart_nees,
                                   pose_nees_blocks)
from visslam.filter.config import FilterConfig
from visslam.filter.msckf import options as msckf_options
from visslam.filter.names import current_variant_info
from visslam.filter.noise import NoiseConfig, from_dataset
from visslam.filter.result import MODES
from visslam.io.atomic import atomic_write
from visslam.progress import Progress

GENERATOR_GROUP = "visslam.generators"
POSE_BLOCKS = tuple(POSE_DOF)  # ("pose", "position", "rotation")
DEFAULT_SEGMENTS_M = (10.0, 20.0, 50.0)
# BLAS threads per worker process: the runs are the parallelism; threads would oversubscribe.


class MonteCarloError(VisslamError):
    """A run of a study failed; the message names the run and its seed.

    Only a message, so it survives pickling back from a worker process (exceptions with
    extra constructor arguments do not).
    """


def find_generator(name: str | None = None) -> Callable[..., Any]:
    """Load a dataset generator registered in the ``visslam.generators`` entry-point group.

    Parameters
    ----------
    name : entry-point name; None picks the only one (or ``simgen`` among several)

    Raises
    ------
    ConfigError
        when no (or no such) generator is installed.
    """
    eps = {ep.name: ep for ep in entry_points(group=GENERATOR_GROUP)}
    if not eps:
        raise ConfigError(f"no dataset generator installed (entry-point group '{GENERATOR_GROUP}'); "
                          "install the project (pip install -e .) so simgen registers itself")
    if name is None:
        name = "simgen" if "simgen" in eps or len(eps) != 1 else next(iter(eps))
        if name not in eps:
            raise ConfigError(f"several generators installed ({', '.join(sorted(eps))}); choose one with --generator")
    if name not in eps:
        raise ConfigError(f"--generator '{name}': not installed (available: {', '.join(sorted(eps))})")
    return eps[name].load()


def scenario_seed(scenario_path: str | os.PathLike[str]) -> int:
    """The top-level ``seed`` of a scenario TOML (0 when absent), read without the generator."""
    p = Path(scenario_path)
    try:
        with p.open("rb") as fh:
            doc = tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such scenario file") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: is a directory, not a scenario file") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not a text file (TOML must be UTF-8)") from None
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{p}: not a valid TOML file ({exc.strerror if isinstance(exc, OSError) else exc})") from None
    seed = doc.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"{p}: field 'seed' must be an integer >= 0, got {seed!r}")
    return seed


def run_seeds(seed: int, runs: int) -> list[int]:
    """``runs`` independent 63-bit seeds spawned from ``SeedSequence(seed)``."""
    children = np.random.SeedSequence(seed).spawn(runs)
    return [int(c.generate_state(1, np.uint64)[0] >> np.uint64(1)) for c in children]


@dataclass(frozen=True)
class RunTask:
    """One Monte Carlo run (picklable: sent to worker processes)."""

    index: int
    scenario_path: str
    seed: int
    map_seed: int | None
    mode: str
    config: FilterConfig
    generator: str | None = None
    noise_overrides: tuple[tuple[str, Any], ...] = ()  # applied on top of the dataset's own noise
    w_scale: float = 1.0  # multiplies the resolved process noise covariance W (harness checks)
    v_scale: float = 1.0  # multiplies the matched pixel noise covariance V
    segments_m: tuple[float, ...] = DEFAULT_SEGMENTS_M
    external: CommandFilter | PluginFilter | None = None  # the user's filter instead of ``mode``'s


EXTERNAL_MODE = "external"  # the mode of a study of a user's filter


@dataclass(frozen=True)
class RunFailure:
    """A run whose (user's) filter failed: its summary line."""

    index: int
    seed: int
    message: str

    @property
    def line(self) -> str:
        return f"run {self.index} (seed {self.seed}): {self.message}"


@dataclass(frozen=True)
class RunOutcome:
    """What a worker sends back: small arrays only.

    Attributes
    ----------
    pose_nees : (3, N) NEES of pose, position, rotation blocks per frame (NaN when the
        mode holds poses fixed)
    landmark_nees : (M,) final landmark NEES, NaN where not initialized
    landmark_chart_nees : (M,) the same in the landmarks' chart (NaN for the Cartesian chart)
    landmark_clean_nees : (M,) the chart's (else Cartesian) NEES without outlier-initialized landmarks
    nis : (Q,) NIS of accepted updates
    rpe_translation_m, rpe_rotation_deg : (S,) RPE RMSE per segment length
    """

    index: int
    seed: int
    timestamps_s: NDArray[np.float64]
    pose_nees: NDArray[np.float64]
    landmark_nees: NDArray[np.float64]
    landmark_chart_nees: NDArray[np.float64]
    landmark_clean_nees: NDArray[np.float64]
    nis: NDArray[np.float64]
    ate_position_m: float
    ate_rotation_deg: float
    rpe_translation_m: NDArray[np.float64]
    rpe_rotation_deg: NDArray[np.float64]
    n_rejected: int
    n_skipped: int
    filter_time_s: float
    total_time_s: float
    velocity_frame: str = "body"  # the frame the run used ("auto" resolved by the run's doctor)
    no_covariance: tuple[str, ...] = ()  # quantities an external filter gave no covariance for
    gate_probability: float | None = None  # the NIS gate of the run (an external filter's declared one)


def resolve_noise(dataset: Any, overrides: tuple[tuple[str, Any], ...] = (), w_scale: float = 1.0,
                  v_scale: float = 1.0) -> NoiseConfig:
    """The noise a run's filter assumes: the dataset's own (matched) noise, then config-file
    overrides, then ``W`` scaled by ``w_scale`` and ``V`` by ``v_scale`` (covariances, so the
    sigmas scale by their square roots)."""
    noise = from_dataset(dataset).with_overrides(dict(overrides), source="config")
    if w_scale == 1.0 and v_scale == 1.0:
        return noise
    sw, sv = math.sqrt(w_scale), math.sqrt(v_scale)
    return NoiseConfig(
        sigma_linear_velocity=tuple(sw * np.asarray(noise.sigma_linear_velocity)),
        sigma_angular_velocity=tuple(sw * np.asarray(noise.sigma_angular_velocity)),
        sigma_pixel=tuple(sv * np.asarray(noise.sigma_pixel)),
        source=f"{noise.source} x (W {w_scale:g}, V {v_scale:g})",
    )


def simulate_and_filter(task: RunTask) -> RunOutcome | RunFailure:
    """Generate the run's dataset, filter it and reduce the result to :class:`RunOutcome`;
    a :class:`RunFailure` when the user's filter (``task.external``) fails.

    Raises
    ------
    MonteCarloError
        naming the run, its seed and the cause, whatever else went wrong inside.
    """
    try:
        return _simulate_and_filter(task)
    except RunFailed as exc:
        return RunFailure(task.index, task.seed, str(exc))
    except Exception as exc:  # noqa: BLE001 -- one picklable line per failed run, never a worker traceback
        raise MonteCarloError(f"run {task.index} (seed {task.seed}) failed: "
                              f"{'' if isinstance(exc, VisslamError) else type(exc).__name__ + ': '}{exc}") from None


def _simulate_and_filter(task: RunTask) -> RunOutcome:
    t0 = time.perf_counter()
    generate = find_generator(task.generator)
    dataset = generate(task.scenario_path, seed=task.seed, map_seed=task.map_seed)
    truth = dataset.ground_truth
    if truth is None:
        raise ConfigError(f"{task.scenario_path}: the generator returned no ground truth")
    if task.external is not None:
        result, filter_time = _external_result(task, dataset)
    else:
        from visslam.filter.run import run_filter  # the filter is heavy; import where it runs

        config = replace(task.config, noise=resolve_noise(dataset, task.noise_overrides, task.w_scale, task.v_scale))
        t1 = time.perf_counter()
        result = run_filter(dataset, task.mode, config)
        filter_time = time.perf_counter() - t1
    return score_run(task, dataset, result, filter_time, t0)


def _external_result(task: RunTask, dataset: Any) -> tuple[Any, float]:
    """The user's filter's estimate on ``dataset`` as a FilterResult checked against it, and
    the filter's wall time (RunFailed: one line for the summary)."""
    from visslam.eval.estimate_result import prepare_for_dataset, result_from_estimate
    from visslam.eval.external_filter import run_external

    est, elapsed = run_external(task.external, dataset, {"VISSLAM_RUN": str(task.index), "VISSLAM_SEED": str(task.seed)})
    where = task.external.output_name if isinstance(task.external, CommandFilter) else task.external.spec
    try:
        result = prepare_for_dataset(result_from_estimate(est, where), dataset.timestamps_s,
                                     dataset.observations.n_landmarks, where)
    except DatasetError as exc:
        raise RunFailed(f"bad estimate: {exc}") from None
    return result, elapsed


def score_run(task: RunTask, dataset: Any, result: Any, filter_time_s: float, t0: float) -> RunOutcome:
    """The run's :class:`RunOutcome`: the same errors and NEES for every filter, built-in or not."""
    from visslam.eval.estimate_result import missing_covariances

    truth = dataset.ground_truth
    blocks = pose_nees_blocks(result, truth)
    pose = (np.stack([blocks[b] for b in POSE_BLOCKS]) if blocks
            else np.full((len(POSE_BLOCKS), result.n_frames), np.nan))
    lm = C.landmark_nees(result.m_world, truth.m_world, result.landmark_covariance, result.landmark_initialized)
    lm_chart = landmark_chart_nees(result, truth)
    lm_clean = clean_landmark_nees(result, truth, dataset.observations, lm, lm_chart)
    err = metrics.ate(result.world_T_imu, truth.world_T_imu)
    rpe = metrics.rpe(result.world_T_imu, truth.world_T_imu, segments_m=task.segments_m, frame_deltas=())
    return RunOutcome(
        index=task.index, seed=task.seed, timestamps_s=np.asarray(result.timestamps_s, dtype=np.float64),
        pose_nees=pose, landmark_nees=lm, landmark_chart_nees=lm_chart, landmark_clean_nees=lm_clean, nis=np.asarray(result.nis, dtype=np.float64),
        ate_position_m=err.position_rmse_m, ate_rotation_deg=err.rotation_rmse_deg,
        rpe_translation_m=np.array([r.translation_rmse_m for r in rpe]),
        rpe_rotation_deg=np.array([r.rotation_rmse_deg for r in rpe]),
        n_rejected=int(np.sum(result.n_rejected)), n_skipped=int(np.sum(result.n_skipped)),
        filter_time_s=filter_time_s, total_time_s=time.perf_counter() - t0,
        velocity_frame=result.info.get("velocity_frame_used", "body"),
        no_covariance=tuple(q for q in missing_covariances(result)
                            if q != "landmark" or bool(result.landmark_initialized.any())),
        gate_probability=gate_probability(result),
    )


@dataclass(frozen=True)
class MonteCarloResult:
    """All runs of a study, stacked in run order.

    Attributes
    ----------
    pose_nees : (R, 3, N) pose / position / rotation NEES per frame
    landmark_nees : (L,) final NEES of the landmarks of all runs, ``landmark_run`` (L,) the run
        of each (the number of landmark columns M varies from run to run: tracks are random);
        landmark_chart_nees (L,) the same in the landmarks' chart (NaN for the Cartesian chart)
    nis : (Q,) NIS of all runs, ``nis_run`` (Q,) the run of each
    ate_position_m, ate_rotation_deg : (R,)
    rpe_translation_m, rpe_rotation_deg : (R, S) for ``segments_m`` (S,)
    seeds : (R,) per-run seeds; filter_time_s, total_time_s : (R,)
    wall_time_s : wall time of the whole study
    """

    scenario: str
    mode: str
    scenario_seed: int
    map_seed: int | None
    timestamps_s: NDArray[np.float64]
    seeds: NDArray[np.int64]
    pose_nees: NDArray[np.float64]
    landmark_nees: NDArray[np.float64]
    landmark_run: NDArray[np.int64]
    nis: NDArray[np.float64]
    nis_run: NDArray[np.int64]
    ate_position_m: NDArray[np.float64]
    ate_rotation_deg: NDArray[np.float64]
    segments_m: NDArray[np.float64]
    rpe_translation_m: NDArray[np.float64]
    rpe_rotation_deg: NDArray[np.float64]
    n_rejected: NDArray[np.int64]
    n_skipped: NDArray[np.int64]
    filter_time_s: NDArray[np.float64]
    total_time_s: NDArray[np.float64]
    wall_time_s: float
    gate_probability: float | None
    info: dict[str, str] = field(default_factory=dict)
    landmark_chart_nees: NDArray[np.float64] | None = None
    landmark_clean_nees: NDArray[np.float64] | None = None
    failures: tuple[str, ...] = ()  # one line per run whose (user's) filter failed, in run order

    @property
    def n_runs(self) -> int:
        """Runs that count (failed runs are in ``failures``)."""
        return int(self.seeds.shape[0])

    @property
    def no_covariance(self) -> tuple[str, ...]:
        """Quantities the (external) filter gave no covariance for, in some run."""
        text = self.info.get("no_covariance", "")
        return tuple(text.split(",")) if text else ()


def _stack(results: list[RunOutcome | RunFailure], task0: RunTask, scenario_seed_: int, wall: float,
           gate: float | None, info: dict[str, str]) -> MonteCarloResult:
    failures = sorted((r for r in results if isinstance(r, RunFailure)), key=lambda f: f.index)
    outcomes = sorted((r for r in results if not isinstance(r, RunFailure)), key=lambda o: o.index)
    if not outcomes:
        raise MonteCarloError(f"all {len(failures)} runs failed; the first: {failures[0].line}")
    missing = [q for q in ("pose", "position", "rotation", "landmark") if any(q in o.no_covariance for o in outcomes)]
    if missing:
        info = {**info, "no_covariance": ",".join(missing)}
    used = [o.velocity_frame for o in outcomes]
    if info.get("velocity_frame") == "auto":  # each run's doctor decided: say how
        info = {**info, "velocity_frame": "auto: " + ", ".join(f"{f} in {used.count(f)} runs" for f in sorted(set(used)))}
    n = {o.pose_nees.shape[1] for o in outcomes}
    if len(n) != 1:
        raise ConfigError(f"runs differ in length (frames {sorted(n)}); a Monte Carlo study needs one scenario size")
    return MonteCarloResult(
        scenario=task0.scenario_path, mode=task0.mode, scenario_seed=scenario_seed_, map_seed=task0.map_seed,
        timestamps_s=outcomes[0].timestamps_s,
        seeds=np.array([o.seed for o in outcomes], dtype=np.int64),
        pose_nees=np.stack([o.pose_nees for o in outcomes]),
        landmark_nees=np.concatenate([o.landmark_nees for o in outcomes]),
        landmark_chart_nees=np.concatenate([o.landmark_chart_nees for o in outcomes]),
        landmark_clean_nees=np.concatenate([o.landmark_clean_nees for o in outcomes]),
        landmark_run=np.concatenate([np.full(o.landmark_nees.size, i, dtype=np.int64)
                                     for i, o in enumerate(outcomes)]),
        nis=np.concatenate([o.nis for o in outcomes]),
        nis_run=np.concatenate([np.full(o.nis.size, i, dtype=np.int64) for i, o in enumerate(outcomes)]),
        ate_position_m=np.array([o.ate_position_m for o in outcomes]),
        ate_rotation_deg=np.array([o.ate_rotation_deg for o in outcomes]),
        segments_m=np.asarray(task0.segments_m, dtype=np.float64),
        rpe_translation_m=np.stack([o.rpe_translation_m for o in outcomes]),
        rpe_rotation_deg=np.stack([o.rpe_rotation_deg for o in outcomes]),
        n_rejected=np.array([o.n_rejected for o in outcomes], dtype=np.int64),
        n_skipped=np.array([o.n_skipped for o in outcomes], dtype=np.int64),
        filter_time_s=np.array([o.filter_time_s for o in outcomes]),
        total_time_s=np.array([o.total_time_s for o in outcomes]),
        wall_time_s=wall, gate_probability=gate, info=info, failures=tuple(f.line for f in failures),
    )


def run_montecarlo(scenario_path: str | os.PathLike[str], runs: int, mode: str,
                   config: FilterConfig | None = None, *, noise_overrides: dict[str, Any] | None = None,
                   workers: int | None = None,
                   redraw_map: bool = False, dask: str | None = None, generator: str | None = None,
                   w_scale: float = 1.0, v_scale: float = 1.0,
                   segments_m: tuple[float, ...] = DEFAULT_SEGMENTS_M, progress: bool = True,
                   external: CommandFilter | PluginFilter | None = None) -> MonteCarloResult:
    """Run ``runs`` independent (generate, filter) runs of a scenario and collect their statistics.

    Parameters
    ----------
    scenario_path : scenario TOML understood by the generator
    runs : number of runs R >= 1
    mode : "predict", "mapping" or "slam"
    config : filter options (default :class:`FilterConfig`); its ``noise`` is ignored: each run
        uses its dataset's own noise (matched) with ``noise_overrides`` on top
    noise_overrides : noise fields to override (as in a config file's ``[noise]`` table)
    workers : local worker processes (default ``os.cpu_count()``; 1 runs in this process)
    redraw_map : draw a new map per run instead of keeping ``map_seed`` = scenario seed
    dask : None for local processes, "local" for a Dask LocalCluster, or a scheduler address
    generator : entry-point name in ``visslam.generators`` (default: the installed one)
    w_scale, v_scale : multiply the dataset's matched W and V (to demonstrate the harness)
    segments_m : RPE segment lengths
    progress : draw a progress bar on stderr
    external : the user's filter (a program or a plugin, :mod:`visslam.eval.external_filter`)
        instead of the built-in one; ``mode`` is then ``"external"``, and config, noise and
        scales are not used (the program reads the file's own noise keys if it wants them)
    """
    if external is not None:
        mode = EXTERNAL_MODE
    elif mode not in MODES:
        raise ConfigError(f"mode must be one of {', '.join(MODES)}, got '{mode}'")
    if runs < 1:
        raise ConfigError(f"--runs must be >= 1, got {runs}")
    workers = (os.cpu_count() or 1) if workers is None else workers
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if not (w_scale > 0 and v_scale > 0):
        raise ConfigError(f"noise scales must be > 0, got W x{w_scale}, V x{v_scale}")
    path = str(Path(scenario_path))
    seed0 = scenario_seed(path)
    gen = find_generator(generator)  # fail early, in this process, when none is installed
    check = getattr(gen, "validate", None)
    if check is not None:  # and when the scenario is malformed: before any worker starts
        try:
            check(str(path))
        except VisslamError:
            raise
        except Exception as exc:  # noqa: BLE001 -- a generator's own error type, as one line
            raise ConfigError(f"{path}: {exc}") from None
    config = FilterConfig() if config is None else config
    map_seed = None if redraw_map else seed0
    overrides = tuple(sorted((noise_overrides or {}).items()))
    tasks = [RunTask(i, path, s, map_seed, mode, config, generator, overrides, w_scale, v_scale, tuple(segments_m),
                     external) for i, s in enumerate(run_seeds(seed0, runs))]
    registry = None
    if isinstance(external, CommandFilter):  # where running programs say who they are (Ctrl-C stops them)
        import tempfile

        registry = tempfile.mkdtemp(prefix="visslam-programs-")
        external = replace(external, registry=registry)
        tasks = [replace(t, external=external) for t in tasks]
    on_abort = None if registry is None else (lambda: stop_programs(registry))
    t0 = time.perf_counter()
    source = (map_local(simulate_and_filter, tasks, min(workers, runs), on_abort) if dask is None
              else map_dask(simulate_and_filter, tasks, dask, workers, on_abort))
    outcomes = []
    try:
        with Progress(runs, f"montecarlo {mode}", enabled=progress) as bar:
            for outcome in source:
                outcomes.append(outcome)
                bar.advance()
    finally:
        if registry is not None:
            import shutil

            from visslam.eval.external_filter import stop_servers

            stop_servers()  # the servers of in-process runs (a pool's workers stop theirs on exit)
            stop_programs(registry)  # and whatever else is still registered (a Dask worker's servers)
            shutil.rmtree(registry, ignore_errors=True)
    wall = time.perf_counter() - t0
    gate = config.gate_probability if config.gate_probability < 1.0 else None
    info = {"workers": str(workers), "executor": "local" if dask is None else f"dask {dask}",
            "redraw_map": str(redraw_map), "w_scale": f"{w_scale:g}", "v_scale": f"{v_scale:g}",
            "noise_overrides": repr(dict(overrides)), "poses": config.poses,
            "filter": config.variant, "covariance_update": config.covariance_update,
            "landmark_chart": config.landmark_chart, **msckf_options.options_info(config),
            "velocity_frame": config.velocity_frame}
    if external is not None:
        info = {k: info[k] for k in ("workers", "executor", "redraw_map")}
        info.update(filter=external.label, landmark_chart="cartesian",
                    command=external.text if isinstance(external, CommandFilter) else f"plugin {external.spec}",
                    timeout_s="none" if not isinstance(external, CommandFilter) or external.timeout_s is None
                    else f"{external.timeout_s:g}")
        gate = _external_gate(outcomes)
    return _stack(outcomes, tasks[0], seed0, wall, gate, info)


def _external_gate(results: list) -> float | None:
    """The NIS gate an external filter declared (the first run's; None when it declared none)."""
    for r in sorted(results, key=lambda o: o.index):
        if isinstance(r, RunOutcome):
            return r.gate_probability
    return None


def consistency_checks(mc: MonteCarloResult, alpha: float = 0.01,
                       checkpoints: NDArray | None = None) -> list[C.ConsistencyCheck]:
    """ANEES verdicts of a study: pose blocks at checkpoints over runs (Bonferroni), landmarks
    and NIS pooled over all runs (NIS gate-aware)."""
    checks: list[C.ConsistencyCheck] = []
    if np.isfinite(mc.pose_nees).any():
        for i, b in enumerate(POSE_BLOCKS):
            checks.append(C.checkpoint_test(mc.pose_nees[:, i, :], POSE_DOF[b], b, alpha, checkpoints))
    if np.isfinite(mc.landmark_nees).any():
        checks.append(C.pooled_test(mc.landmark_nees, 3, "landmark", alpha))
    if mc.landmark_chart_nees is not None and np.isfinite(mc.landmark_chart_nees).any():
        checks.append(C.pooled_test(mc.landmark_chart_nees, 3, "lm (chart)", alpha))
    clean = mc.landmark_clean_nees
    if clean is not None and np.isfinite(clean).any() and \
            np.count_nonzero(np.isfinite(clean)) < np.count_nonzero(np.isfinite(mc.landmark_nees)):
        checks.append(C.pooled_test(clean, 3, "lm clean", alpha))
    if mc.nis.size:
        checks.append(C.pooled_test(mc.nis, 4, "nis", alpha, mc.gate_probability))
    return checks


def format_summary(mc: MonteCarloResult, checks: list[C.ConsistencyCheck]) -> str:
    """The stdout table of ``visslam montecarlo``."""
    def stats(x: NDArray) -> str:
        x = x[np.isfinite(x)]
        if not x.size:
            return f"{'-':>9} {'-':>9} {'-':>9}"
        return f"{np.mean(x):>9.4f} {np.median(x):>9.4f} {np.max(x):>9.4f}"

    n_frames = mc.timestamps_s.shape[0]
    variant = (f", filter {mc.info['filter']}, landmarks {mc.info.get('landmark_chart', 'cartesian')}"
               f"{msckf_options.describe(mc.info)}" if "filter" in mc.info else "")
    if "velocity_frame" in mc.info:
        variant += f", velocity frame {mc.info['velocity_frame']}"
    if mc.mode == EXTERNAL_MODE:
        variant = f", {mc.info.get('command', '')!r}" + (f", timeout {mc.info['timeout_s']} s"
                                                          if mc.info.get("timeout_s", "none") != "none" else "")
    failed = f" ({len(mc.failures)} more failed)" if mc.failures else ""
    lines = [(f"{mc.scenario}: {mc.n_runs} runs{failed}, mode {mc.mode}{variant}, {n_frames} frames, scenario seed "
              f"{mc.scenario_seed}, map {'redrawn per run' if mc.map_seed is None else f'seed {mc.map_seed}'}"),
             (f"wall {mc.wall_time_s:.2f} s ({mc.info.get('executor', '')}, {mc.info.get('workers', '')} workers); "
              f"per run: filter {np.median(mc.filter_time_s):.3f} s, total {np.median(mc.total_time_s):.3f} s (median)"),
             "",
             f"{'error over runs':<22} {'mean':>9} {'median':>9} {'max':>9}",
             f"{'ATE position [m]':<22} {stats(mc.ate_position_m)}",
             f"{'ATE rotation [deg]':<22} {stats(mc.ate_rotation_deg)}"]
    for s, L in enumerate(mc.segments_m):
        lines.append(f"{f'RPE {L:g} m trans [m]':<22} {stats(mc.rpe_translation_m[:, s])}")
        lines.append(f"{f'RPE {L:g} m rot [deg]':<22} {stats(mc.rpe_rotation_deg[:, s])}")
    title = (f"consistency (alpha = {checks[0].alpha:g})" if checks
             else "consistency" if mc.no_covariance else "consistency: nothing to test")
    lines += ["", title, checks_table(checks, mc.no_covariance)]
    have = {c.quantity for c in checks}
    notes = []
    if have & set(POSE_BLOCKS):
        notes.append("pose rows: ANEES over runs at checkpoints, worst shown, Bonferroni-corrected interval")
    if "lm (chart)" in have:
        notes.append("lm (chart): landmark NEES in the chart's own coordinates (where its Gaussian lives)")
    if "lm clean" in have:
        notes.append("lm clean: the same without landmarks initialized from a flagged outlier observation")
    if have & {"landmark", "nis"}:
        gated = "nis" in have and mc.gate_probability is not None
        notes.append("landmark/nis rows: pooled over runs" + (" (nis truncated at the gate)" if gated else ""))
    notes.append(">q99: share of single values above the chi-square 99% quantile (1% expected)")
    lines.append("; ".join(notes))
    if mc.failures:
        lines += ["", f"failed runs ({len(mc.failures)} of {mc.n_runs + len(mc.failures)}, left out of every "
                      "number above):", *mc.failures]
    return "\n".join(lines)


def save_montecarlo(mc: MonteCarloResult, path: str | os.PathLike[str],
                    checks: list[C.ConsistencyCheck] | None = None) -> Path:
    """Write a study to one npz atomically (no pickles: strings as str arrays)."""
    arrays: dict[str, Any] = {
        "scenario": np.array(mc.scenario), "mode": np.array(mc.mode),
        "scenario_seed": np.array(mc.scenario_seed, dtype=np.int64),
        "map_seed": np.array(-1 if mc.map_seed is None else mc.map_seed, dtype=np.int64),
        "gate_probability": np.array(np.nan if mc.gate_probability is None else mc.gate_probability),
        "wall_time_s": np.array(mc.wall_time_s),
        "info_keys": np.array(list(mc.info.keys()), dtype=np.str_),
        "info_values": np.array(list(mc.info.values()), dtype=np.str_),
    }
    for name in ("timestamps_s", "seeds", "pose_nees", "landmark_nees", "landmark_run", "nis", "nis_run", "ate_position_m",
                 "ate_rotation_deg", "segments_m", "rpe_translation_m", "rpe_rotation_deg", "n_rejected",
                 "n_skipped", "filter_time_s", "total_time_s"):
        arrays[name] = np.asarray(getattr(mc, name))
    for name in ("landmark_chart_nees", "landmark_clean_nees"):
        if getattr(mc, name) is not None:
            arrays[name] = np.asarray(getattr(mc, name))
    if mc.failures:
        arrays["failures"] = np.array(mc.failures, dtype=np.str_)
    if checks:
        arrays["check_quantity"] = np.array([c.quantity for c in checks], dtype=np.str_)
        arrays["check_verdict"] = np.array([c.verdict for c in checks], dtype=np.str_)
        arrays["check_anees"] = np.array([c.anees for c in checks])
        arrays["check_interval"] = np.array([[c.lo, c.hi] for c in checks])
        arrays["check_n"] = np.array([c.n for c in checks], dtype=np.int64)
    return atomic_write(path, lambda fh: np.savez_compressed(fh, **arrays))


def load_montecarlo(path: str | os.PathLike[str]) -> MonteCarloResult:
    """Read a study written by :func:`save_montecarlo` (no pickles).

    Raises
    ------
    ConfigError
        one line naming the file and the missing or malformed key.
    """
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as f:
            data = {k: f[k] for k in f.files}
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such file") from None
    except (OSError, ValueError, EOFError) as exc:
        raise ConfigError(f"{p}: not a Monte Carlo results file ({exc})") from None
    need = ("scenario", "mode", "scenario_seed", "map_seed", "gate_probability", "wall_time_s", "timestamps_s",
            "seeds", "pose_nees", "landmark_nees", "landmark_run", "nis", "nis_run", "ate_position_m",
            "ate_rotation_deg", "segments_m", "rpe_translation_m", "rpe_rotation_deg", "n_rejected", "n_skipped",
            "filter_time_s", "total_time_s")
    missing = [k for k in need if k not in data]
    if missing:
        raise ConfigError(f"{p}: not a visslam montecarlo file (missing key '{missing[0]}')")
    R = data["seeds"].shape[0]
    if data["pose_nees"].ndim != 3 or data["pose_nees"].shape[:2] != (R, 3):
        raise ConfigError(f"{p}: key 'pose_nees' must have shape (runs, 3, frames), got {data['pose_nees'].shape}")
    map_seed, gate = int(data["map_seed"]), float(data["gate_probability"])
    info = current_variant_info(dict(zip(data.get("info_keys", np.zeros(0, str)).tolist(),
                                         data.get("info_values", np.zeros(0, str)).tolist())))  # "iekf" read as "inekf"
    return MonteCarloResult(
        scenario=str(data["scenario"]), mode=str(data["mode"]), scenario_seed=int(data["scenario_seed"]),
        map_seed=None if map_seed < 0 else map_seed, wall_time_s=float(data["wall_time_s"]),
        gate_probability=None if not np.isfinite(gate) else gate, info=info,
        landmark_chart_nees=data.get("landmark_chart_nees"), landmark_clean_nees=data.get("landmark_clean_nees"),
        failures=tuple(str(x) for x in data["failures"]) if "failures" in data else (),
        **{k: data[k] for k in need[6:]})
