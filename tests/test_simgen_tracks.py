"""Track formation: drop-out statistics, with and without per-track variation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from simgen.scenario import TracksConfig
from simgen.tracks import form_tracks

N_FRAMES, N_LANDMARKS = 1500, 40


def lengths(cfg: TracksConfig, seed: int = 0) -> np.ndarray:
    """Lengths of the tracks of landmarks visible in every frame, without those cut by the end."""
    frame = np.repeat(np.arange(N_FRAMES), N_LANDMARKS)
    landmark = np.tile(np.arange(N_LANDMARKS), N_FRAMES)
    keep, column = form_tracks(frame, landmark, N_FRAMES, N_LANDMARKS, cfg, np.random.default_rng(seed))
    last = np.full(column.max() + 1, -1)
    np.maximum.at(last, column, frame[keep])
    n = np.bincount(column)
    return n[last < N_FRAMES - 1]


def geometric_p(x: np.ndarray, p: float) -> float:
    """Two-sided p-value of the mean length under Geometric(p) (mean 1/p, var (1-p)/p^2)."""
    z = (x.mean() - 1 / p) / np.sqrt((1 - p) / p**2 / x.size)
    return float(2 * stats.norm.sf(abs(z)))


def test_constant_dropout_gives_geometric_lengths():
    x = lengths(TracksConfig(dropout_probability=0.1))
    assert x.size > 3000
    assert geometric_p(x, 0.1) > 1e-3
    assert np.std(x) / np.mean(x) < 1.05  # geometric: CV = sqrt(1 - p) = 0.95
    # companion: the same check rejects a drop-out probability 10 % off
    assert geometric_p(x, 0.11) < 1e-6 and geometric_p(x, 0.09) < 1e-6


def test_dropout_variation_gives_a_heavier_tail():
    p, cv = 0.1, 0.8
    x = lengths(TracksConfig(dropout_probability=p, dropout_variation=cv))
    # a mixture of geometric lengths is over-dispersed: long tracks become common, and the
    # mean length E[1/p_i] exceeds 1/p (Jensen), which the geometric check notices
    assert np.std(x) / np.mean(x) > 1.3
    assert np.mean(x >= 50) > 10 * (1 - p) ** 49
    assert x.mean() > 1.2 / p and geometric_p(x, p) < 1e-6


def test_drop_short_tracks_keeps_the_long_ones_and_renumbers_in_order():
    from simgen.tracks import drop_short_tracks

    column = np.array([0, 1, 0, 2, 1, 0, 3, 3, 3, 4])  # lengths 3, 2, 1, 3, 1
    keep, new = drop_short_tracks(column, 3)
    assert keep.tolist() == [True, False, True, False, False, True, True, True, True, False]
    assert new.tolist() == [0, 0, 0, 1, 1, 1]  # columns 0 and 3 become 0 and 1, order kept
    keep1, new1 = drop_short_tracks(column, 1)
    assert keep1.all() and new1.tolist() == column.tolist()


@pytest.mark.slow
def test_min_length_frames_leaves_no_shorter_track_in_the_file():
    from simgen.generate import generate
    from simgen.scenario import parse_scenario

    text = (Path(__file__).parents[1] / "scenarios" / "loop_small.toml").read_text()
    cut_text = (text.replace("[tracks]", "[tracks]\nmin_length_frames = 3") if "[tracks]" in text
                else text + "\n[tracks]\nmin_length_frames = 3\n")
    base = generate(parse_scenario(text, "loop_small.toml"))
    cut = generate(parse_scenario(cut_text, "loop_small.toml"))
    L0 = np.bincount(base.observations.landmark)
    L = np.bincount(cut.observations.landmark)
    assert (L0 < 3).any()  # the default keeps short tracks: the option has something to remove
    assert L.min() >= 3 and L.size == (L0 >= 3).sum()
    assert sorted(L.tolist()) == sorted(L0[L0 >= 3].tolist())
