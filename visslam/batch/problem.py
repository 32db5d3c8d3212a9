"""The batch MAP problem in numpy, before any GTSAM object exists.

Unknowns: a pose ``world_T_imu`` per frame and a point ``m_world`` per landmark column seen
in at least two frames. Measurements:

- a prior on pose 0 at the filter's initial pose with std ``initial_pose_sigma``;
- a relative motion per step, ``exp(tau_k u_k^)``, whose error is ``tau_k`` times the twist
  noise pushed through the right Jacobian of the exponential (:mod:`visslam.batch.graph`);
  with level-frame velocities the body twist ``u_k`` depends on pose k's tilt, so the factor
  forms it at the current estimate (:mod:`visslam.batch.level_between`);
- a stereo measurement ``[uL, uR, v]`` per observation of a kept landmark (:mod:`stereo3`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from visslam.batch import stereo3
from visslam.batch.landmarks import frame_counts
from visslam.core import level, se3
from visslam.core.stereo import StereoCamera
from visslam.filter.noise import NoiseConfig
from visslam.filter.predict import dead_reckoning
from visslam.filter.velocity_frame import body_twist
from visslam.io.dataset import Dataset

# Twist noise stds below this (m/s, rad/s per sample) are raised to it, so a noiseless file
# still gives finite information; a noiseless batch then stays on the truth.
MIN_TWIST_SIGMA = 1e-6
MIN_PRIOR_SIGMA = 1e-9  # the pose-0 prior std floor (m, rad) when initial_pose_sigma is 0
LANDMARK_PRIOR_SIGMA_M = 1000.0  # weak prior on every landmark: marginals of far points exist


@dataclass(frozen=True)
class BatchProblem:
    """Everything the batch solves, frames in names, batched layouts.

    Attributes
    ----------
    camera : StereoCamera (intrinsics, baseline, ``imu_T_cam`` after the extrinsic fix)
    world_T_imu0 : (4, 4) prior mean of pose 0
    prior_sigma : std (m and rad) of the pose-0 prior
    imu_T_imu_next : (N - 1, 4, 4) measured relative motions ``exp(tau_k u_k^)``
    twist_step : (N - 1, 6) ``tau_k u_k`` (``[v; w]``), where the Jacobians are evaluated
    step_sigma : (N - 1, 6) stds of ``tau_k`` times the twist noise, ``[v; w]``
    frame, landmark : (P,) int64 observations of kept landmarks, in frame order
    obs_index : (P,) int64 row of each observation in the dataset's observations
    z3 : (P, 3) ``[uL, uR, v]``
    sigma3 : (3,) stds of ``[uL, uR, v]``
    kept : (M,) bool, landmarks seen in at least two frames (the others are not unknowns)
    landmark_prior_sigma : std (m) of the weak prior on each landmark
    velocity_frame : "body" or "level" (:mod:`visslam.filter.velocity_frame`); with "level",
        ``imu_T_imu_next`` and ``twist_step`` are the body motions at the dead-reckoned poses (the
        noise models' linearization points) and the factors re-form them at the estimate
    twists : (N - 1, 6) measured twists of the steps, tau_s : (N - 1,) their steps (level only)
    step_noise_rotation : (N - 1, 3, 3) ``R_tilt'`` at the dead-reckoned poses: the level-frame
        velocity noise in the body frame (level only)
    """

    camera: StereoCamera
    world_T_imu0: NDArray[np.float64]
    prior_sigma: float
    imu_T_imu_next: NDArray[np.float64]
    twist_step: NDArray[np.float64]
    step_sigma: NDArray[np.float64]
    frame: NDArray[np.int64]
    landmark: NDArray[np.int64]
    obs_index: NDArray[np.int64]
    z3: NDArray[np.float64]
    sigma3: NDArray[np.float64]
    kept: NDArray[np.bool_]
    landmark_prior_sigma: float = LANDMARK_PRIOR_SIGMA_M
    velocity_frame: str = "body"
    twists: NDArray[np.float64] | None = None
    tau_s: NDArray[np.float64] | None = None
    step_noise_rotation: NDArray[np.float64] | None = None

    @property
    def n_frames(self) -> int:
        return int(self.imu_T_imu_next.shape[0]) + 1

    @property
    def n_landmarks(self) -> int:
        return int(self.kept.shape[0])


def make_problem(dataset: Dataset, noise: NoiseConfig, world_T_imu0: NDArray, initial_pose_sigma: float,
                 velocity_frame: str = "body") -> BatchProblem:
    """The batch problem of a dataset with the filter's noise and initial pose.

    Parameters
    ----------
    dataset : Dataset (extrinsic fix already applied)
    noise : NoiseConfig, as the filter uses it (twist and pixel stds)
    world_T_imu0 : (4, 4) pose-0 prior mean (:func:`visslam.filter.run.initial_pose`)
    initial_pose_sigma : pose-0 prior std (m and rad)
    velocity_frame : frame of the file's linear velocities, "body" or "level"
    """
    obs = dataset.observations
    tau = dataset.tau_s[:-1]
    level_steps: dict = {}
    if velocity_frame == "body":
        step = tau[:, None] * dataset.twists_imu[:-1]
    else:  # the body motions at dead reckoning; the factors re-form them at the estimate
        dr = dead_reckoning(world_T_imu0, dataset.twists_imu, dataset.tau_s, velocity_frame)[:-1]
        step = tau[:, None] * body_twist(velocity_frame, dr, dataset.twists_imu[:-1])
        level_steps = dict(twists=np.array(dataset.twists_imu[:-1]), tau_s=np.array(tau),
                           step_noise_rotation=level.level_to_body(dr[:, :3, :3]))
    sigma = np.maximum(np.concatenate([noise.sigma_linear_velocity, noise.sigma_angular_velocity]), MIN_TWIST_SIGMA)
    kept = frame_counts(obs.frame, obs.landmark, dataset.n_landmarks) >= 2
    use = np.flatnonzero(kept[obs.landmark])
    return BatchProblem(
        camera=dataset.camera, world_T_imu0=np.asarray(world_T_imu0, dtype=np.float64),
        prior_sigma=max(float(initial_pose_sigma), MIN_PRIOR_SIGMA),
        imu_T_imu_next=se3.exp(step), twist_step=step, step_sigma=np.abs(tau)[:, None] * sigma[None, :],
        frame=np.asarray(obs.frame[use], dtype=np.int64), landmark=np.asarray(obs.landmark[use], dtype=np.int64),
        obs_index=use.astype(np.int64), z3=stereo3.measurement3(obs.z_px[use]),
        sigma3=stereo3.sigma3(noise.sigma_pixel), kept=kept, velocity_frame=velocity_frame, **level_steps)


def restrict_landmarks(problem: BatchProblem, keep: NDArray[np.bool_]) -> BatchProblem:
    """The problem with only the landmarks in ``keep`` (M,) (and their observations) as unknowns."""
    kept = problem.kept & np.asarray(keep, dtype=bool)
    use = kept[problem.landmark]
    return replace(problem, frame=problem.frame[use], landmark=problem.landmark[use],
                   obs_index=problem.obs_index[use], z3=problem.z3[use], kept=kept)
