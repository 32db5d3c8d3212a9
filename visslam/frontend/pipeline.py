"""The stereo front end, frame by frame: images -> tracks -> course observations.

Per frame ``k`` (left image ``L_k``, right image ``R_k``):

1. the tracks of frame ``k - 1`` are followed into ``L_k`` by Lucas-Kanade, starting where their
   previous image motion would take them, keeping those that come back within
   ``fb_threshold_px`` when tracked from ``L_k`` to ``L_(k-1)``;
2. RANSAC on the fundamental matrix between ``L_(k-1)`` and ``L_k`` drops the ones that do not
   fit one rigid motion (:mod:`visslam.frontend.ransac`);
3. new Shi-Tomasi corners are detected in ``L_k`` away from the surviving tracks, up to the cap;
4. every track (surviving and new) is matched into ``R_k`` afresh (:mod:`visslam.frontend.stereo`),
   a surviving one starting at its previous disparity; a track without a right match ends
   there (a column is one contiguous run), a corner without one is not started.

At the end, tracks observed in fewer than ``min_track_length`` frames are left out (a landmark
seen once or twice constrains almost nothing, and the real course files have none shorter
than 3 frames).

The right point is matched in every frame rather than tracked in time: each stereo observation
is then checked by the same rectification tests, independent of the previous one, and no drift
of the right track can build up; the previous disparity as the starting point makes it as
cheap and as robust as temporal tracking.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from concurrent.futures import Executor, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from visslam.frontend.detect import candidates, select
from visslam.frontend.flow import forward_backward
from visslam.frontend.params import FrontendParams
from visslam.frontend.ransac import epipolar_inliers
from visslam.frontend.stereo import match_right
from visslam.frontend.tracks import (FrameObservations, TrackState, advance, check_columns, drop_short,
                                     frame_observations, to_observations)
from visslam.io.dataset import Observations


@dataclass(frozen=True)
class FrameStats:
    """What happened to the tracks in one frame.

    Attributes
    ----------
    tracks : tracks observed in the frame (continued + new)
    continued : tracks carried over from the previous frame
    lost_flow : lost by the temporal flow or its forward-backward check
    lost_ransac : rejected by RANSAC
    lost_stereo : followed in the left image but without a right match (ended)
    detected : new corners found; ``new`` of them got a right match and started a track
    new : tracks started
    model : RANSAC model used ("fundamental", "homography", "none"; "" on the first frame)
    """

    tracks: int
    continued: int
    lost_flow: int
    lost_ransac: int
    lost_stereo: int
    detected: int
    new: int
    model: str = ""


def _new_tracks(state: TrackState, keep_left: NDArray[np.bool_], left_pts: NDArray[np.float32],
                found: NDArray[np.float32], left: NDArray[np.uint8], right: NDArray[np.uint8],
                params: FrontendParams) -> tuple[TrackState, int, int, int]:
    """Pick new corners (of ``found``) around the kept tracks, match all into the right image,
    and advance the state.

    Returns the new state, and the numbers lost in stereo, detected and started.
    """
    survivors = left_pts[keep_left]
    corners = select(found, survivors, left.shape[:2], params.detect)
    pts = np.concatenate([survivors, corners]).astype(np.float32)
    guess = np.concatenate([state.disparity_px[keep_left], np.zeros(corners.shape[0], np.float32)])
    pts_right, ok = match_right(left, right, pts, guess, params.stereo)
    S = survivors.shape[0]
    keep = keep_left.copy()
    keep[keep_left] = ok[:S]
    right_all = np.zeros_like(left_pts)
    right_all[keep_left] = pts_right[:S]
    new_ok = ok[S:]
    nxt = advance(state, keep, left_pts, right_all, corners[new_ok], pts_right[S:][new_ok])
    return nxt, int(S - ok[:S].sum()), int(corners.shape[0]), int(new_ok.sum())


def first_frame(left: NDArray[np.uint8], right: NDArray[np.uint8], params: FrontendParams
                ) -> tuple[TrackState, FrameStats]:
    """Start tracks in the first frame: detection and the right match.

    Parameters
    ----------
    left, right : (H, W) uint8 rectified images
    params : FrontendParams
    """
    empty = TrackState.empty()
    found = candidates(left, params.detect)
    state, _, detected, new = _new_tracks(empty, np.zeros(0, bool), np.zeros((0, 2), np.float32), found, left,
                                          right, params)
    return state, FrameStats(len(state), 0, 0, 0, 0, detected, new)


def step(state: TrackState, prev_left: NDArray[np.uint8], left: NDArray[np.uint8], right: NDArray[np.uint8],
         params: FrontendParams, executor: Executor | None = None) -> tuple[TrackState, FrameStats]:
    """Follow ``state`` (tracks of the previous frame) into this frame and top it up.

    Parameters
    ----------
    state : tracks after the previous frame
    prev_left : (H, W) uint8 the previous left image
    left, right : (H, W) uint8 this frame's rectified images
    params : FrontendParams
    executor : where to find the corner candidates of ``left`` while the tracks are followed
        (None: in turn); the result is the same either way

    Returns
    -------
    the tracks after this frame, and its FrameStats
    """
    pending = executor.submit(candidates, left, params.detect) if executor is not None else None
    guess = state.predicted if params.predict_motion else None
    moved, ok_flow, _ = forward_backward(prev_left, left, state.left, guess, params.flow, params.fb_threshold_px)
    idx = np.flatnonzero(ok_flow)
    rs = epipolar_inliers(state.left[idx], moved[idx], params.ransac)
    keep = np.zeros(len(state), bool)
    keep[idx[rs.inliers]] = True
    found = pending.result() if pending is not None else candidates(left, params.detect)
    nxt, lost_stereo, detected, new = _new_tracks(state, keep, moved, found, left, right, params)
    continued = int(keep.sum()) - lost_stereo
    return nxt, FrameStats(len(nxt), continued, int(len(state) - ok_flow.sum()), int((~rs.inliers).sum()),
                           lost_stereo, detected, new, rs.model)


@dataclass(frozen=True)
class FrontendResult:
    """Tracks of a whole sequence.

    Attributes
    ----------
    observations : Observations, frames 0..N-1 of the sequence, one column per track of at
        least ``min_track_length`` frames
    n_short : tracks left out for being shorter, and ``n_short_observations`` their observations
    stats : (N,) FrameStats (of all tracks, the short ones too)
    wait_time_s : (N,) seconds spent waiting for each frame's images (all of their reading, unless
        they are read ahead: :func:`visslam.frontend.images.prefetch`)
    step_time_s : (N,) seconds of front-end work per frame (wall clock)
    step_cpu_s : (N,) CPU seconds of the calling thread in that work (what the frame costs on an
        idle machine when the corner thread runs on another core)
    """

    observations: Observations
    stats: list[FrameStats]
    wait_time_s: NDArray[np.float64]
    step_time_s: NDArray[np.float64]
    step_cpu_s: NDArray[np.float64]
    n_short: int = 0
    n_short_observations: int = 0


def track_sequence(pairs: Iterable[tuple[NDArray[np.uint8], NDArray[np.uint8]]], n_frames: int,
                   params: FrontendParams | None = None, progress: Callable[[int], None] | None = None,
                   concurrent: bool = True) -> FrontendResult:
    """Run the front end over ``n_frames`` stereo pairs.

    Parameters
    ----------
    pairs : yields ``(left, right)`` (H, W) uint8 images, frame 0 first (read lazily: its time
        is reported separately from the front end's)
    n_frames : number of pairs to take
    params : FrontendParams (None: defaults)
    progress : called with the number of frames done
    concurrent : find corner candidates in a second thread while the tracks are followed
        (OpenCV releases the GIL; identical results)

    Returns
    -------
    FrontendResult
    """
    params = params or FrontendParams()
    frames: list[FrameObservations] = []
    stats: list[FrameStats] = []
    wait_s = np.zeros(n_frames)
    step_s = np.zeros(n_frames)
    cpu_s = np.zeros(n_frames)
    it = iter(pairs)
    state = TrackState.empty()
    prev_left: NDArray[np.uint8] | None = None
    executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="visslam-detect") if concurrent else None
    try:
        for k in range(n_frames):
            t0 = time.perf_counter()
            try:
                left, right = next(it)
            except StopIteration:
                raise ValueError(f"pairs ended after {k} of {n_frames} frames") from None
            t1 = time.perf_counter()
            c1 = time.thread_time()
            if prev_left is None:
                state, st = first_frame(left, right, params)
            else:
                state, st = step(state, prev_left, left, right, params, executor)
            step_s[k] = time.perf_counter() - t1
            cpu_s[k] = time.thread_time() - c1
            wait_s[k] = t1 - t0
            frames.append(frame_observations(k, state))
            stats.append(st)
            prev_left = left
            if progress is not None:
                progress(k + 1)
    finally:
        if executor is not None:
            executor.shutdown(wait=True)
    every = to_observations(frames, n_frames, state.next_column)
    obs = drop_short(every, params.min_track_length)
    check_columns(obs)
    return FrontendResult(obs, stats, wait_s, step_s, cpu_s, every.n_landmarks - obs.n_landmarks, len(every) - len(obs))
