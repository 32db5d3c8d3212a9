"""Track bookkeeping: one contiguous run per column, columns sorted by first frame, -1 elsewhere;
and the statistics of features arrays."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from frontend_synth import stereo_sequence
from visslam.frontend.pipeline import track_sequence
from visslam.frontend.stats import feature_stats
from visslam.frontend.params import FrontendParams
from visslam.frontend.tracks import (TrackState, advance, check_columns, drop_short, frame_observations,
                                     to_observations)
from visslam.io.dataset import Observations


def column_runs(dense: np.ndarray) -> tuple[np.ndarray, bool]:
    """First frame of each column of a dense (4, M, N) array, and whether each is one run."""
    observed = np.all(dense != -1.0, axis=0)  # (M, N)
    first = np.argmax(observed, axis=1)
    last = observed.shape[1] - 1 - np.argmax(observed[:, ::-1], axis=1)
    contiguous = bool(np.all(observed.sum(axis=1) == last - first + 1))
    return first, contiguous


@given(st.lists(st.lists(st.booleans(), min_size=0, max_size=12), min_size=1, max_size=8),
       st.lists(st.integers(0, 5), min_size=8, max_size=8))
def test_bookkeeping_gives_contiguous_sorted_columns(keeps, new_counts):
    """Any pattern of tracks kept and lost and new ones started yields the course's column layout."""
    state = TrackState.empty()
    frames = []
    for k, keep_bits in enumerate(keeps):
        T = len(state)
        keep = np.array((keep_bits + [True] * T)[:T], bool) if T else np.zeros(0, bool)
        pos = np.full((T, 2), 10.0 + k, np.float32)
        q = new_counts[k]
        new = np.full((q, 2), 100.0 + k, np.float32)
        state = advance(state, keep, pos, pos - [3, 0], new, new - [3, 0])
        frames.append(frame_observations(k, state))
    obs = to_observations(frames, len(keeps), state.next_column)
    check_columns(obs)  # raises on a violation
    dense = obs.to_dense()
    first, contiguous = column_runs(dense)
    assert contiguous and np.all(np.diff(first) >= 0)
    observed = np.all(dense != -1.0, axis=0)
    assert np.all((dense == -1.0) == ~observed[None])  # -1 in all four rows or in none
    assert observed.any(axis=1).all()  # no empty column


@pytest.mark.parametrize("case", ["gap", "unsorted"])
def test_check_columns_catches_violations(case):
    if case == "gap":  # column 0 at frames 0 and 2
        obs = Observations.from_arrays([0, 2], [0, 0], np.ones((2, 4)), 3, 1)
    else:  # column 0 starts after column 1
        obs = Observations.from_arrays([1, 0], [0, 1], np.ones((2, 4)), 2, 2)
    with pytest.raises(ValueError):
        check_columns(obs)


def test_pipeline_columns_follow_the_course_layout():
    pairs = stereo_sequence((240, 320), seed=21, disparity_px=5.0, step_px=(7.0, 1.0), n_frames=8)
    obs = track_sequence(pairs, len(pairs)).observations
    dense = obs.to_dense()
    first, contiguous = column_runs(dense)
    assert contiguous and np.all(np.diff(first) >= 0)
    assert first.max() > 0  # tracks started after the first frame too
    assert np.all((dense == -1.0).all(axis=0) | (dense != -1.0).all(axis=0))


def test_short_tracks_are_left_out_and_the_rest_renumbered_in_order():
    # columns: 0 frames 0-3, 1 frame 1, 2 frames 1-3, 3 frames 2-3
    runs = [(0, 1, 2, 3), (1,), (1, 2, 3), (2, 3)]
    frame = [k for r in runs for k in r]
    column = [j for j, r in enumerate(runs) for _ in r]
    z = np.array([[100.0 + j, 10.0 * k, 90.0 + j, 10.0 * k] for j, k in zip(column, frame)])
    obs = Observations.from_arrays(frame, column, z, 4, 4)
    out = drop_short(obs, 3)
    check_columns(out)
    assert out.n_landmarks == 2 and out.track_lengths().tolist() == [4, 3]
    assert sorted(set(out.z_px[:, 0].tolist())) == [100.0, 102.0]  # columns 0 and 2, in that order
    assert drop_short(obs, 1).n_landmarks == 4


@pytest.mark.slow
def test_pipeline_output_has_no_track_shorter_than_the_minimum():
    pairs = stereo_sequence((240, 320), seed=22, disparity_px=5.0, step_px=(7.0, 1.0), n_frames=8)
    res = track_sequence(pairs, len(pairs))
    assert res.observations.track_lengths().min() >= FrontendParams().min_track_length
    assert res.n_short > 0  # the tracks started in the last frames are short
    every = track_sequence(pairs, len(pairs), replace(FrontendParams(), min_track_length=1))
    assert every.observations.n_landmarks == res.observations.n_landmarks + res.n_short


def test_feature_stats_of_a_dense_array():
    F = np.full((4, 3, 4), -1.0)
    # column 0: frames 0-2, column 1: frames 1-3, column 2: frame 3
    for j, frames in enumerate([(0, 1, 2), (1, 2, 3), (3,)]):
        for k in frames:
            F[:, j, k] = [100.0 + k, 50.0, 100.0 + k - (j + 1) * 2.0, 50.0 + 0.25 * j]
    s = feature_stats(F)
    assert s.per_frame.tolist() == [1, 2, 2, 2]
    assert s.track_length.tolist() == [3, 3, 1]
    assert sorted(s.disparity_px.tolist()) == [2.0] * 3 + [4.0] * 3 + [6.0]
    assert s.row_diff_max_px == 0.5 and s.row_diff_median_px == 0.25
    assert s.summary()["length_median"] == 3 and s.nonpositive_disparity_fraction == 0.0
    assert s.first_frame.tolist() == [0, 1, 3]
    assert s.first_z_px[1].tolist() == [101.0, 50.0, 97.0, 50.25]  # column 1 at frame 1
    assert feature_stats(Observations.from_dense(F)).summary() == s.summary()


@pytest.mark.slow
def test_feature_stats_of_the_real_file(real_data_dir):
    """On 03.npz the statistics are those FORMAT.md measured."""
    from visslam.io.npz import load_dataset

    s = feature_stats(load_dataset(real_data_dir / "03.npz").observations)
    assert s.n_frames == 1010 and s.n_columns == 5105
    assert s.length_median == 8 and s.length_max == 129
    assert round(s.disparity_median_px, 2) == 6.65
    assert s.per_frame_min == 17 and s.per_frame_max == 129
    assert s.row_diff_max_px <= 1.0 and round(s.row_diff_median_px, 2) == 0.21
    assert round(100 * s.nonpositive_disparity_fraction, 1) == 0.9


def test_feature_stats_refuses_a_wrong_shape():
    with pytest.raises(ValueError, match="shape"):
        feature_stats(np.zeros((3, 2, 2)))
