"""The joint VI-SLAM EKF over the pose and the active landmarks, stepped frame by frame.

Per frame k: predict with twist k-1, then the variant's frame policy
(:mod:`visslam.filter.frame_policy`; for EKF-SLAM: marginalize landmarks whose track ended,
update with the landmarks in the state, initialize the newly seen ones). The track policy
(:mod:`visslam.filter.track_policy`) may end a landmark whose observations keep failing the
gate and start a new one of the same column from the last of them. The landmark-initialization
policy (:mod:`visslam.filter.landmark_init`) decides when a newly seen landmark enters the state
and the map (by default once its first update passes the gate).

Landmarks have internal ids: a column's first landmark has the column's index, landmarks
started by the track policy get ids from M on; the map (``m_world`` ...) stays per column and
holds, of a column's landmarks, the one with the most accepted updates.

The loop is the same for every filter variant; the variant (a component, chosen by
``config.variant`` or passed in) does the predict, update, initialize and marginalize steps,
names its frame policy and converts its covariance to the harness's convention; this class
keeps the bookkeeping (landmark ids, the map, the counters) the frame policy works through.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from visslam.filter import velocity_frame
from visslam.filter.config import FilterConfig
from visslam.filter.landmark_init import LandmarkInit
from visslam.filter.layout import POSE
from visslam.filter.observation_noise import age_variance
from visslam.filter.state import JointState
from visslam.filter.track_policy import TrackPolicy
from visslam.filter.update import UpdateOutcome
from visslam.filter.variants import SlamVariant, get_variant
from visslam.io.dataset import Dataset


def last_observed_frame(dataset: Dataset) -> NDArray[np.int64]:
    """(M,) last frame each landmark column is observed in (-1 if never)."""
    last = np.full(dataset.n_landmarks, -1, dtype=np.int64)
    obs = dataset.observations
    last[obs.landmark] = obs.frame  # rows are sorted by frame: the last write wins
    return last


class FrameCounts:
    """Per-frame counters and NIS records of a run, preallocated."""

    def __init__(self, n_frames: int) -> None:
        self.n_updates = np.zeros(n_frames, np.int64)
        self.n_rejected = np.zeros(n_frames, np.int64)
        self.n_skipped = np.zeros(n_frames, np.int64)
        self.n_initialized = np.zeros(n_frames, np.int64)
        self.n_split = np.zeros(n_frames, np.int64)
        self._nis: list[NDArray] = []
        self._nis_frame: list[NDArray] = []
        self._nis_landmark: list[NDArray] = []

    def record_nis(self, k: int, landmarks: NDArray[np.int64], nis: NDArray[np.float64]) -> None:
        """Keep the NIS (L,) of the accepted updates of frame k and their landmarks (L,)."""
        self._nis.append(nis)
        self._nis_frame.append(np.full(nis.shape[0], k, np.int64))
        self._nis_landmark.append(np.asarray(landmarks, np.int64))

    def nis_arrays(self) -> tuple[NDArray, NDArray, NDArray]:
        """All recorded NIS values (Q,), their frames (Q,) and landmarks (Q,), in order."""
        if not self._nis:
            return np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64)
        return np.concatenate(self._nis), np.concatenate(self._nis_frame), np.concatenate(self._nis_landmark)


class SlamFilter:
    """Marginalizing joint EKF; call :meth:`step` for k = 0..N-1 in order.

    Attributes
    ----------
    state : JointState after the last step
    m_world : (M, 3) map (NaN where not initialized), filled by :meth:`finish`
    landmark_covariance : (M, 3, 3) marginal covariances at marginalization, filled by :meth:`finish`
    initialized : (M,) bool, columns with an initialized landmark
    init_frame : (M,) frame whose observation initialized the column's mapped landmark (-1: none)
    counts : FrameCounts
    variant : the SlamVariant component
    frame_policy : the variant's FramePolicy (its per-frame rule)
    track_policy : the TrackPolicy component
    landmark_init : the LandmarkInit component (when a new landmark enters the state)
    """

    def __init__(self, dataset: Dataset, config: FilterConfig, world_T_imu0: NDArray[np.float64],
                 variant: SlamVariant | None = None) -> None:
        self.ds, self.cfg = dataset, config
        velocity_frame.check(config.velocity_frame)  # "auto" is resolved by run_filter, not here
        self.variant = (get_variant(config.variant, config.landmark_chart, config.observation_jacobians)
                        if variant is None else variant)
        self.frame_policy = self.variant.frame_policy()
        M = dataset.n_landmarks
        self.state = self.variant.start(JointState.initial(world_T_imu0, config.initial_pose_sigma**2 * np.eye(6)))
        self.m_world = np.full((M, 3), np.nan)
        self.landmark_covariance = np.full((M, 3, 3), np.nan)
        self.landmark_chart_coordinates = np.full((M, 3), np.nan)  # chart data at marginalization
        self.landmark_chart_covariance = np.full((M, 3, 3), np.nan)
        self.landmark_anchors = np.full((M, 4, 4), np.nan)
        self._snapshots: list[tuple] = []  # stored landmarks still to convert (see _store)
        self.init_frame = np.full(M, -1, np.int64)  # frame whose observation initialized each landmark
        self.initialized = np.zeros(M, bool)
        self.counts = FrameCounts(dataset.n_frames)
        # Internal landmark ids: column j's first landmark is j; the track policy's new ones get
        # M, M + 1, ... (the per-id arrays grow when they do, see _grow).
        self.track_policy = TrackPolicy(config.track_policy, config.split_after, M)
        self._lid = np.arange(M, dtype=np.int64)  # column -> id of its current landmark
        self._column = np.arange(M, dtype=np.int64)  # landmark id -> its column
        self._next_id = M
        self._last = last_observed_frame(dataset)  # landmark id -> last frame it may be observed in
        self._slot = np.full(M, -1, np.int64)  # landmark id -> position in the state
        self._started = np.zeros(M, bool)  # landmark ids initialized
        self._start_frame = np.full(M, -1, np.int64)
        self._n_accepted = np.zeros(M, np.int64)  # accepted updates per landmark id
        self._mapped_updates = np.full(M, -1, np.int64)  # accepted updates of each column's mapped landmark
        self._twists, self._tau = dataset.twists_imu, dataset.tau_s
        self._v = config.noise.pixel_variance
        self._gate = config.gate
        self._robust = config.robust_weights
        self._first_seen = np.full(M, -1, np.int64)  # landmark id -> frame of its first usable observation
        self.landmark_init = LandmarkInit(config.landmark_init, dataset.camera, self._gate, self._v,
                                          config.min_disparity_px, M)

    def _set_state(self, state: JointState) -> None:
        self._slot[self.state.ids] = -1
        self._slot[state.ids] = np.arange(state.n_active)
        self.state = state

    def _store(self, mask: NDArray[np.bool_]) -> None:
        """Copy the active landmarks where ``mask`` into the map (their final estimate), each
        into its column unless the column already holds a landmark with more accepted updates.

        The chart coordinates and anchors go in at once; what the variant converts (world points
        and covariances) is kept as a snapshot of the landmark's blocks and converted for every
        landmark at once by :meth:`finish` (one batched call instead of one per frame)."""
        s = self.state
        if self.landmark_init.on_probation:  # a landmark without an accepted update is not mapped
            unconfirmed = mask & (self._n_accepted[s.ids] == 0)
            self.landmark_init.n_unconfirmed += int(np.count_nonzero(unconfirmed))
            mask = mask & ~unconfirmed
        ids = s.ids[mask]
        cols = self._column[ids]
        better = self._n_accepted[ids] >= self._mapped_updates[cols]
        rows, cols, ids = np.flatnonzero(mask)[better], cols[better], ids[better]
        self._mapped_updates[cols] = self._n_accepted[ids]
        self.init_frame[cols] = self._start_frame[ids]
        if rows.size == 0:
            return
        self.landmark_chart_coordinates[cols] = s.m_world[rows]
        if s.anchors is not None:
            self.landmark_anchors[cols] = s.anchors[rows]
        P, lm = s.P, s.layout.landmark_columns(rows)  # (r, 3) their state columns
        data = {k: v[rows] for k, v in s.landmark_data.items()}
        self._snapshots.append((cols, s.world_T_imu, s.m_world[rows], data, P[POSE, POSE].copy(),
                                P[POSE][:, lm].transpose(1, 0, 2), P[lm[:, :, None], lm[:, None, :]]))

    def _convert_stored(self) -> None:
        """Convert the stored snapshots (the last of each column: a later one replaced an earlier
        one only when better) into the map: world points, covariances, chart covariances."""
        if not self._snapshots:
            return
        cols, mu, theta, data, P_pose, P_cross, P_lm = zip(*self._snapshots)
        self._snapshots = []
        counts = [c.size for c in cols]
        cols = np.concatenate(cols)
        _, last_reversed = np.unique(cols[::-1], return_index=True)
        sel = cols.size - 1 - last_reversed  # each column's last snapshot
        per_call = np.repeat(np.arange(len(counts)), counts)[sel]  # the store call each comes from
        data = {k: np.concatenate([d[k] for d in data])[sel] for k in data[0]}
        m, C, C_chart = self.variant.landmark_moments(np.stack(mu)[per_call], np.concatenate(theta)[sel], data,
                                                      np.stack(P_pose)[per_call], np.concatenate(P_cross)[sel],
                                                      np.concatenate(P_lm)[sel])
        cols = cols[sel]
        self.m_world[cols], self.landmark_covariance[cols], self.landmark_chart_covariance[cols] = m, C, C_chart

    def _grow(self, n_ids: int) -> None:
        """Make room for landmark ids below ``n_ids`` (amortized: at least half again)."""
        size = self._column.shape[0]
        if n_ids <= size:
            return
        extra = max(n_ids - size, size // 2)
        for name, fill in (("_column", -1), ("_last", -1), ("_slot", -1), ("_started", False),
                           ("_start_frame", -1), ("_n_accepted", 0), ("_first_seen", -1)):
            a = getattr(self, name)
            setattr(self, name, np.concatenate([a, np.full(extra, fill, a.dtype)]))
        self.track_policy.grow(size + extra)
        self.landmark_init.grow(size + extra)

    def _split(self, columns: NDArray[np.int64]) -> None:
        """End the current landmarks of ``columns`` (marginalize, map) and give each column a new
        landmark id that lives until the column's last frame; it is initialized this frame."""
        s = self.state
        ending = np.isin(s.ids, self._lid[columns])
        self._store(ending)
        self._set_state(self.variant.marginalize(s, ~ending))
        self._grow(self._next_id + columns.size)
        new = self._next_id + np.arange(columns.size)
        self._next_id += columns.size
        self._column[new] = columns
        self._last[new] = self._last[self._lid[columns]]
        self._lid[columns] = new

    def _drop(self, ids: NDArray[np.int64]) -> None:
        """Remove the landmarks ``ids`` (never updated) from the state unmapped; their columns
        start again (initialized this frame from the rejected observation)."""
        s = self.state
        self._set_state(self.variant.marginalize(s, ~np.isin(s.ids, ids)))
        self._started[ids] = False
        self.track_policy.reset(ids)
        self.landmark_init.n_refused += int(ids.size)

    def pose_covariance(self) -> NDArray[np.float64]:
        """(6, 6) current pose covariance in the harness's convention ``T_true = mu exp(xi^)``."""
        return self.variant.pose_covariance(self.state)

    def step(self, k: int) -> None:
        """Process frame k: the prediction from frame k-1 first when k > 0, then the variant's
        frame policy (:mod:`visslam.filter.frame_policy`)."""
        if k > 0:
            cfg, s = self.cfg, self.state
            u, tau, mu = self._twists[k - 1], float(self._tau[k - 1]), s.world_T_imu
            frame = cfg.velocity_frame  # the body twist at the current mean (the measured one in "body")
            u_body = velocity_frame.body_twist(frame, mu, u)
            W_body = velocity_frame.body_noise(frame, mu, cfg.noise.process_noise(tau))
            self.state = self.variant.predict(s, u_body, tau, W_body, velocity_frame.jacobian_function(frame, u, tau))
            self.landmark_init.after_predict(u_body, tau, W_body)
        self.frame_policy.process(self, k)

    # --- the operations a frame policy uses (visslam.filter.frame_policy.FrameContext) -----
    def observations(self, k: int) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Frame k's landmark columns (L,) and observations (L, 4)."""
        return self.ds.observations.at_frame(k)

    def ended(self, k: int) -> NDArray[np.bool_]:
        """(A,) active landmarks whose track ended before frame k."""
        return self._last[self.state.ids] < k

    def marginalize(self, ended: NDArray[np.bool_]) -> None:
        """Store the active landmarks where ``ended`` (A,) into the map and drop them from the state."""
        self._store(ended)
        self._set_state(self.variant.marginalize(self.state, ~ended))

    def slots(self, columns: NDArray[np.int64]) -> NDArray[np.int64]:
        """(L,) state positions of the columns' current landmarks (-1: not in the state)."""
        return self._slot[self._lid[columns]]

    def ids(self, columns: NDArray[np.int64]) -> NDArray[np.int64]:
        """(L,) internal ids of the columns' current landmarks."""
        return self._lid[columns]

    def started(self, ids: NDArray[np.int64]) -> NDArray[np.bool_]:
        """(L,) landmark ids that were initialized (in the state or marginalized)."""
        return self._started[ids]

    def update(self, k: int, columns: NDArray[np.int64], slots: NDArray[np.int64],
               z: NDArray[np.float64]) -> UpdateOutcome:
        """The variant's gated update with observations z (L, 4) of the landmarks at ``slots``
        (of ``columns``), counted for frame k."""
        c = self.counts
        v = self._v
        if self.cfg.observation_noise == "age":  # V + a diag(s^2) at track age a
            v = age_variance(v, k - self._first_seen[self._lid[columns]], self.cfg.age_step_px)
        self.state, out = self.variant.update(self.ds.camera, self.state, slots, z, v, self._gate,
                                              self.cfg.covariance_update, self._robust)
        c.n_updates[k] = int(np.count_nonzero(out.accepted))
        c.n_rejected[k] = slots.size - c.n_updates[k]
        c.record_nis(k, columns[out.accepted], out.nis[out.accepted])
        self._n_accepted[self._lid[columns[out.accepted]]] += 1
        return out

    def split(self, k: int, columns: NDArray[np.int64], accepted: NDArray[np.bool_]) -> bool:
        """Ask the track policy about the update of ``columns`` (L,); split the columns it names
        (their last observation initializes the new landmark: counted there). True if any."""
        ids = self._lid[columns]
        dropped = False
        if self.landmark_init.on_probation:  # a rejected first update: the views disagree
            drop = ~accepted & (self._n_accepted[ids] == 0)
            if np.any(drop):
                self._drop(ids[drop])
                self.counts.n_rejected[k] -= int(np.count_nonzero(drop))  # counted where they start again
                columns, ids, accepted, dropped = columns[~drop], ids[~drop], accepted[~drop], True
        split = self.track_policy.after_update(ids, accepted)
        if not np.any(split):
            return dropped
        self._split(columns[split])
        self.counts.n_rejected[k] -= int(np.count_nonzero(split))
        self.counts.n_split[k] = int(np.count_nonzero(split))
        return True

    def initialize(self, k: int, columns: NDArray[np.int64], z: NDArray[np.float64]) -> None:
        """Initialize the columns' current landmarks from z (L, 4) at frame k (the valid ones
        the landmark-initialization policy admits; it holds the others)."""
        ids = self._lid[columns]
        self._first_seen[ids] = np.where(self._first_seen[ids] < 0, k, self._first_seen[ids])
        admit = self.landmark_init.admit(k, ids, z)
        if not np.all(admit):  # held observations are not used: counted as skipped
            self.counts.n_skipped[k] += int(np.count_nonzero(~admit))
            columns, z, ids = columns[admit], z[admit], ids[admit]
        s_new, valid = self.variant.initialize(self.ds.camera, self.state, ids, z, self._v, self.cfg.min_disparity_px)
        self.counts.n_skipped[k] += int(np.count_nonzero(~valid))
        self._set_state(s_new)
        self._started[ids[valid]] = True
        self._start_frame[ids[valid]] = k
        self.initialized[columns[valid]] = True
        self.counts.n_initialized[k] = int(np.count_nonzero(valid))

    def finish(self) -> None:
        """Store the landmarks still active at the end into the map, and convert the map's
        points and covariances (:meth:`_store`)."""
        if self.state.n_active:
            self._store(np.ones(self.state.n_active, bool))
        self._convert_stored()
        if self.landmark_init.on_probation:  # columns whose landmarks were all unconfirmed
            self.initialized &= np.isfinite(self.m_world[:, 0])
