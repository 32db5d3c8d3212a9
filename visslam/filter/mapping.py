"""Landmark mapping with the poses held fixed: independent 3x3 EKFs, batched per frame.

With a known pose the landmarks are independent, so each keeps its own mean and 3x3
covariance; a frame costs one batched update of the landmarks it observes.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from visslam.filter.config import FilterConfig
from visslam.filter.initialize import triangulate_new, triangulation_covariance
from visslam.filter.slam import FrameCounts
from visslam.filter.update import in_front, landmark_update, usable
from visslam.io.dataset import Dataset


class MappingFilter:
    """Call :meth:`step` for k = 0..N-1 with the fixed poses ``world_T_imu`` (N, 4, 4)."""

    def __init__(self, dataset: Dataset, config: FilterConfig, world_T_imu: NDArray[np.float64]) -> None:
        self.ds, self.cfg, self.poses = dataset, config, world_T_imu
        M = dataset.n_landmarks
        self.m_world = np.full((M, 3), np.nan)
        self.landmark_covariance = np.full((M, 3, 3), np.nan)
        self.initialized = np.zeros(M, bool)
        self.counts = FrameCounts(dataset.n_frames)
        self._v = config.noise.pixel_variance
        self._gate = config.gate

    def step(self, k: int) -> None:
        """Process frame k: update the landmarks already mapped, then triangulate the new ones."""
        cfg, mu = self.cfg, self.poses[k]
        lm, z = self.ds.observations.at_frame(k)
        ok = usable(z, cfg.min_disparity_px)
        known = self.initialized[lm]
        upd = np.flatnonzero(ok & known)
        front = in_front(self.ds.camera, mu, self.m_world[lm[upd]], cfg.min_depth_m)
        upd = upd[front]
        self.counts.n_skipped[k] = int(np.count_nonzero(~ok) + np.count_nonzero(~front))
        if upd.size:
            j = lm[upd]
            m, Sigma, out = landmark_update(self.ds.camera, mu, self.m_world[j], self.landmark_covariance[j],
                                            z[upd], self._v, self._gate, cfg.observation_jacobians)
            self.m_world[j], self.landmark_covariance[j] = m, Sigma
            self.counts.n_updates[k] = int(np.count_nonzero(out.accepted))
            self.counts.n_rejected[k] = upd.size - self.counts.n_updates[k]
            self.counts.record_nis(k, j[out.accepted], out.nis[out.accepted])
        new = np.flatnonzero(ok & ~known)
        if new.size:
            m_new, _, G_z, valid = triangulate_new(self.ds.camera, mu, z[new], cfg.min_disparity_px)
            self.counts.n_skipped[k] += int(np.count_nonzero(~valid))
            j = lm[new[valid]]
            self.m_world[j] = m_new[valid]
            self.landmark_covariance[j] = triangulation_covariance(G_z[valid], self._v)  # pose known: G_z V G_z'
            self.initialized[j] = True
            self.counts.n_initialized[k] = j.size

    def finish(self) -> None:
        """Nothing left to store: every landmark's estimate lives in the map from the start."""
