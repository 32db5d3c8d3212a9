"""The batch reference end to end: dataset (+ optional filter estimate) -> FilterResult "batch".

1. the extrinsic fix and the velocity frame, as ``visslam run`` applies them
   (:func:`visslam.filter.run.resolve_extrinsic`, :func:`~visslam.filter.run.resolve_velocity_frame`;
   level-frame velocities give between factors formed at the estimate, :mod:`visslam.batch.level_between`);
2. the problem with the filter's noise, initial pose and initial pose sigma;
3. initial poses from dead reckoning, or a filter's estimate; landmarks by
   :func:`visslam.batch.landmarks.initialize_landmarks` with those poses held fixed (a filter's
   map is one more candidate); the weak landmark priors are centred on the initialization at
   dead reckoning in either case, so the objective is a function of the file alone;
4. LM with the iterated chi-square gate (:func:`visslam.batch.solve.solve`);
5. marginals (:mod:`visslam.batch.marginals`).

A landmark is reported (``landmark_initialized``) when its accepted observations span at least
two frames; the others are NaN, as are columns seen in one frame only (they carry no pose
information and are never unknowns).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import chdtri

from visslam.batch.graph import KERNELS, build_factors
from visslam.batch.gtsam_module import gtsam_version, require_gtsam
from visslam.batch.landmarks import frame_counts, initialize_landmarks
from visslam.batch.marginals import MARGINALS, marginal_covariances
from visslam.batch.problem import make_problem, restrict_landmarks
from visslam.batch.solve import INITIAL_GATE, GateRound, solve
from visslam.errors import ConfigError
from visslam.filter.config import FilterConfig
from visslam.filter.predict import dead_reckoning
from visslam.filter.result import BATCH_MODE, FilterResult
from visslam.filter.run import initial_pose, resolve_extrinsic, resolve_velocity_frame
from visslam.io.dataset import Dataset

GATE_DOF = 3  # one stereo observation [uL, uR, v]


@dataclass(frozen=True)
class SmoothOptions:
    """Solver options of the batch.

    Attributes
    ----------
    kernel : robust kernel on the stereo factors: "none" (default), "huber" or "cauchy"
    kernel_threshold : the kernel's threshold on the whitened residual norm (default
        ``sqrt(chi2.ppf(0.95, 3))``)
    gate : run the iterated chi-square gate (False: one LM solve with every observation)
    max_rounds : gate rounds (LM solves) at most
    max_iterations : LM iterations per round at most
    marginals : "all", "poses" or "none"
    """

    kernel: str = "none"
    kernel_threshold: float = 2.796
    gate: bool = True
    max_rounds: int = 10
    max_iterations: int = 100
    marginals: str = "all"

    def __post_init__(self) -> None:
        if self.kernel not in KERNELS:
            raise ConfigError(f"kernel must be one of {', '.join(KERNELS)}, got {self.kernel!r}")
        if self.marginals not in MARGINALS:
            raise ConfigError(f"marginals must be one of {', '.join(MARGINALS)}, got {self.marginals!r}")
        if not self.kernel_threshold > 0:
            raise ConfigError(f"kernel threshold must be > 0, got {self.kernel_threshold}")
        if self.max_rounds < 1 or self.max_iterations < 1:
            raise ConfigError("max_rounds and max_iterations must be >= 1")


def gate_threshold(gate_probability: float) -> float:
    """chi2(3) quantile at ``gate_probability`` (16.27 at 0.999; inf at 1)."""
    return float(chdtri(GATE_DOF, 1.0 - gate_probability)) if gate_probability < 1.0 else float("inf")


def check_initial_estimate(init: FilterResult, dataset: Dataset, name: str) -> None:
    """Raise ConfigError (naming ``name``) when a filter result does not belong to ``dataset``."""
    if init.n_frames != dataset.n_frames:
        raise ConfigError(f"{name}: has {init.n_frames} frames but {dataset.path or 'the dataset'} has "
                          f"{dataset.n_frames}")
    if init.m_world.shape != (dataset.n_landmarks, 3):
        raise ConfigError(f"{name}: has {init.m_world.shape[0]} landmarks but {dataset.path or 'the dataset'} has "
                          f"{dataset.n_landmarks}")
    if not np.all(np.isfinite(init.world_T_imu)):
        raise ConfigError(f"{name}: world_T_imu is not finite")


def per_frame(frame: NDArray[np.int64], n_frames: int) -> NDArray[np.int64]:
    """(N,) count of the given observation frames."""
    return np.bincount(frame, minlength=n_frames).astype(np.int64)


def smooth(dataset: Dataset, config: FilterConfig, options: SmoothOptions = SmoothOptions(),
           init: FilterResult | None = None, init_name: str = "", report: Callable[[GateRound], None] | None = None
           ) -> FilterResult:
    """Solve the batch MAP problem of ``dataset`` with the filter's noise and extrinsic fix.

    Parameters
    ----------
    dataset : Dataset
    config : FilterConfig (noise, gate probability, extrinsic fix, initial pose sigma)
    options : SmoothOptions
    init : a filter's result on the same dataset to start from (default dead reckoning)
    init_name : how to name ``init`` in messages and ``info``
    report : called after each gate round

    Returns
    -------
    FilterResult with mode "batch": poses, landmarks (NaN where not estimated), marginal
    covariances (NaN where not computed), per-frame counts of observations accepted
    (``n_updates``), gated out (``n_rejected``) and not in the problem (``n_skipped``: landmarks
    seen in one frame only); no NIS. ``wall_time_s`` covers steps 2-5; ``info`` has the solver,
    iterations, final cost, rejected count and the time of each step.
    """
    require_gtsam()
    if init is not None:
        check_initial_estimate(init, dataset, init_name or "initial estimate")
    t_fix = time.perf_counter()
    dataset, fix_info = resolve_extrinsic(dataset, config.fix_extrinsic)
    t_frame = time.perf_counter()
    frame, frame_info = resolve_velocity_frame(dataset, config.velocity_frame)
    t_start = time.perf_counter()
    N, M = dataset.n_frames, dataset.n_landmarks
    problem = make_problem(dataset, config.noise, initial_pose(dataset), config.initial_pose_sigma, frame)
    dr = dead_reckoning(initial_pose(dataset), dataset.twists_imu, dataset.tau_s, frame)
    prior = initialize_landmarks(problem.camera, dr, problem.frame, problem.landmark, problem.z3, problem.sigma3, M)
    if init is None:
        poses0, lms = dr, prior
    else:
        poses0 = np.array(init.world_T_imu, dtype=float)
        lms = initialize_landmarks(problem.camera, poses0, problem.frame, problem.landmark, problem.z3,
                                   problem.sigma3, M, given_m_world=np.array(init.m_world, dtype=float))
    problem = restrict_landmarks(problem, prior.initialized & lms.initialized)
    t_init = time.perf_counter()
    # The weak landmark priors are centred on the dead-reckoning initialization whatever the
    # start: the objective depends on the file alone, --init only changes where LM starts.
    factors = build_factors(problem, prior.m_world, options.kernel, options.kernel_threshold)
    t_build = time.perf_counter()
    threshold = gate_threshold(config.gate_probability)
    sol = solve(problem, factors, poses0, lms.m_world, threshold=threshold, gate=options.gate,
                max_rounds=options.max_rounds, max_iterations=options.max_iterations, report=report)
    t_solve = time.perf_counter()
    mapped = problem.kept & (frame_counts(problem.frame[sol.accepted], problem.landmark[sol.accepted], M) >= 2)
    pose_cov, lm_cov = marginal_covariances(sol.graph, sol.values, N, mapped, options.marginals)
    t_end = time.perf_counter()

    m_world = np.where(mapped[:, None], sol.m_world, np.nan)
    lm_cov = np.where(mapped[:, None, None], lm_cov, np.nan)
    n_updates = per_frame(problem.frame[sol.accepted], N)
    n_rejected = per_frame(problem.frame[~sol.accepted], N)
    n_skipped = dataset.observations.per_frame_counts().astype(np.int64) - n_updates - n_rejected
    wall = t_end - t_start
    info = {
        "solver": f"gtsam {gtsam_version()} Levenberg-Marquardt, Marquardt diagonal damping",
        "iterations": str(sol.iterations),
        "gate_rounds": str(len(sol.rounds)),
        "gate_converged": str(sol.converged),
        "round_iterations": ",".join(str(r.iterations) for r in sol.rounds),
        "final_cost": f"{sol.error:.4f}",
        "rejected": str(int((~sol.accepted).sum())),
        "gate": (f"chi2({GATE_DOF}) at {config.gate_probability:g} = {threshold:.2f}, initial {INITIAL_GATE:g}"
                 if options.gate else "off"),
        "kernel": options.kernel if options.kernel == "none" else f"{options.kernel} {options.kernel_threshold:g}",
        "init": "dead reckoning" if init is None else f"{init_name or 'filter'} ({init.mode})",
        "landmark_init": ", ".join(f"{k} {v}" for k, v in lms.source_counts().items() if v),
        "landmarks_in_graph": str(int(problem.kept.sum())),
        "landmarks_mapped": str(int(mapped.sum())),
        "marginals": options.marginals,
        "time_s": f"{wall:.3f}",
        "time_init_s": f"{t_init - t_start:.3f}",
        "time_factors_s": f"{t_build - t_init:.3f}",
        "time_solve_s": f"{t_solve - t_build:.3f}",
        "time_marginals_s": f"{t_end - t_solve:.3f}",
        "noise": config.noise.describe(),
        "fix_extrinsic": fix_info,
        "fix_extrinsic_s": f"{t_frame - t_fix:.3f}",
        "velocity_frame": frame_info,
        "velocity_frame_used": frame,
        "velocity_frame_s": f"{t_start - t_frame:.3f}",
        "initial_pose": "ground truth frame 0" if dataset.ground_truth is not None else "identity",
        "initial_pose_sigma": f"{config.initial_pose_sigma:g}",
        "gate_probability": f"{config.gate_probability:g}",
    }
    return FilterResult(
        mode=BATCH_MODE, timestamps_s=dataset.timestamps_s.copy(), world_T_imu=sol.world_T_imu,
        pose_covariance=pose_cov, m_world=m_world, landmark_covariance=lm_cov, landmark_initialized=mapped,
        n_updates=n_updates, n_rejected=n_rejected, n_skipped=n_skipped, n_initialized=np.zeros(N, np.int64),
        nis=np.zeros(0), nis_frame=np.zeros(0, np.int64), nis_landmark=np.zeros(0, np.int64),
        frame_time_s=np.full(N, wall / max(N, 1)), wall_time_s=wall, info=info,
        imu_T_cam=dataset.camera.imu_T_cam.copy())
