"""The track policy: consecutive gate rejections split a column that changed feature (the
course's tracker re-uses columns), while isolated mismatches leave the landmark alone."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from simgen.generate import generate
from simgen.scenario import load_scenario, override
from visslam.errors import ConfigError
from visslam.filter.config import FilterConfig, load_config
from visslam.filter.noise import from_dataset
from visslam.filter.run import run_filter
from visslam.filter.track_policy import TrackPolicy
from visslam.io.dataset import Observations

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "loop_small.toml"


@pytest.fixture(scope="module")
def noisy():
    return generate(override(load_scenario(SCENARIO), trajectory__n_frames=150), seed=5)


def join_tracks(dataset):
    """Column re-use as the course's tracker does it: a track that starts right after another
    ends takes that one's column (a different physical point under the same column). Returns
    the dataset and the number of joins."""
    o = dataset.observations
    first = np.full(o.n_landmarks, -1)
    last = np.full(o.n_landmarks, -1)
    first[o.landmark[::-1]] = o.frame[::-1]
    last[o.landmark] = o.frame
    label = np.arange(o.n_landmarks)
    taken = np.zeros(o.n_landmarks, bool)
    joins = 0
    for j in np.argsort(last):
        if last[j] < 0 or taken[j]:
            continue
        nxt = np.flatnonzero((first == last[j] + 1) & ~taken & (np.arange(o.n_landmarks) != j))
        if nxt.size:
            label[nxt[0]] = label[j]
            taken[nxt[0]] = taken[j] = True
            joins += 1
    obs = Observations.from_arrays(o.frame, label[o.landmark], o.z_px, o.n_frames, o.n_landmarks)
    return replace(dataset, observations=obs, ground_truth=None), joins


def slam(dataset, noise_of, **options):
    return run_filter(dataset, "slam", FilterConfig(noise=from_dataset(noise_of), **options))


def n_split(result) -> int:
    n = int(result.n_split.sum())
    assert f"{n} landmark(s) ended" in result.info["track_policy"]
    return n


def test_policy_counts_consecutive_rejections():
    p = TrackPolicy("split", 2, 5)
    ids = np.array([0, 1, 2])
    assert not p.after_update(ids, np.array([False, True, False])).any()  # streaks 1, 0, 1
    assert p.after_update(ids, np.array([False, False, True])).tolist() == [True, False, False]
    assert p.after_update(ids, np.array([True, False, False])).tolist() == [False, True, False]
    assert p.n_split == 2
    keep = TrackPolicy("keep", 1, 5)
    assert not keep.after_update(ids, np.zeros(3, bool)).any() and keep.n_split == 0


@pytest.mark.slow
def test_keep_and_split_agree_when_the_gate_rejects_nothing(noisy):
    kw = dict(gate_probability=1.0)  # no gate: nothing rejected, nothing split
    a, b = slam(noisy, noisy, track_policy="keep", **kw), slam(noisy, noisy, track_policy="split", **kw)
    assert n_split(b) == 0
    np.testing.assert_array_equal(a.world_T_imu, b.world_T_imu)
    np.testing.assert_array_equal(a.m_world, b.m_world)


@pytest.mark.slow
def test_split_recovers_columns_that_change_feature(noisy):
    joined, joins = join_tracks(noisy)
    assert joins > 40
    keep = slam(joined, noisy, track_policy="keep")
    split = slam(joined, noisy, track_policy="split", split_after=2)
    clean = slam(noisy, noisy, track_policy="split", split_after=2)
    # keep loses the tails of the joined columns to the gate (measured: 70 % of the clean file's
    # updates); split starts new landmarks there and uses nearly all of them (97 %)
    assert n_split(split) > 0.5 * joins
    assert keep.n_updates.sum() < 0.8 * clean.n_updates.sum()
    assert split.n_updates.sum() > 0.9 * clean.n_updates.sum()
    # companion: on the unjoined data (isolated mismatches only) two rejections in a row are rare
    assert n_split(clean) < 0.1 * n_split(split)


@pytest.mark.slow
def test_split_state_holds_one_landmark_per_active_column(noisy):
    from visslam.filter.run import initial_pose
    from visslam.filter.slam import SlamFilter, last_observed_frame

    joined, _ = join_tracks(noisy)
    flt = SlamFilter(joined, FilterConfig(noise=from_dataset(noisy), split_after=1), initial_pose(noisy))
    last = last_observed_frame(joined)
    for k in range(joined.n_frames):
        flt.step(k)
        cols = flt._column[flt.state.ids]
        assert np.unique(cols).size == cols.size  # an ended landmark left the state
        assert np.all(last[cols] >= k)  # and ended tracks are marginalized
        P = flt.state.P
        assert np.array_equal(P, P.T) and np.linalg.eigvalsh(P).min() > 0
    assert flt.track_policy.n_split > 0


@pytest.mark.slow
def test_map_holds_the_landmark_with_most_updates(noisy):
    joined, _ = join_tracks(noisy)
    r = slam(joined, noisy, track_policy="split", split_after=1)
    assert n_split(r) > 0
    seen = r.landmark_initialized
    assert np.all(np.isfinite(r.m_world[seen])) and np.all(r.landmark_init_frame[seen] >= 0)
    o = joined.observations
    first = np.full(o.n_landmarks, 10**9)
    np.minimum.at(first, o.landmark, o.frame)
    assert np.all(r.landmark_init_frame[seen] >= first[seen])
    # each column's map entry is its landmark with the most accepted updates
    from visslam.filter.run import initial_pose
    from visslam.filter.slam import SlamFilter

    flt = SlamFilter(joined, FilterConfig(noise=from_dataset(noisy), split_after=1), initial_pose(noisy))
    for k in range(joined.n_frames):
        flt.step(k)
    flt.finish()
    ids = np.arange(flt._next_id)
    most = np.full(o.n_landmarks, -1)
    np.maximum.at(most, flt._column[ids][flt._started[ids]], flt._n_accepted[ids][flt._started[ids]])
    assert np.array_equal(flt._mapped_updates[seen], most[seen])
    assert np.any(np.bincount(flt._column[ids][flt._started[ids]], minlength=o.n_landmarks) > 1)  # splits happened


def test_track_policy_options_and_bad_values(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('[filter]\ntrack_policy = "keep"\nsplit_after = 3\n')
    c = load_config(cfg, FilterConfig())
    assert (c.track_policy, c.split_after) == ("keep", 3)
    for bad in ('track_policy = "drop"', "split_after = 0", "split_after = 1.5", "split_after = true"):
        cfg.write_text(f"[filter]\n{bad}\n")
        with pytest.raises(ConfigError, match=str(cfg)):
            load_config(cfg, FilterConfig())
