"""The sliding-window frame policy of the MSCKF: clone, update with finished tracks, marginalize.

Per frame k (after the prediction):

1. clone the pose into the window (:meth:`visslam.filter.state.JointState.add_clone`);
2. buffer the frame's usable observations per landmark column (its *track* in the window);
3. a track is *finished* when its feature is not seen in frame k (the track ended) or, when the
   window is over ``window`` clones, when it has an observation at the oldest clone (about to be
   marginalized; its observations are used now and the feature starts a new track next frame);
4. each finished track of at least ``min_track`` observations is triangulated over its clones
   (:func:`.features.triangulate_track`); a feature whose own whitened residual fails the
   chi-square test (4n - 3 dof at the gate probability) or that is not in front of every
   clone is rejected; the others are projected onto the left null space of their ``H_f``,
   gated one by one (chi-square, 3n - 3 dof) and stacked into one compressed
   :func:`visslam.filter.update.kalman_update`;
5. the oldest clones beyond the window are marginalized (dropped).

Every observation is used at most once. The NIS of a feature of n observations has 3n - 3
degrees of freedom; it is recorded mapped to the 4-dof chi-square by its tail probability
(``chi2_4^-1(chi2_{3n-3}(nis))``), so the harness's NIS check (4 dof per record) reads it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.special import chdtrc, chdtri

from visslam.core import se3
from visslam.filter.frame_policy import FrameContext, FramePolicy
from visslam.filter.gate import mahalanobis
from visslam.filter.layout import CLONE_DIM
from visslam.filter.measurement import MeasurementPrediction
from visslam.filter.msckf import features
from visslam.filter.state import JointState
from visslam.filter.update import kalman_update, usable


def chi2_quantile(probability: float, dof: NDArray | int) -> NDArray:
    """The chi-square (``dof``) quantile at ``probability`` (inf at 1)."""
    return np.inf * np.ones_like(np.asarray(dof, float)) if probability >= 1.0 else chdtri(dof, 1.0 - probability)


def as_four_dof(nis: NDArray, dof: NDArray | int) -> NDArray:
    """NIS of ``dof`` degrees of freedom mapped to the 4-dof chi-square of the same tail probability."""
    return chdtri(4, np.clip(chdtrc(dof, nis), 1e-300, 1.0))


class TrackBuffer:
    """The observations of the window not used yet: landmark column, frame and z per row."""

    def __init__(self) -> None:
        self.col = np.zeros(0, np.int64)
        self.frame = np.zeros(0, np.int64)
        self.z = np.zeros((0, 4))

    def append(self, col: NDArray[np.int64], frame: int, z: NDArray[np.float64]) -> None:
        self.col = np.concatenate([self.col, col])
        self.frame = np.concatenate([self.frame, np.full(col.shape[0], frame, np.int64)])
        self.z = np.concatenate([self.z, z])

    def take(self, rows: NDArray[np.bool_]) -> tuple[NDArray, NDArray, NDArray]:
        """Remove the rows where ``rows`` and return their columns, frames and z."""
        out = self.col[rows], self.frame[rows], self.z[rows]
        keep = ~rows
        self.col, self.frame, self.z = self.col[keep], self.frame[keep], self.z[keep]
        return out


class SlidingWindowFrame(FramePolicy):
    """The MSCKF's per-frame rule (module docstring); one instance per run (it keeps the tracks).

    Parameters
    ----------
    window : clones kept after each frame (>= 2), min_track : observations a track needs (>= 2);
        None: the run's ``cfg.msckf_window`` and ``cfg.msckf_min_track``
    """

    name = "sliding_window"

    def __init__(self, window: int | None = None, min_track: int | None = None) -> None:
        self.window, self.min_track = window, min_track
        self.tracks = TrackBuffer()
        self.frames = np.zeros(0, np.int64)  # frame of each clone, oldest first

    def process(self, flt: FrameContext, k: int) -> None:
        cfg = flt.cfg
        if self.window is None:
            self.window = cfg.msckf_window
        if self.min_track is None:
            self.min_track = cfg.msckf_min_track
        s = flt.state.add_clone()
        self.frames = np.append(self.frames, k)
        lm, z = flt.observations(k)
        ok = usable(z, cfg.min_disparity_px)
        flt.counts.n_skipped[k] = int(np.count_nonzero(~ok))
        lm, z = lm[ok], z[ok]
        ended = ~np.isin(self.tracks.col, lm)  # not seen in frame k: the track ended
        self.tracks.append(lm, k, z)
        finished = np.concatenate([ended, np.zeros(lm.shape[0], bool)])
        if self.frames.shape[0] > self.window:  # tracks through the clone about to be marginalized
            finished |= np.isin(self.tracks.col, self.tracks.col[self.tracks.frame == self.frames[0]])
        if np.any(finished):
            s = self.update(flt, k, s, *self.tracks.take(finished))
        flt.state = s.drop_oldest_clones(self.window)  # no landmarks in the state: nothing else to keep
        self.frames = self.frames[-self.window:]

    def update(self, flt: FrameContext, k: int, s: JointState, col: NDArray, frame: NDArray, z: NDArray) -> JointState:
        """One MSCKF update of ``s`` with the finished tracks' observations (columns, frames, z)."""
        cfg, counts = flt.cfg, flt.counts
        order = np.lexsort((frame, col))
        col, frame, z = col[order], frame[order], z[order]
        starts = np.flatnonzero(np.r_[True, col[1:] != col[:-1]])
        length = np.diff(np.r_[starts, col.shape[0]])
        short = length < self.min_track  # too short to constrain the clones: unused
        counts.n_skipped[k] += int(length[short].sum())
        starts, length = starts[~short], length[~short]
        if not starts.size:
            return s
        N = int(length.max())
        # tracks padded to N observations by repeating their last one (weight 0 in every row)
        idx = starts[:, None] + np.minimum(np.arange(N), length[:, None] - 1)  # (F, N)
        mask = np.arange(N) < length[:, None]
        pos = np.searchsorted(self.frames, frame[idx])  # each observation's clone
        nis, (H, Q1), r, dof = feature_residuals(flt.ds.camera, cfg, s, pos, z[idx], mask)
        accept = nis <= chi2_quantile(cfg.gate_probability, dof)
        n_used = int(length[accept].sum())
        counts.n_updates[k], counts.n_rejected[k] = n_used, int(length[~accept].sum())
        if not n_used:
            return s
        rows = np.repeat(mask[accept], 3, axis=1).ravel()  # padding rows are zero: left out
        H, Q1 = H[accept], Q1[accept]
        H = features.remove_column_space(Q1, H)  # H_o = Pi H, accepted features only (r is projected already)
        H_o, r_o = features.compress(H.reshape(-1, H.shape[2])[rows], r[accept].ravel()[rows])
        d = r_o.shape[0]
        pred = MeasurementPrediction(np.zeros((1, d)), H_o[None], s.layout.clones.slice, None, None, np.ones(d))
        step = kalman_update(s.P, pred, r_o[None], cfg.covariance_update)
        if step is None:  # numerically impossible: nothing used
            counts.n_updates[k], counts.n_rejected[k] = 0, int(length.sum())
            return s
        counts.record_nis(k, col[starts[accept]], as_four_dof(nis[accept], dof[accept]))
        return correct(s, *step)


def feature_residuals(camera, cfg, s: JointState, pos: NDArray, z: NDArray,
                      mask: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Triangulate F features and project their residuals onto the left null space of H_f.

    Parameters
    ----------
    camera : StereoCamera, cfg : FilterConfig (noise, gate probability, disparity and depth limits)
    s : the state (clone poses and covariance), pos : (F, N) clone of each observation
    z : (F, N, 4) observations, mask : (F, N) the real ones (each row's first n)

    Returns
    -------
    nis : (F,) ``r_o' (H_o P H_o' + I)^-1 r_o`` (inf for a rejected triangulation; equal to the
    NIS of the 3n - 3 null-space rows),
    (H, Q1) : (F, 3N, 6C) the rows against the clone block before the projection and (F, 3N, 3)
    the column space of H_f (the projected rows are ``features.project_out(H_f, H, r, Q1)``),
    r_o : (F, 3N) (``Pi r``: rank 3n - 3; padding rows zero), dof : (F,) 3n - 3
    """
    V = np.asarray(cfg.noise.pixel_variance, float)
    F, N = mask.shape
    n = mask.sum(axis=1)
    T = s.clones[pos]
    m, cost, valid = features.triangulate_track(camera, T, z, mask, np.sqrt(V), cfg.min_disparity_px)
    r, Hx, Hf, depth = features.feature_jacobians(camera, T, m, z, mask, V)
    # the triangulation's own test is the gate on nis below (3n - 3 dof, under the clones' covariance);
    # the cost alone (4n - 3 dof, exact poses) rejects good features of a window with pose uncertainty
    good = valid & np.all((depth > cfg.min_depth_m) | ~mask, axis=1)
    clones = s.layout.clones
    H = features.clone_jacobian(Hx, pos, clones.count)
    Q1 = features.column_space(Hf)
    S = features.projected_covariance(Hx, H, Q1, s.P[clones.slice, clones.slice], pos)  # S = H_o P H_o' + I
    r = r - (Q1 @ (np.swapaxes(Q1, 1, 2) @ r[..., None]))[..., 0]  # r_o = Q2' r = Q2' H_x x + Q2' n, as Pi r
    dof = 3 * n - 3
    nis = np.where(good, mahalanobis(r, S), np.inf)
    return nis, (H, Q1), r, dof


def correct(s: JointState, dx: NDArray, P: NDArray) -> JointState:
    """Left-multiplicative correction of the pose and every clone: ``T <- exp((dx)^) T``."""
    E = se3.exp(dx[:s.layout.clones.stop].reshape(-1, CLONE_DIM))  # the pose's, then each clone's (one batch)
    return JointState(E[0] @ s.world_T_imu, s.ids, s.m_world, P, s.landmark_data, s.pose_data, E[1:] @ s.clones)
