"""Turn per-frame visibility into feature tracks the way a real front end would.

A track (one landmark column of the course file) is one contiguous run of frames. It
ends when the landmark leaves view, after ``max_length_frames``, by random drop-out (with
a per-track probability when ``dropout_variation > 0``), or when the per-frame cap pushes
it out; a later re-detection of the same physical landmark
starts a new column. Columns are numbered in order of their first frame.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from simgen.scenario import TracksConfig

_MAX_DROPOUT = 0.999  # a per-track draw above this is clipped (a Gamma draw can exceed 1)


def form_tracks(
    frame: NDArray[np.int64],
    landmark: NDArray[np.int64],
    n_frames: int,
    n_landmarks: int,
    cfg: TracksConfig,
    rng: np.random.Generator,
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Select observations and give each its column (all frames at once).

    Parameters
    ----------
    frame, landmark : (P,) visible pairs sorted by frame then landmark
    n_frames, n_landmarks : N and the number of physical landmarks L
    cfg : track limits
    rng : the tracks random stream

    Returns
    -------
    keep : (Q,) indices into the visible pairs that become observations (increasing)
    column : (Q,) column of each kept observation; columns start in frame order
    """
    return TrackFormer(n_landmarks, cfg, rng).feed(frame, landmark, 0, n_frames)


class TrackFormer:
    """Track formation fed block of frames by block, in frame order (see :func:`form_tracks`).

    The state is one entry per physical landmark plus the running tracks, so memory does
    not grow with the frames fed; feeding ``[0, a)`` then ``[a, N)`` gives exactly what one
    call over ``[0, N)`` gives (the tracks stream is drawn frame by frame either way).
    """

    def __init__(self, n_landmarks: int, cfg: TracksConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.rng = rng
        self.col_of = np.full(n_landmarks, -1, dtype=np.int64)  # running column of each landmark, -1 = none
        self.length = np.zeros(n_landmarks, dtype=np.int64)
        self.p_drop = np.full(n_landmarks, cfg.dropout_probability)  # of each landmark's running track
        self.active = np.zeros(0, dtype=np.int64)  # landmarks with a running track after the last frame
        self.next_col = 0
        self.next_frame = 0

    def feed(
        self, frame: NDArray[np.int64], landmark: NDArray[np.int64], k0: int, k1: int
    ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """Frames ``k0 <= k < k1`` (``k0`` must follow the last frame fed) with their visible
        pairs ``frame``, ``landmark`` (P,) sorted by frame then landmark.

        Returns ``keep`` (Q,) increasing indices into these pairs and their ``column`` (Q,)."""
        if k0 != self.next_frame:
            raise ValueError(f"frames must be fed in order: expected frame {self.next_frame}, got {k0}")
        cfg, rng = self.cfg, self.rng
        col_of, length, p_drop = self.col_of, self.length, self.p_drop
        start = np.searchsorted(frame, np.arange(k0, k1 + 1))
        keep_parts, col_parts = [], []
        for k in range(k1 - k0):
            idx = np.arange(start[k], start[k + 1])
            lms = landmark[idx]
            running = col_of[lms] >= 0
            cont = running.copy()
            if cfg.max_length_frames > 0:
                cont &= length[lms] < cfg.max_length_frames
            if cfg.dropout_probability > 0:
                cont &= rng.random(lms.shape[0]) >= p_drop[lms]
            cont_i = np.flatnonzero(cont)
            new_i = np.flatnonzero(~running)  # a track that just ended cannot restart in this frame
            if cfg.max_per_frame > 0:
                if cont_i.size > cfg.max_per_frame:
                    cont_i = np.sort(rng.choice(cont_i, cfg.max_per_frame, replace=False))
                free = cfg.max_per_frame - cont_i.size
                if new_i.size > free:
                    new_i = np.sort(rng.choice(new_i, free, replace=False))
            new_cols = np.arange(self.next_col, self.next_col + new_i.size)
            self.next_col += new_i.size
            cont_l, new_l = lms[cont_i], lms[new_i]
            cont_cols = col_of[cont_l]
            col_of[self.active] = -1  # every other running track ends here
            col_of[cont_l] = cont_cols
            col_of[new_l] = new_cols
            keep_parts.append(idx[np.concatenate([cont_i, new_i])])
            col_parts.append(np.concatenate([cont_cols, new_cols]))
            length[cont_l] += 1
            length[new_l] = 1
            if cfg.dropout_variation > 0 and cfg.dropout_probability > 0 and new_l.size:
                shape = 1.0 / cfg.dropout_variation**2  # Gamma(k, p/k): mean p, CV 1/sqrt(k)
                p_new = rng.gamma(shape, cfg.dropout_probability / shape, new_l.size)
                p_drop[new_l] = np.minimum(p_new, _MAX_DROPOUT)
            self.active = np.concatenate([cont_l, new_l])
        self.next_frame = k1
        keep = np.concatenate(keep_parts) if keep_parts else np.zeros(0, np.int64)
        column = np.concatenate(col_parts) if col_parts else np.zeros(0, np.int64)
        order = np.argsort(keep, kind="stable")
        return keep[order], column[order]


def drop_short_tracks(column: NDArray[np.int64], min_length: int) -> tuple[NDArray[np.bool_], NDArray[np.int64]]:
    """Leave out the tracks with fewer than ``min_length`` observations.

    Parameters
    ----------
    column : (Q,) column of each observation (columns numbered in order of their first frame)
    min_length : observations a track needs to be kept

    Returns
    -------
    keep : (Q,) bool, the observations of the kept tracks
    column : (K,) their columns renumbered 0.. in the same order
    """
    length = np.bincount(column) if column.size else np.zeros(0, np.int64)
    kept = length >= min_length
    new_id = np.cumsum(kept) - 1
    keep = kept[column]
    return keep, new_id[column[keep]]
