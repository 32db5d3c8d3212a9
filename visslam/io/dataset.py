"""The in-memory dataset: immutable, frames in names, batched layouts (leading axis first).

The course files store features densely as ``(4, M, N)`` with ``-1`` for "not observed";
here observations are kept sparse (one row per observed landmark and frame, sorted by
frame), which is what a filter consumes and is ~100x smaller.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from visslam.core.stereo import StereoCamera

DatasetFormat = Literal["A", "B"]


def frozen_array(a: object, dtype: object = np.float64) -> NDArray:
    """A read-only copy of ``a`` so a dataset can never be mutated through its arrays."""
    out = np.array(a, dtype=dtype, copy=True)
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class Observations:
    """Sparse stereo observations sorted by (frame, landmark).

    Attributes
    ----------
    frame : (P,) int64 frame index k of each observation
    landmark : (P,) int64 landmark column j
    z_px : (P, 4) float64 ``[uL, vL, uR, vR]`` pixels
    n_frames, n_landmarks : N and M of the dense layout
    frame_start : (N + 1,) int64, observations of frame k are rows
        ``frame_start[k]:frame_start[k + 1]``
    """

    frame: NDArray[np.int64]
    landmark: NDArray[np.int64]
    z_px: NDArray[np.float64]
    n_frames: int
    n_landmarks: int
    frame_start: NDArray[np.int64] = field(repr=False)

    @classmethod
    def from_arrays(cls, frame: NDArray, landmark: NDArray, z_px: NDArray,
                    n_frames: int, n_landmarks: int) -> Observations:
        """Build from unsorted (P,) frame, (P,) landmark and (P, 4) pixel arrays."""
        frame = np.asarray(frame, dtype=np.int64)
        landmark = np.asarray(landmark, dtype=np.int64)
        order = np.lexsort((landmark, frame))
        frame, landmark = frame[order], landmark[order]
        start = np.searchsorted(frame, np.arange(n_frames + 1), side="left")
        return cls(
            frame=frozen_array(frame, np.int64),
            landmark=frozen_array(landmark, np.int64),
            z_px=frozen_array(np.asarray(z_px, dtype=np.float64).reshape(-1, 4)[order]),
            n_frames=int(n_frames),
            n_landmarks=int(n_landmarks),
            frame_start=frozen_array(start, np.int64),
        )

    @classmethod
    def from_dense(cls, features: NDArray) -> Observations:
        """From the course's dense (4, M, N) array with ``-1`` where unobserved."""
        features = np.asarray(features, dtype=np.float64)
        observed = np.all(features != -1.0, axis=0)
        j, k = np.nonzero(observed)
        return cls.from_arrays(k, j, features[:, j, k].T, features.shape[2], features.shape[1])

    def __len__(self) -> int:
        return int(self.frame.shape[0])

    def at_frame(self, k: int) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Landmark ids (L,) and observations (L, 4) of frame ``k``."""
        s, e = self.frame_start[k], self.frame_start[k + 1]
        return self.landmark[s:e], self.z_px[s:e]

    def per_frame_counts(self) -> NDArray[np.int64]:
        """(N,) number of observations in each frame."""
        return np.diff(self.frame_start)

    def track_lengths(self) -> NDArray[np.int64]:
        """(M,) number of frames each landmark column is observed in."""
        return np.bincount(self.landmark, minlength=self.n_landmarks)

    def to_dense(self) -> NDArray[np.float64]:
        """The course's dense (4, M, N) array, ``-1`` where unobserved."""
        F = np.full((4, self.n_landmarks, self.n_frames), -1.0)
        F[:, self.landmark, self.frame] = self.z_px.T
        return F


@dataclass(frozen=True)
class NoiseParams:
    """Noise a generator applied, so a filter can use matched noise.

    Attributes
    ----------
    sigma_linear_velocity : (3,) m/s, white Gaussian per sample and axis
    sigma_angular_velocity : (3,) rad/s
    sigma_pixel : (4,) px for ``[uL, vL, uR, vR]``, independent per channel (with simgen's
        tracker-like ``[track_errors]``: the robust sigma of the non-jumped errors, not a matched value)
    outlier_fraction : fraction of observations replaced by mismatches (with ``[track_errors]``:
        jumped or replaced)
    """

    sigma_linear_velocity: NDArray[np.float64]
    sigma_angular_velocity: NDArray[np.float64]
    sigma_pixel: NDArray[np.float64]
    outlier_fraction: float = 0.0


@dataclass(frozen=True)
class GroundTruth:
    """Ground truth written by a generator.

    Attributes
    ----------
    world_T_imu : (N, 4, 4) true IMU poses
    m_world : (M, 3) true landmark positions
    linear_velocity_imu, angular_velocity_imu : (N, 3) true values of the measured twists: the
        body twists, with ``T[k+1] = T[k] exp(tau_k [v_k; w_k]^)``, the linear part in the frame
        ``velocity_frame`` (so measured = true + bias + noise key by key)
    outlier : (P,) bool, aligned with the dataset's observations
    bias_linear_velocity, bias_angular_velocity : (N, 3) or None, the IMU biases applied
    velocity_frame : "body" or "level" (heading-only, :mod:`visslam.core.level`): the frame the
        generator wrote the linear velocities in (ground truth: a filter's default must not read it)
    imu_T_cam : (4, 4) or None, the true extrinsic when the file stores another (a quirk of the
        stored calibration or a calibration error); None when the stored one is true
    K : (3, 3) or None, the true intrinsics when the file stores others (calibration errors)
    baseline_m : the true baseline when the file stores another, else None
    repeated_frames : (R,) int64 or None, frames k+1 whose shared features repeat frame k's pixels
    velocity_scale : the factor ``s`` of the written linear velocities, ``s v + bias + noise``
    angular_velocity_scale : the factor of the written angular velocities (a gyro scale error)
    time_offset_s : the IMU's clock offset: column k holds the twist at ``t_k + offset`` (s)
    velocity_direction_offset_s : the linear velocity is in the body frame of ``d`` s later (s)
    bias_correlation_time_s : correlation time of the Gauss-Markov bias (s); 0 = random walk
    z_px : (P, 4) or None, the noise-free pixels ``[uL, vL, uR, vR]`` of the observations (written
        with ``simgen``'s ``[track_errors]``), so each observation's error is ``z - z_px``
    jumped : (P,) bool or None, the observation carries a track jump (its feature slid onto another
        point at or before it, ``[track_errors]``); independent of ``outlier``
    """

    world_T_imu: NDArray[np.float64]
    m_world: NDArray[np.float64]
    linear_velocity_imu: NDArray[np.float64]
    angular_velocity_imu: NDArray[np.float64]
    outlier: NDArray[np.bool_]
    bias_linear_velocity: NDArray[np.float64] | None = None
    bias_angular_velocity: NDArray[np.float64] | None = None
    velocity_frame: str = "body"
    imu_T_cam: NDArray[np.float64] | None = None
    K: NDArray[np.float64] | None = None
    baseline_m: float | None = None
    repeated_frames: NDArray[np.int64] | None = None
    velocity_scale: float = 1.0
    angular_velocity_scale: float = 1.0
    time_offset_s: float = 0.0
    velocity_direction_offset_s: float = 0.0
    bias_correlation_time_s: float = 0.0
    z_px: NDArray[np.float64] | None = None
    jumped: NDArray[np.bool_] | None = None


@dataclass(frozen=True)
class Dataset:
    """A stereo + IMU dataset in the course's conventions.

    Attributes
    ----------
    timestamps_s : (N,) seconds, strictly increasing
    linear_velocity_imu : (N, 3) measured linear velocity (m/s), body frame by the course's
        convention (a file may use the level frame: :mod:`visslam.filter.velocity_frame`)
    angular_velocity_imu : (N, 3) measured body-frame angular velocity (rad/s)
    camera : StereoCamera (``K``, baseline, ``imu_T_cam``)
    observations : Observations
    format : "A" or "B", the file layout it came from (B for new data)
    path : the file it was read from, if any
    ground_truth, noise, scenario_toml, seed : present in generated files
    """

    timestamps_s: NDArray[np.float64]
    linear_velocity_imu: NDArray[np.float64]
    angular_velocity_imu: NDArray[np.float64]
    camera: StereoCamera
    observations: Observations
    format: DatasetFormat = "B"
    path: str | None = None
    ground_truth: GroundTruth | None = None
    noise: NoiseParams | None = None
    scenario_toml: str | None = None
    seed: int | None = None

    @property
    def n_frames(self) -> int:
        return int(self.timestamps_s.shape[0])

    @property
    def n_landmarks(self) -> int:
        return self.observations.n_landmarks

    @property
    def tau_s(self) -> NDArray[np.float64]:
        """(N,) step of each twist column, ``t[k+1] - t[k]``; 0 for the last column."""
        return np.append(np.diff(self.timestamps_s), 0.0)

    @property
    def twists_imu(self) -> NDArray[np.float64]:
        """(N, 6) measured twists ``[v; w]``."""
        return np.concatenate([self.linear_velocity_imu, self.angular_velocity_imu], axis=1)
