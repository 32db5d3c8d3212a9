"""GTSAM factors of a :class:`~visslam.batch.problem.BatchProblem`.

Conventions (checked against :mod:`visslam.core`): GTSAM's tangent order is ``[w; v]``, so
``Pose3.Expmap([w; v]) == se3.exp([v; w])``; ``GenericStereoFactor3D`` with
``Cal3_S2Stereo(fx, fy, 0, cx, cy, b)`` and ``body_P_sensor = imu_T_cam`` projects as
:func:`visslam.core.stereo.observe` (rows ``uL, uR`` and the mean ``v``). The relative motion
``exp(tau u^)`` of a step has covariance ``J tau^2 diag(sigma_w^2, sigma_v^2) J'`` with
``J = Pose3.ExpmapDerivative(tau u)`` (the measured twist's noise pushed onto the between
factor's error). With level-frame velocities the between factors are custom factors that form
the body motion at the current estimate (:mod:`visslam.batch.level_between`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from visslam.batch.level_between import level_between_factor
from visslam.batch.problem import BatchProblem

# GTSAM tangent [w; v] <-> the project's twist [v; w]
TO_GTSAM = np.r_[3:6, 0:3]

KERNELS = ("none", "huber", "cauchy")


def pose_key(k: int) -> int:
    """GTSAM key of frame ``k``'s pose."""
    return gtsam.symbol("x", int(k))


def landmark_key(j: int) -> int:
    """GTSAM key of landmark column ``j``."""
    return gtsam.symbol("l", int(j))


def between_covariances(problem: BatchProblem) -> NDArray[np.float64]:
    """(N - 1, 6, 6) covariances of the between factors in GTSAM's ``[w; v]`` order (level-frame
    velocity noise rotated into the body frame at the dead-reckoned tilt)."""
    out = np.empty((problem.n_frames - 1, 6, 6))
    for k, (xi, s) in enumerate(zip(problem.twist_step[:, TO_GTSAM], problem.step_sigma[:, TO_GTSAM])):
        J = gtsam.Pose3.ExpmapDerivative(xi)
        S = np.diag(s**2)
        if problem.step_noise_rotation is not None:  # [w; v]: the velocity block is the second
            C = problem.step_noise_rotation[k]
            S[3:, 3:] = C @ S[3:, 3:] @ C.T
        out[k] = J @ S @ J.T
    return out


@dataclass(frozen=True)
class Factors:
    """The factors of a problem, built once; a graph is the fixed ones plus a subset of stereo.

    Attributes
    ----------
    fixed : list of the pose prior, the between factors and the weak landmark priors
    stereo : list (P,) of stereo factors, in the problem's observation order
    """

    fixed: list[Any]
    stereo: list[Any]

    def graph(self, active: NDArray[np.bool_]) -> gtsam.NonlinearFactorGraph:
        """A graph with every fixed factor and the stereo factors where ``active`` (P,) is True."""
        g = gtsam.NonlinearFactorGraph()
        for f in self.fixed:
            g.add(f)
        for i in np.flatnonzero(active):
            g.add(self.stereo[i])
        return g


def stereo_noise(problem: BatchProblem, kernel: str = "none", kernel_threshold: float = 2.796) -> Any:
    """The shared stereo noise model: diagonal stds of ``[uL, uR, v]``, optionally robust."""
    base = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(problem.sigma3, dtype=np.float64))
    if kernel == "none":
        return base
    if kernel == "huber":
        return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(kernel_threshold), base)
    if kernel == "cauchy":
        return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(kernel_threshold), base)
    raise ValueError(f"unknown kernel {kernel!r}")


def landmark_priors(problem: BatchProblem, m_world: NDArray) -> list[Any]:
    """Weak priors ``N(m_world[j], landmark_prior_sigma^2 I)`` on every kept landmark."""
    weak = gtsam.noiseModel.Isotropic.Sigma(3, problem.landmark_prior_sigma)
    return [gtsam.PriorFactorPoint3(landmark_key(j), np.asarray(m_world[j], dtype=np.float64), weak)
            for j in np.flatnonzero(problem.kept)]


def build_factors(problem: BatchProblem, m_world_prior: NDArray | None = None, kernel: str = "none",
                  kernel_threshold: float = 2.796) -> Factors:
    """Every factor of the problem.

    Parameters
    ----------
    problem : BatchProblem
    m_world_prior : (M, 3) means of weak landmark priors (rows of landmarks that are not
        kept are ignored), or None for none
    kernel : "none", "huber" or "cauchy" robust kernel on the stereo factors
    kernel_threshold : the kernel's threshold on the whitened residual
    """
    fixed: list[Any] = [gtsam.PriorFactorPose3(pose_key(0), gtsam.Pose3(problem.world_T_imu0),
                                               gtsam.noiseModel.Isotropic.Sigma(6, problem.prior_sigma))]
    for k, cov in enumerate(between_covariances(problem)):
        noise = gtsam.noiseModel.Gaussian.Covariance(cov)
        if problem.velocity_frame == "body":
            fixed.append(gtsam.BetweenFactorPose3(pose_key(k), pose_key(k + 1), gtsam.Pose3(problem.imu_T_imu_next[k]),
                                                  noise))
        else:  # the relative motion depends on pose k's tilt: formed at the estimate
            fixed.append(level_between_factor(pose_key(k), pose_key(k + 1), problem.twists[k],
                                              float(problem.tau_s[k]), problem.velocity_frame, noise))
    if m_world_prior is not None:
        fixed += landmark_priors(problem, m_world_prior)
    K = problem.camera.K
    cal = gtsam.Cal3_S2Stereo(K[0, 0], K[1, 1], 0.0, K[0, 2], K[1, 2], problem.camera.baseline_m)
    body_P_sensor = gtsam.Pose3(problem.camera.imu_T_cam)
    noise = stereo_noise(problem, kernel, kernel_threshold)
    stereo = [gtsam.GenericStereoFactor3D(gtsam.StereoPoint2(z[0], z[1], z[2]), noise, pose_key(k), landmark_key(j),
                                          cal, body_P_sensor)
              for k, j, z in zip(problem.frame.tolist(), problem.landmark.tolist(), problem.z3.tolist())]
    return Factors(fixed=fixed, stereo=stereo)


def make_values(world_T_imu: NDArray, m_world: NDArray, kept: NDArray) -> gtsam.Values:
    """GTSAM values: every pose (N, 4, 4) and the kept landmarks' points (M, 3)."""
    v = gtsam.Values()
    for k, T in enumerate(np.asarray(world_T_imu, dtype=np.float64)):
        v.insert(pose_key(k), gtsam.Pose3(T))
    for j in np.flatnonzero(kept):
        v.insert(landmark_key(j), np.asarray(m_world[j], dtype=np.float64))
    return v


def read_values(values: gtsam.Values, n_frames: int, kept: NDArray) -> tuple[NDArray, NDArray]:
    """Poses (N, 4, 4) and landmarks (M, 3) from GTSAM values (NaN for landmarks not kept)."""
    T = np.stack([values.atPose3(pose_key(k)).matrix() for k in range(n_frames)])
    m = np.full((kept.shape[0], 3), np.nan)
    for j in np.flatnonzero(kept):
        m[j] = values.atPoint3(landmark_key(j))
    return T, m
