"""Monte Carlo consistency of a user's filter function, in-process: for pytest and hypothesis.

``filter_fn(dataset) -> Estimate`` is the user's function (:class:`visslam.io.dataset.Dataset`
in, :class:`visslam.io.estimate.Estimate` out, any covariance convention). ``check_consistency``
runs it on ``runs`` datasets of one scenario (seeds spawned from the scenario's seed, the map
fixed at the scenario seed, as ``visslam montecarlo``), scores every estimate against its
ground truth exactly as the built-in filters are scored (pose NEES blocks at Bonferroni
checkpoints, landmark NEES and NIS pooled; :mod:`visslam.eval.montecarlo`) and returns the
verdicts; ``assert_consistent`` raises :class:`ConsistencyError` whose message is the whole
verdict table. The study can be saved and shown beside built-in ones with ``visslam compare``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from visslam.errors import ConfigError
from visslam.eval.consistency import ConsistencyCheck, default_checkpoints
from visslam.eval.montecarlo import (
    DEFAULT_SEGMENTS_M,
    EXTERNAL_MODE,
    POSE_BLOCKS,
    MonteCarloResult,
    RunOutcome,
    RunTask,
    _stack,
    consistency_checks,
    format_summary,
    run_seeds,
    save_montecarlo,
    scenario_seed,
    score_run,
)
from visslam.filter.threads import single_threaded_blas
from visslam.testing.scenario_files import ScenarioText, generate_dataset, scenario_name, scenario_path

FilterFn = Callable[[Any], Any]  # Dataset -> Estimate
QUANTITY_SOURCE = {"pose": "pose", "position": "pose", "rotation": "pose", "landmark": "landmark",
                   "lm clean": "landmark", "nis": "nis"}


class ConsistencyError(AssertionError):
    """A filter failed :func:`assert_consistent`; ``result`` holds the verdicts, the message
    is the verdict table."""

    def __init__(self, message: str, result: ConsistencyResult):
        super().__init__(message)
        self.result = result


@dataclass(frozen=True)
class ConsistencyResult:
    """The verdicts of one study of a user's filter.

    Attributes
    ----------
    label : the filter's name in reports
    scenario : the scenario's name
    alpha : significance of each quantity's test (pose blocks: family-wise over the checkpoints)
    checks : one :class:`~visslam.eval.consistency.ConsistencyCheck` per tested quantity
    study : the runs' statistics (:class:`~visslam.eval.montecarlo.MonteCarloResult`)
    provided : what the estimates carried: a subset of {"pose", "landmark", "nis"}
    """

    label: str
    scenario: str
    alpha: float
    checks: tuple[ConsistencyCheck, ...]
    study: MonteCarloResult
    provided: frozenset[str] = field(default_factory=frozenset)

    @property
    def runs(self) -> int:
        return self.study.n_runs

    @property
    def verdicts(self) -> dict[str, str]:
        """quantity -> verdict ("consistent", "optimistic", "pessimistic", "n/a")."""
        return {c.quantity: c.verdict for c in self.checks}

    def required(self) -> tuple[str, ...]:
        """The quantities the estimates gave a covariance (or NIS) for: each must be consistent
        (the table's other rows, e.g. "lm clean", are shown, not required)."""
        return tuple(q for q in (*POSE_BLOCKS, "landmark", "nis") if QUANTITY_SOURCE[q] in self.provided)

    def failures(self, quantities: Iterable[str] | None = None) -> list[str]:
        """The required (or given) quantities whose verdict is not ``consistent``, with why."""
        want = self.required() if quantities is None else tuple(quantities)
        have = self.verdicts
        out = []
        for q in want:
            source = QUANTITY_SOURCE.get(q, q)
            if q not in have and source in self.provided:
                out.append(f"{q}: n/a (no finite NEES: the {source} covariance is singular everywhere)")
            elif q not in have:
                out.append(f"{q}: not tested (the estimates carry no {source} covariance)")
            elif have[q] != "consistent":
                out.append(f"{q}: {have[q]}")
        return out

    @property
    def ok(self) -> bool:
        return not self.failures()

    def table(self) -> str:
        """The verdict table (as ``visslam montecarlo`` prints it)."""
        return format_summary(self.study, list(self.checks))

    def __str__(self) -> str:
        return f"{self.label} on {self.scenario}\n{self.table()}"

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the study as ``visslam montecarlo --out`` does (``visslam compare`` reads it)."""
        return save_montecarlo(self.study, path, list(self.checks))


def _label(filter_fn: FilterFn) -> str:
    mod = getattr(filter_fn, "__module__", None) or ""
    name = getattr(filter_fn, "__qualname__", None) or type(filter_fn).__name__
    return f"{mod.rsplit('.', 1)[-1]}.{name}" if mod and mod != "__main__" else name


def score_estimate(task: RunTask, dataset: Any, estimate: Any, filter_time_s: float,
                   t0: float) -> tuple[RunOutcome, set[str]]:
    """One run's :class:`RunOutcome` from a user's estimate and the dataset's ground truth, scored
    as ``visslam montecarlo`` scores every filter (:func:`visslam.eval.montecarlo.score_run`),
    with what the estimate provided (a subset of {"pose", "landmark", "nis"}).

    Raises
    ------
    ConfigError
        when the estimate is not an Estimate, is malformed (one line naming the field), or does
        not match the dataset (frame times, landmark columns); the message names the run and seed.
    """
    from visslam.errors import DatasetError
    from visslam.eval.estimate_result import prepare_for_dataset, result_from_estimate
    from visslam.io.estimate import Estimate, validate

    where = f"run {task.index} (seed {task.seed})"
    if not isinstance(estimate, Estimate):
        raise ConfigError(f"{where}: the filter returned {type(estimate).__name__}, "
                          "expected visslam.io.estimate.Estimate")
    try:
        est = validate(estimate, f"<estimate of {where}>")
        result = prepare_for_dataset(result_from_estimate(est, "filter_fn"), dataset.timestamps_s,
                                     dataset.observations.n_landmarks, f"<estimate of {where}>")
    except DatasetError as exc:
        raise ConfigError(str(exc)) from None
    provided = {name for name, given in (("pose", est.pose_covariance is not None), ("nis", est.nis is not None),
                                         ("landmark", est.m_world is not None and est.landmark_covariance is not None))
                if given}
    return score_run(task, dataset, result, filter_time_s, t0), provided


def _one_run(filter_fn: FilterFn, task: RunTask) -> tuple[RunOutcome, set[str]]:
    t0 = time.perf_counter()
    dataset = generate_dataset(task.scenario_path, task.seed, map_seed=task.map_seed, generator=task.generator)
    if dataset.ground_truth is None:
        raise ConfigError(f"{task.scenario_path}: the generator returned no ground truth")
    t1 = time.perf_counter()
    estimate = filter_fn(dataset)
    return score_estimate(task, dataset, estimate, time.perf_counter() - t1, t0)


def check_consistency(filter_fn: FilterFn, scenario: str | os.PathLike[str] | ScenarioText, runs: int = 20,
                      alpha: float = 0.01, *, checkpoints: int = 10, label: str | None = None,
                      generator: str | None = None, redraw_map: bool = False,
                      segments_m: tuple[float, ...] = DEFAULT_SEGMENTS_M) -> ConsistencyResult:
    """Run ``filter_fn`` on ``runs`` datasets of ``scenario`` and test its consistency.

    Parameters
    ----------
    filter_fn : ``filter_fn(dataset) -> Estimate``; called in this process, in run order
    scenario : a scenario file of the generator, or a :class:`ScenarioText` (e.g. drawn by
        :func:`visslam.testing.strategies.scenarios`)
    runs : number of runs R >= 1 (seeds spawned from the scenario's seed, as ``visslam montecarlo``)
    alpha : significance of each quantity's chi-square test
    checkpoints : frames where the pose NEES is tested (Bonferroni)
    label : the filter's name in reports (default: its module and name)
    generator : entry point in ``visslam.generators`` (default: the installed one)
    redraw_map : a new map per run (default: the scenario seed's map in every run)

    Returns
    -------
    ConsistencyResult, whose ``str`` is the verdict table

    Raises
    ------
    ConfigError
        for a bad scenario or a malformed estimate (naming the run and its seed).
    """
    if runs < 1:
        raise ConfigError(f"runs must be >= 1, got {runs}")
    if not 0.0 < alpha < 1.0:
        raise ConfigError(f"alpha must be in (0, 1), got {alpha}")
    path = scenario_path(scenario)
    seed0 = scenario_seed(path)
    map_seed = None if redraw_map else seed0
    name = label or _label(filter_fn)
    tasks = [RunTask(i, str(path), s, map_seed, EXTERNAL_MODE, config=None, generator=generator,  # type: ignore[arg-type]
                     segments_m=tuple(segments_m)) for i, s in enumerate(run_seeds(seed0, runs))]
    outcomes, provided = [], set()
    t_study = time.perf_counter()
    with single_threaded_blas():  # small matrices: BLAS threads only cost (visslam.filter.threads)
        for task in tasks:
            outcome, got = _one_run(filter_fn, task)
            outcomes.append(outcome)
            provided |= got
    gates = {o.gate_probability for o in outcomes}
    if len(gates) != 1:
        raise ConfigError(f"{name}: the runs declare different NIS gates ({', '.join(sorted(map(str, gates)))})")
    info = {"label": name, "filter": name, "command": f"visslam.testing: {name}", "landmark_chart": "cartesian",
            "executor": "in-process (visslam.testing)", "workers": "1",
            "redraw_map": str(redraw_map), "estimates": ", ".join(sorted(provided)) or "poses only"}
    mc = _stack(outcomes, replace(tasks[0], scenario_path=scenario_name(scenario)), seed0,
                time.perf_counter() - t_study, gates.pop(), info)
    checks = consistency_checks(mc, alpha, default_checkpoints(mc.timestamps_s.shape[0], checkpoints))
    return ConsistencyResult(name, scenario_name(scenario), alpha, tuple(checks), mc, frozenset(provided))


def assert_consistent(filter_fn: FilterFn, scenario: str | os.PathLike[str] | ScenarioText, runs: int = 20,
                      alpha: float = 0.01, *, quantities: Iterable[str] | None = None,
                      **options: Any) -> ConsistencyResult:
    """:func:`check_consistency`, raising unless every required quantity is ``consistent``.

    Parameters
    ----------
    quantities : the quantities that must be consistent (default: every one the estimates
        carry a covariance for: pose, position, rotation if a pose covariance, landmark if
        landmark covariances, nis if NIS); "n/a" (nothing testable, e.g. a zero covariance)
        fails too
    options : passed to :func:`check_consistency`

    Raises
    ------
    ConsistencyError
        (an AssertionError) whose message names the failed quantities and holds the whole
        verdict table.
    """
    result = check_consistency(filter_fn, scenario, runs, alpha, **options)
    failed = result.failures(quantities)
    if failed:
        raise ConsistencyError(f"{result.label} is not consistent on {result.scenario} "
                               f"({'; '.join(failed)}):\n{result.table()}", result)
    return result
