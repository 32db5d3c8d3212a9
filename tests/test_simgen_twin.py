"""``simgen twin``: the twin of a file reproduces its statistics (``visslam info`` / ``features``
numbers within 20 %), its calibration as stored and the doctor's verdicts; trajectory kind
``poses``; the scenario writer round-trips. A deliberately wrong twin is caught by the same check."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from simgen.cli import main as simgen_main
from simgen.generate import generate, stored_extrinsic
from simgen.scenario import SECTIONS, load_scenario, override, parse_scenario
from simgen.scenario_text import scenario_text
from simgen.twin import build_twin, pose_rows
from simgen.errors import ScenarioError
from visslam.eval.external_truth import PoseTruth
from visslam.frontend.stats import feature_stats
from visslam.io.npz import load_dataset, save_dataset
from visslam.io.summary import summarize

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
TOLERANCE = 0.2  # the "within 20 %"


def statistics(ds) -> dict[str, float]:
    """The numbers of ``visslam info`` and ``visslam features`` the twin must reproduce."""
    s, f = summarize(ds), feature_stats(ds.observations)
    return {"frames": s.n_frames, "duration_s": s.duration_s, "dt_min_s": s.dt_s[0], "dt_median_s": s.dt_s[1],
            "dt_max_s": s.dt_s[2], "observations": s.n_observations, "columns": f.n_columns,
            "obs_per_frame_mean": f.per_frame_mean, "obs_per_frame_max": f.per_frame_max,
            "track_length_mean": f.length_mean, "track_length_median": f.length_median,
            "track_length_max": f.length_max, "disparity_median_px": f.disparity_median_px,
            "row_diff_median_px": f.row_diff_median_px, "mean_speed_mps": s.mean_speed_mps}


def off_by_more(real: dict, twin: dict, tol: float = TOLERANCE) -> dict[str, tuple[float, float]]:
    """The statistics whose relative difference exceeds ``tol``."""
    return {k: (real[k], twin[k]) for k in real if abs(twin[k] - real[k]) > tol * abs(real[k])}


def imu_truth(ds) -> PoseTruth:
    n = ds.n_frames
    return PoseTruth(np.arange(n), np.asarray(ds.ground_truth.world_T_imu), "imu", "by frame", n, n)


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A small format A file with 0027's lever-arm quirk and front-end-like tracks, written and read back."""
    sc = override(load_scenario(SCENARIOS / "loop_small.toml"), trajectory__n_frames=160,
                  trajectory__timestamp_jitter_s=0.002, camera__imu_t_cam_m=[1.2, -0.35, 0.7],
                  camera__invert_stored_translation=True, tracks__dropout_variation=0.3,
                  imu__noise_sigma_v=[0.3, 0.3, 0.3], imu__noise_sigma_w=[0.03, 0.03, 0.03])
    path = tmp_path_factory.mktemp("twin") / "small.npz"
    save_dataset(generate(sc, seed=4, format="A"), path, format="A")
    return load_dataset(path)


@pytest.fixture(scope="module")
def small_twin(small):
    return build_twin(small, imu_truth(small), seed=0, iterations=4)


@pytest.mark.slow
def test_twin_of_a_generated_file_reproduces_its_statistics(small, small_twin):
    twin = generate(small_twin.scenario, format=small_twin.scenario.output.format)
    assert off_by_more(statistics(small), statistics(twin)) == {}
    np.testing.assert_allclose(twin.timestamps_s, small.timestamps_s, rtol=0, atol=1e-8)  # the dt pattern, stamp by stamp
    np.testing.assert_allclose(twin.ground_truth.world_T_imu[:, :3, 3],
                               (np.linalg.inv(small.ground_truth.world_T_imu[0]) @ small.ground_truth.world_T_imu)[:, :3, 3],
                               atol=1e-4)


@pytest.mark.slow
def test_twin_stores_the_extrinsic_as_the_file_does(small, small_twin):
    cam = small_twin.scenario.camera
    assert cam.invert_stored_translation and not cam.mirror_stored_extrinsic
    twin = generate(small_twin.scenario)
    assert twin.format == small.format == "A"
    np.testing.assert_allclose(twin.camera.imu_T_cam, small.camera.imu_T_cam, atol=1e-6)
    np.testing.assert_allclose(twin.ground_truth.imu_T_cam, small.ground_truth.imu_T_cam, atol=1e-6)
    np.testing.assert_allclose(twin.camera.K, small.camera.K, atol=1e-5)


@pytest.mark.slow
def test_twin_measures_the_imu_noise_against_the_truth(small_twin):
    imu = small_twin.scenario.imu
    np.testing.assert_allclose(imu.noise_sigma_v, 0.3, rtol=0.15)  # 160 samples: ~6 % standard error
    np.testing.assert_allclose(imu.noise_sigma_w, 0.03, rtol=0.15)


@pytest.mark.slow
def test_a_wrong_twin_is_caught(small, small_twin):
    """Companion: the same check flags a twin whose tracks drop out three times as often."""
    tr = small_twin.scenario.tracks
    wrong = replace(small_twin.scenario, tracks=replace(tr, dropout_probability=3 * tr.dropout_probability))
    bad = off_by_more(statistics(small), statistics(generate(wrong)))
    assert "track_length_mean" in bad and "columns" in bad


@pytest.mark.slow
def test_twin_without_truth_drives_the_dead_reckoning(small):
    tw = build_twin(small, None, seed=0, iterations=2)
    assert tw.poses_source == "dead reckoning"
    assert "doctor" in tw.notes[2]
    gen = generate(tw.scenario)
    assert gen.n_frames == small.n_frames and len(gen.observations) > 0


# ------------------------------------------------------------------ kind "poses"


def _poses_scenario(rows, n_frames, extra=""):
    table = ",\n".join("[" + ", ".join(repr(float(x)) for x in r) + "]" for r in rows)
    return parse_scenario(f"""[trajectory]
kind = "poses"
n_frames = {n_frames}
rate_hz = 10.0
start_time_s = 100.0
poses = [{table}]
{extra}
[landmarks]
corridor_density_per_m = 0.5
""", "<test>")


def test_kind_poses_drives_the_table_exactly_at_its_rows():
    from simgen.trajectory import pose_matrices, poses, timestamps

    t = np.array([0.0, 0.11, 0.19, 0.32, 0.4])
    ang = np.array([[0.01, -0.02, 0.1 * k] for k in range(5)])
    xyz = np.array([[2.0 * k, 0.1 * k * k, 0.05 * k] for k in range(5)])
    rows = np.column_stack([t, xyz, ang])
    sc = _poses_scenario(rows, 5)
    rng = np.random.default_rng(0)
    ts = timestamps(sc.trajectory, rng)
    np.testing.assert_array_equal(ts, 100.0 + t)
    T = poses(sc.trajectory, ts, rng)
    np.testing.assert_allclose(T, pose_matrices(xyz, ang[:, 2], ang[:, 1], ang[:, 0]), atol=1e-12)
    start, back = pose_rows(ts, T)  # and back to rows
    assert start == 100.0
    np.testing.assert_allclose(np.array(back), rows, atol=1e-5)
    # frames at rate_hz between rows: a smooth spline through them
    T4 = poses(sc.trajectory, timestamps(replace(sc.trajectory, n_frames=4), rng), rng)
    assert np.all(np.diff(T4[:, 0, 3]) > 0)


@pytest.mark.parametrize("rows, n, field", [
    ([[0, 0, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0, 0]], 2, "trajectory.poses"),  # times not increasing
    ([[0, 0, 0, 0, 0, 0, 0], [0.5, 1, 0, 0, 0, 0, 0]], 9, "trajectory.n_frames"),  # 0.8 s of frames, 0.5 s of poses
])
def test_kind_poses_refuses_a_bad_table(rows, n, field):
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
        _poses_scenario(rows, n)


def test_scenario_text_round_trips_every_preset():
    for path in sorted(SCENARIOS.glob("*.toml")):
        sc = load_scenario(path)
        again = parse_scenario(scenario_text({name: getattr(sc, name) for name in SECTIONS}, sc.seed),
                               "<again>", base_dir=sc.base_dir)
        for name in SECTIONS:
            assert getattr(again, name) == getattr(sc, name), (path.name, name)


# ------------------------------------------------------------------ command line


@pytest.mark.slow
def test_cli_twin_writes_a_scenario_that_generates(small, tmp_path, capsys):
    src = tmp_path / "f.npz"
    save_dataset(small, src, format="A")
    out = tmp_path / "twin.toml"
    assert simgen_main(["twin", str(src), "-o", str(out), "--iterations", "1"]) == 0
    assert "wrote" in capsys.readouterr().out
    assert load_scenario(out).trajectory.kind == "poses"


@pytest.mark.slow
@pytest.mark.parametrize("extra, message", [
    (["--truth-frame", "cam"], "--truth-frame cam: needs --truth"),
    (["--truth", "missing.tum"], "missing.tum"),
])
def test_cli_twin_bad_input_is_one_line(small, tmp_path, capsys, extra, message):
    src = tmp_path / "f.npz"
    save_dataset(small, src, format="A")
    out = tmp_path / "twin.toml"
    assert simgen_main(["twin", str(src), "-o", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not out.exists()


def test_cli_twin_missing_file(tmp_path, capsys):
    assert simgen_main(["twin", str(tmp_path / "nope.npz"), "-o", str(tmp_path / "t.toml")]) == 2
    assert "nope.npz" in capsys.readouterr().err


# ------------------------------------------------------------------ the real 0027.npz


@pytest.mark.slow
def test_twin_of_0027_reproduces_its_statistics_and_quirks(real_data_dir, real_doctor_report):
    from visslam.diagnostics.doctor import examine
    from visslam.eval.external_truth import pair_truth
    from visslam.io.trajectory_files import read_pose_file

    real = load_dataset(real_data_dir / "0027.npz")
    truth = pair_truth(read_pose_file(real_data_dir / "0027_gt_cam0.tum"), real.timestamps_s, body="cam")
    report = real_doctor_report("0027.npz")  # examine(real), shared with test_doctor_checks
    tw = build_twin(real, truth, seed=0, report=report)
    twin = generate(tw.scenario, format=tw.scenario.output.format)
    assert off_by_more(statistics(real), statistics(twin)) == {}
    np.testing.assert_allclose(twin.camera.imu_T_cam, real.camera.imu_T_cam, atol=1e-6)
    twin_report = examine(twin)
    for check in ("rotation", "translation", "scale", "velocity_frame"):
        assert getattr(twin_report, check).verdict == getattr(report, check).verdict, check
