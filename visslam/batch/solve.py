"""Levenberg-Marquardt on the batch graph with an iterated chi-square gate for outliers.

Gate: at the initial estimate, observations with chi2 above ``initial_threshold`` (1000) are
set aside; then repeat {LM from the current estimate; re-gate *every* observation at
``threshold`` (chi2(3) quantile, 16.27 at 99.9 %)} until the accepted set no longer changes or
``max_rounds`` is reached. A robust kernel alone (Huber) did not converge on kitti03_like;
the gate does. LM uses Marquardt's diagonal damping (GTSAM's default stopped early there).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import gtsam
import numpy as np
from numpy.typing import NDArray

from visslam.batch import stereo3
from visslam.batch.graph import Factors, make_values, read_values
from visslam.batch.problem import BatchProblem
from visslam.errors import SolverError

INITIAL_GATE = 1000.0


@dataclass(frozen=True)
class GateRound:
    """One LM solve of the gate loop: iterations, final error, observations accepted."""

    iterations: int
    error: float
    accepted: int
    time_s: float


@dataclass(frozen=True)
class Solution:
    """Outcome of :func:`solve`.

    Attributes
    ----------
    world_T_imu : (N, 4, 4) poses
    m_world : (M, 3) landmarks, NaN where not kept
    accepted : (P,) bool, observations in the final graph (the others were gated out)
    chi2 : (P,) chi-square of every observation at the solution
    rounds : the LM solves of the gate loop
    converged : the gate's accepted set stopped changing within the allowed rounds
    values : the final GTSAM values (for marginals)
    graph : the final GTSAM graph
    """

    world_T_imu: NDArray[np.float64]
    m_world: NDArray[np.float64]
    accepted: NDArray[np.bool_]
    chi2: NDArray[np.float64]
    rounds: list[GateRound]
    converged: bool
    values: gtsam.Values
    graph: gtsam.NonlinearFactorGraph

    @property
    def iterations(self) -> int:
        return sum(r.iterations for r in self.rounds)

    @property
    def error(self) -> float:
        """Final graph error (half the sum of whitened squares of the accepted factors)."""
        return self.rounds[-1].error if self.rounds else float("nan")


def lm_params(max_iterations: int, relative_tol: float = 1e-10) -> gtsam.LevenbergMarquardtParams:
    """LM with Marquardt's diagonal damping and the given stopping rules."""
    p = gtsam.LevenbergMarquardtParams()
    p.setDiagonalDamping(True)
    p.setMaxIterations(int(max_iterations))
    p.setRelativeErrorTol(relative_tol)
    p.setAbsoluteErrorTol(0.0)
    return p


def observation_chi2(problem: BatchProblem, world_T_imu: NDArray, m_world: NDArray) -> NDArray[np.float64]:
    """(P,) chi-square (3 dof) of every observation of the problem at an estimate."""
    return stereo3.chi2(problem.camera, world_T_imu, m_world, problem.frame, problem.landmark, problem.z3,
                        problem.sigma3)


def solve(problem: BatchProblem, factors: Factors, world_T_imu: NDArray, m_world: NDArray, *, threshold: float,
          initial_threshold: float = INITIAL_GATE, gate: bool = True, max_rounds: int = 10,
          max_iterations: int = 100, relative_tol: float = 1e-10,
          report: Callable[[GateRound], None] | None = None) -> Solution:
    """Solve the batch problem from an initial estimate.

    Parameters
    ----------
    problem : BatchProblem
    factors : its factors (:func:`visslam.batch.graph.build_factors`)
    world_T_imu : (N, 4, 4) initial poses
    m_world : (M, 3) initial landmarks (kept rows finite)
    threshold : chi-square gate of the rounds (3 dof)
    initial_threshold : gate at the initial estimate
    gate : False solves once with every observation (e.g. with a robust kernel)
    max_rounds : LM solves at most
    max_iterations, relative_tol : LM stopping rules per solve
    report : called after each round

    Returns
    -------
    Solution
    """
    values = make_values(world_T_imu, m_world, problem.kept)
    c2 = observation_chi2(problem, world_T_imu, m_world)
    accepted = c2 <= initial_threshold if gate else np.ones(c2.shape[0], bool)
    rounds: list[GateRound] = []
    converged = False
    n_rounds = max_rounds if gate else 1
    for r in range(n_rounds):
        graph = factors.graph(accepted)
        t0 = time.perf_counter()
        optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, lm_params(max_iterations, relative_tol))
        try:
            values = optimizer.optimize()
        except RuntimeError as exc:  # GTSAM's exceptions arrive as RuntimeError
            raise SolverError(f"Levenberg-Marquardt failed in gate round {r + 1}: {str(exc).splitlines()[0]}") from None
        T, m = read_values(values, problem.n_frames, problem.kept)
        c2 = observation_chi2(problem, T, m)
        rounds.append(GateRound(iterations=int(optimizer.iterations()), error=float(graph.error(values)),
                                accepted=int(accepted.sum()), time_s=time.perf_counter() - t0))
        if report:
            report(rounds[-1])
        new = c2 <= threshold
        if not gate or np.array_equal(new, accepted):
            converged = True
            break
        if r < n_rounds - 1:  # else keep the set the last solve used
            accepted = new
    T, m = read_values(values, problem.n_frames, problem.kept)
    return Solution(world_T_imu=T, m_world=m, accepted=accepted, chi2=c2, rounds=rounds, converged=converged,
                    values=values, graph=graph)

