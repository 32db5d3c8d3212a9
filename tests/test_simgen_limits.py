"""Generation is block-wise and bounded: maxima refused at parse time, budgets early, and
the block structure that keeps the cost linear in N gives exactly the whole-run result."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from simgen import generate as gen
from simgen import limits
from simgen.cli import main
from simgen.errors import ScenarioError
from simgen.scenario import load_scenario, override, parse_scenario
from simgen.tracks import TrackFormer, form_tracks
from simgen.visibility import frame_blocks
from simgen.world import build_world

ROOT = Path(__file__).resolve().parents[1]

BEYOND = [
    ("[trajectory]\nn_frames = 300001\n[output]\nlayout = 'sparse'\n", "trajectory.n_frames", "[2, 300000]"),
    ("[trajectory]\nn_frames = 20001\n", "trajectory.n_frames", 'layout = "sparse"'),
    ("[landmarks]\ncorridor_density_per_m = 301\n", "landmarks.corridor_density_per_m", "[0, 300]"),
    ("[landmarks]\nfar_density_per_m = 31\n", "landmarks.far_density_per_m", "[0, 30]"),
    ("[landmarks]\nsurface_density_per_m2 = 1.1\n", "landmarks.surface_density_per_m2", "[0, 1]"),
    ("[tracks]\nmax_per_frame = 100001\n", "tracks.max_per_frame", "[0, 100000]"),
    # each density within its maximum, but too many landmarks along the whole path
    ("[trajectory]\nkind = 'drive'\nn_frames = 300000\n[landmarks]\ncorridor_density_per_m = 100\n"
     "[output]\nlayout = 'sparse'\n", "landmarks.corridor_density_per_m", "fit in memory"),
    ("[trajectory]\nkind = 'drive'\nn_frames = 200000\n[landmarks]\nurban_canyon = true\n"
     "surface_density_per_m2 = 1\n[output]\nlayout = 'sparse'\n", "landmarks.surface_density_per_m2",
     "fit in memory"),
]


@pytest.mark.parametrize("text, key, needle", BEYOND)
def test_beyond_a_maximum_is_one_line_naming_the_key_at_parse_time(text, key, needle):
    with pytest.raises(ScenarioError) as e:
        parse_scenario(text, "x.toml")
    msg = str(e.value)
    assert f"x.toml: field '{key}'" in msg and needle in msg and "\n" not in msg


def test_the_cli_refuses_it_with_exit_2_and_one_line(tmp_path, capsys):
    (tmp_path / "big.toml").write_text(BEYOND[1][0])
    assert main(["generate", str(tmp_path / "big.toml"), "-o", str(tmp_path / "o.npz")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "trajectory.n_frames" in err and "Traceback" not in err
    assert not (tmp_path / "o.npz").exists()


def test_the_dense_limit_is_a_file_limit_the_in_memory_plugin_does_not_apply(tmp_path):
    """visslam montecarlo's generator keeps datasets in memory: more than 20000 frames in the
    dense layout is refused for a file, not for the plugin (which still checks everything else)."""
    from simgen import plugin

    f = tmp_path / "long.toml"
    f.write_text("[trajectory]\nn_frames = 20001\n")
    with pytest.raises(ScenarioError, match="layout"):
        load_scenario(f)
    plugin.validate(str(f))  # accepted
    f.write_text("[trajectory]\nn_frames = 300001\n")
    with pytest.raises(ScenarioError, match="trajectory.n_frames"):
        plugin.validate(str(f))


def test_at_the_maxima_scenarios_parse():
    parse_scenario("[trajectory]\nn_frames = 300000\n[output]\nlayout = 'sparse'\n", "x.toml")
    parse_scenario("[trajectory]\nn_frames = 20000\n", "x.toml")
    parse_scenario("[landmarks]\ncorridor_density_per_m = 300\nfar_density_per_m = 30\n", "x.toml")


@pytest.mark.parametrize("budget, key", [("MAX_CANDIDATES", "landmarks.corridor_density_per_m"),
                                         ("MAX_OBSERVATIONS", "tracks.max_per_frame")])
def test_runtime_budgets_stop_generation_with_one_line(monkeypatch, budget, key):
    s = override(load_scenario(ROOT / "scenarios/loop_small.toml"), trajectory__n_frames=60)
    monkeypatch.setattr(limits, budget, 100)
    with pytest.raises(ScenarioError) as e:
        gen.generate(s)
    assert f"field '{key}'" in str(e.value) and "\n" not in str(e.value)


@given(
    counts=st.lists(st.integers(0, 50), min_size=1, max_size=60),
    max_frames=st.integers(1, 10),
    budget=st.integers(1, 120),
)
def test_frame_blocks_cover_every_frame_once_within_both_budgets(counts, max_frames, budget):
    c = np.array(counts, dtype=np.int64)
    blocks = frame_blocks(c, max_frames, budget)
    assert blocks[0][0] == 0 and blocks[-1][1] == len(c)
    assert all(a[1] == b[0] for a, b in zip(blocks, blocks[1:]))
    for k0, k1 in blocks:
        assert 1 <= k1 - k0 <= max_frames
        assert k1 - k0 == 1 or c[k0:k1].sum() <= budget


def world_of(scenario):
    rng = gen.streams(scenario.seed)
    _, T = gen.ground_truth_motion(scenario, rng["trajectory"])
    return T, build_world(scenario, T, rng["map"])


@pytest.mark.slow
@pytest.mark.parametrize("name", ["urban_canyon", "kitti03_like"])
def test_blockwise_generation_equals_one_block(name):
    # occlusion (urban_canyon), far scenery and the per-frame cap (kitti03_like)
    s = override(load_scenario(ROOT / f"scenarios/{name}.toml"), trajectory__n_frames=150)
    T, world = world_of(s)
    cam = gen.stereo_camera(s.camera)
    runs = [gen.observed_pairs(s, cam, T, world, gen.streams(s.seed)["tracks"], max_candidates=b)
            for b in (10**12, 3000, 1)]
    assert len(runs[0][0]) > 1000
    for other in runs[1:]:
        for a, b in zip(runs[0], other):
            assert np.array_equal(a, b)


def test_track_former_fed_in_pieces_equals_one_call():
    cfg = load_scenario(ROOT / "scenarios/kitti03_like.toml").tracks
    rng = np.random.default_rng(4)
    frame = np.repeat(np.arange(300), 50)
    landmark = np.concatenate([np.sort(rng.choice(400, 50, replace=False)) for _ in range(300)])
    whole = form_tracks(frame, landmark, 300, 400, cfg, np.random.default_rng(1))
    former = TrackFormer(400, cfg, np.random.default_rng(1))
    keep, col = [], []
    for k0, k1 in [(0, 7), (7, 8), (8, 8), (8, 150), (150, 300)]:
        s, e = np.searchsorted(frame, [k0, k1])
        kp, c = former.feed(frame[s:e], landmark[s:e], k0, k1)
        keep.append(kp + s)
        col.append(c)
    assert np.array_equal(np.concatenate(keep), whole[0]) and np.array_equal(np.concatenate(col), whole[1])
    with pytest.raises(ValueError, match="in order"):
        former.feed(frame[:0], landmark[:0], 10, 20)


def test_the_world_of_a_long_loop_stops_growing_with_the_frames():
    s = load_scenario(ROOT / "scenarios/loop_small.toml")
    lap_frames = 213 / 6.0 * 10.0  # ~213 m a lap at 6 m/s, 10 Hz
    sizes = []
    for laps in (2, 6, 12):
        _, w = world_of(override(s, trajectory__n_frames=int(laps * lap_frames)))
        sizes.append(w.m_world.shape[0])
    assert sizes[0] < sizes[1] == sizes[2]  # grows up to world_laps = 4, then stays
    _, one = world_of(override(s, trajectory__n_frames=int(6 * lap_frames), landmarks__world_laps=1))
    assert one.m_world.shape[0] < sizes[0]


def test_bench_prints_medians_peak_memory_and_load(capsys):
    assert main(["bench", str(ROOT / "scenarios/loop_small.toml"), "--repeat", "1", "--frames", "40", "--write"]) == 0
    out = capsys.readouterr().out
    assert "40 frames" in out and "median generate" in out and "peak RSS" in out and "load average" in out


def test_canyon_buildings_keep_clear_of_every_path_point():
    # the clearance test looks only at path points near each box: check it against all
    from simgen.world import path_polyline

    s = load_scenario(ROOT / "scenarios/urban_canyon.toml")
    T, world = world_of(s)
    half_gap = s.landmarks.setback_m / 2
    path_xy = path_polyline(T, s.landmarks.extend_m)[:, :2]
    fp = world.footprints  # (B, 4, 2) corners
    assert fp.shape[0] > 20
    centre = fp.mean(axis=1)
    t_axis, n_axis = fp[:, 1] - fp[:, 0], fp[:, 3] - fp[:, 0]
    length, depth = np.linalg.norm(t_axis, axis=1), np.linalg.norm(n_axis, axis=1)
    rel = path_xy[None, :, :] - centre[:, None, :]  # (B, K, 2)
    a = np.abs(np.einsum("bkc,bc->bk", rel, t_axis / length[:, None]))
    b = np.abs(np.einsum("bkc,bc->bk", rel, n_axis / depth[:, None]))
    inside = (a < length[:, None] / 2 + half_gap - 1e-6) & (b < depth[:, None] / 2 + half_gap - 1e-6)
    assert not inside.any()
