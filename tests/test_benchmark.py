"""``visslam benchmark``: its rows are ``visslam run`` / ``visslam smooth`` runs scored as ``visslam
eval --truth POSES`` scores them, its options and failures follow the project's rules (one line,
exit 2, nothing written), and its top view puts every row where its ATE says."""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import re
from pathlib import Path

import numpy as np
import pytest

from simgen.generate import generate
from simgen.scenario import load_scenario, override
from visslam.cli.main import main
from visslam.core import se3
from visslam.eval import benchmark as B
from visslam.eval.external_truth import evaluate_against_poses, pair_truth
from visslam.filter.result import FilterResult
from visslam.io.npz import load_dataset, save_dataset
from visslam.io.results import load_result, save_tum
from visslam.io.trajectory_files import PoseFile, read_pose_file

ROOT = Path(__file__).resolve().parents[1]
ROWS = ("predict", "inekf-inverse_depth", "ekf-cartesian")
RUN_FLAGS = {"predict": ["--mode", "predict"],
             "inekf-inverse_depth": ["--mode", "slam", "--filter", "inekf", "--landmark-chart", "inverse_depth"],
             "ekf-cartesian": ["--mode", "slam", "--filter", "ekf", "--landmark-chart", "cartesian"]}


@pytest.fixture(scope="module")
def loop(tmp_path_factory) -> dict[str, Path]:
    """loop_small shortened to 150 frames, and its truth as a TUM file (poses of the IMU)."""
    d = tmp_path_factory.mktemp("loop")
    data = save_dataset(generate(override(load_scenario(ROOT / "scenarios" / "loop_small.toml"),
                                          trajectory__n_frames=150), seed=1), d / "loop.npz")
    ds = load_dataset(data)
    tum = save_tum(d / "truth.tum", ds.timestamps_s, ds.ground_truth.world_T_imu)
    return {"data": data, "tum": tum, "dir": d}


@pytest.fixture(scope="module")
def bench(loop, tmp_path_factory) -> dict[str, object]:
    out = tmp_path_factory.mktemp("bench") / "out"
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        code = main(["benchmark", str(loop["data"]), "--truth", str(loop["tum"]), "--rows", ",".join(ROWS),
                     "--no-batch", "-q", "--out", str(out)])
    assert code == 0
    with open(out / "benchmark.csv", newline="") as fh:
        table = {r["name"]: r for r in csv.DictReader(fh)}
    return {"out": out, "stdout": stdout.getvalue(), "csv": table}


def _table_rows(text: str) -> list[str]:
    return re.findall(r"^\| `([\w-]+)` \|", text, flags=re.M)


# --- the command on a generated file -----------------------------------------------------

@pytest.mark.slow
def test_the_table_has_the_rows_asked_for_in_order(bench):
    assert _table_rows(bench["stdout"]) == list(ROWS)
    md = (bench["out"] / "benchmark.md").read_text()
    assert _table_rows(md) == list(ROWS)
    assert "visslam benchmark " in md and "--rows predict,inekf-inverse_depth,ekf-cartesian" in md  # the command line
    assert re.search(r"2 cores|\d+ cores", md) and "load average" in md and "numpy" in md and "date: " in md
    assert sorted(p.name for p in (bench["out"] / "rows").iterdir()) == sorted(f"{r}.tum" for r in ROWS)
    assert (bench["out"] / "topview.png").stat().st_size > 10_000
    assert list(bench["csv"]) == list(ROWS)


def _eval_numbers(text: str) -> dict[str, float]:
    ate = dict(re.findall(r"^  align (\w+)\s+(\S+)\s+\S+$", text, flags=re.M))
    rot = dict(re.findall(r"^  align (\w+)\s+\S+\s+(\S+)$", text, flags=re.M))
    drift = re.search(r"final position error (\S+) m over a \S+ m truth path: (\S+) %", text)
    pose = re.search(r"^pose\s+6\s+1\s+(\S+)\s+\[.*\]\s+\S+\s+(\w+)", text, flags=re.M)
    return {"ate_origin_m": ate["none"], "ate_m": ate["se3"], "rotation_origin_deg": rot["none"],
            "rotation_deg": rot["se3"], "drift_m": drift.group(1), "drift_percent": drift.group(2),
            "nees": pose.group(1), "nees_verdict": pose.group(2)}


def _printed_tolerance(text: str) -> float:
    """Half a unit of the last printed digit."""
    return 0.5 * 10.0 ** -len(text.partition(".")[2]) * (1 + 1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("row", ROWS)
def test_each_row_equals_visslam_run_then_eval(bench, loop, tmp_path, capsys, row):
    """The same trajectory as ``visslam run`` with the row's flags, and the numbers ``visslam eval
    --truth TUM`` prints for it (to its digits) and computes (to 1e-9)."""
    run_dir = tmp_path / "run"
    assert main(["run", str(loop["data"]), *RUN_FLAGS[row], "-q", "--out", str(run_dir)]) == 0
    run_out = capsys.readouterr().out
    assert (bench["out"] / "rows" / f"{row}.tum").read_bytes() == (run_dir / "trajectory.tum").read_bytes()
    assert main(["eval", str(run_dir), "--truth", str(loop["tum"]), "--no-plots"]) == 0
    printed = _eval_numbers(capsys.readouterr().out)
    got = bench["csv"][row]
    for key, value in printed.items():
        if key == "nees_verdict":
            assert got[key] == value
        else:  # to the digits eval prints
            assert abs(float(got[key]) - float(value)) <= _printed_tolerance(value), key
    result = load_result(run_dir / "results.npz")
    ev = evaluate_against_poses(result, pair_truth(read_pose_file(loop["tum"]), result.timestamps_s))
    assert abs(float(got["ate_m"]) - ev.ate_aligned.position_rmse_m) < 1e-9
    assert abs(float(got["ate_origin_m"]) - ev.ate.position_rmse_m) < 1e-9
    assert abs(float(got["rotation_deg"]) - ev.ate_aligned.rotation_rmse_deg) < 1e-9
    nis = re.search(r"mean NIS (\S+)", run_out)
    if row == "predict":
        assert nis is None and got["mean_nis"] == "nan"
    else:
        assert float(got["mean_nis"]) == pytest.approx(float(nis.group(1)), abs=6e-3)
    assert float(got["ms_per_frame"]) > 0 and float(got["wall_s"]) >= float(got["run_s"]) > 0


@pytest.mark.slow
def test_the_rows_differ_where_the_estimators_do(bench):
    """Not one number copied across rows: dead reckoning is worse than SLAM on this file, and the
    Cartesian EKF's pose NEES is higher than the default's (docs/consistency.md)."""
    t = bench["csv"]
    assert float(t["predict"]["ate_origin_m"]) > float(t["inekf-inverse_depth"]["ate_origin_m"])
    assert float(t["ekf-cartesian"]["nees"]) > float(t["inekf-inverse_depth"]["nees"])
    assert t["ekf-cartesian"]["variant"] == "ekf" and t["inekf-inverse_depth"]["landmark_chart"] == "inverse_depth"


def _one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("visslam benchmark: error: "), err
    return lines[0]


@pytest.mark.parametrize("argv,needle", [
    (["--rows", "predict,nope"], "--rows: unknown row 'nope'"),
    (["--rows", "predict,,ekf-cartesian"], "--rows: empty row name"),
    (["--rows", "batch", "--no-batch"], "--no-batch"),
    (["--sigma-v", "-1"], "--sigma-v"),
    (["--truth-times", "TRUTH"], "--truth-times"),
    (["--max-dt", "0", "--truth", "SHIFTED"], "no truth pose pairs"),
])
def test_bad_options_are_one_line_exit_2_and_write_nothing(loop, tmp_path, capsys, argv, needle):
    shifted = tmp_path / "shifted.tum"
    shifted.write_text("".join(f"{float(line.split()[0]) + 0.05:.9f} {' '.join(line.split()[1:])}\n"
                               for line in loop["tum"].read_text().splitlines()))
    argv = [{"TRUTH": str(loop["tum"]), "SHIFTED": str(shifted)}.get(a, a) for a in argv]
    base = ["benchmark", str(loop["data"]), "--truth", str(loop["tum"]), "--rows", "predict", "--no-batch", "-q",
            "--out", str(tmp_path / "out")]
    if "--rows" in argv:
        base = base[:4] + base[6:]
    before = sorted(tmp_path.iterdir())
    assert main(base + argv) == 2
    assert needle in _one_error_line(capsys.readouterr().err)
    assert sorted(tmp_path.iterdir()) == before


def test_a_generated_file_as_truth_is_refused_in_one_line(loop, tmp_path, capsys):
    assert main(["benchmark", str(loop["data"]), "--truth", str(loop["data"]), "--rows", "predict", "--no-batch",
                 "--out", str(tmp_path / "out")]) == 2
    assert "--truth" in _one_error_line(capsys.readouterr().err) and not (tmp_path / "out").exists()


@pytest.mark.slow
def test_a_failure_leaves_no_partial_folder_and_an_old_set_untouched(loop, tmp_path, capsys, monkeypatch):
    """A row that fails after others ran, and a write that fails half way, leave nothing new."""
    out = tmp_path / "out"
    argv = ["benchmark", str(loop["data"]), "--truth", str(loop["tum"]), "--rows", "predict,ekf-cartesian",
            "--no-batch", "-q", "--out", str(out)]
    real_run_row = B.run_row

    def failing_second(row, dataset, config):
        if row.name == "ekf-cartesian":
            from visslam.errors import FilterError

            raise FilterError("the estimate is not finite from frame 3 on")
        return real_run_row(row, dataset, config)

    monkeypatch.setattr(B, "run_row", failing_second)
    assert main(argv) == 2
    _one_error_line(capsys.readouterr().err)
    assert sorted(tmp_path.iterdir()) == []
    monkeypatch.setattr(B, "run_row", real_run_row)

    assert main(argv[:5] + ["predict"] + argv[6:]) == 0  # an old set
    old = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    capsys.readouterr()
    import visslam.plot.benchmark as plot

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(plot, "save_benchmark_topview", full_disk)  # after the md, csv and rows are written
    assert main(argv) == 2
    assert "No space left on device" in _one_error_line(capsys.readouterr().err)
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no staging folder left


# --- the rows (pure functions) -------------------------------------------------------------

def test_every_row_by_default_with_the_default_filter_first():
    names = [r.name for r in B.select_rows(None)]
    assert names == ["predict", "inekf-inverse_depth", "inekf-cartesian", "fej-inverse_depth", "fej-cartesian",
                     "ekf-inverse_depth", "ekf-cartesian", "msckf-inverse_depth", "course-ekf", "batch"]
    assert [r.name for r in B.select_rows(None, batch=False)] == names[:-1]
    assert [r.name for r in B.select_rows("ekf-cartesian, predict,ekf-cartesian")] == ["ekf-cartesian", "predict"]


def _config(loop, user: dict, row: B.Row):
    from visslam.cli.benchmark import _dests
    from visslam.cli.run import add_filter_options, add_noise_options, build_config

    base = {"config": None, "sigma_v": None, "sigma_w": None, "sigma_px": None, "fix_extrinsic": None,
            "gate_probability": None, "min_disparity": None, "covariance_update": None}
    options = B.row_options({**base, **user}, row, _dests(add_filter_options), _dests(add_noise_options))
    return build_config(argparse.Namespace(**options), load_dataset(loop["data"]))


def test_rows_take_the_options_they_should(loop, tmp_path):
    """SLAM rows and dead reckoning take every run option but their own filter and chart (also over a
    config file's); the batch only smooth's (noise, extrinsic); the course EKF none of them."""
    toml = tmp_path / "c.toml"
    toml.write_text('[filter]\nvariant = "fej"\nlandmark_chart = "cartesian"\ngate_probability = 0.99\n')
    user = {"config": toml, "sigma_v": [0.5], "gate_probability": 0.9, "fix_extrinsic": "flip"}
    by_name = {r.name: r for r in B.ROWS}
    inekf = _config(loop, user, by_name["inekf-inverse_depth"])
    assert (inekf.variant, inekf.landmark_chart, inekf.gate_probability, inekf.fix_extrinsic) == \
        ("inekf", "inverse_depth", 0.9, "flip")
    assert "sigma_v=0.5" in inekf.noise.describe()
    batch = _config(loop, user, by_name["batch"])
    assert batch.gate_probability == 0.99 and batch.fix_extrinsic == "flip" and "sigma_v=0.5" in batch.noise.describe()
    course = _config(loop, user, by_name["course-ekf"])
    plain = _config(loop, {}, by_name["course-ekf"])
    assert course == plain
    assert (course.variant, course.landmark_chart, course.fix_extrinsic, course.gate_probability,
            course.track_policy, course.velocity_frame, course.landmark_init) == \
        ("ekf", "cartesian", "none", 0.999, "keep", "body", "immediate")
    # the companion: the same user options do change a row that takes them
    assert _config(loop, user, by_name["ekf-cartesian"]) != course


def _fake_result(world_T_imu: np.ndarray, imu_T_cam: np.ndarray) -> FilterResult:
    n = world_T_imu.shape[0]
    z = np.zeros(n, np.int64)
    return FilterResult("predict", 100.0 + 0.1 * np.arange(n), world_T_imu, np.tile(1e-4 * np.eye(6), (n, 1, 1)),
                        np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros(0, bool), z, z, z, z, np.zeros(0),
                        np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(n), 0.0, imu_T_cam=imu_T_cam)


def test_the_top_view_puts_each_row_at_its_ate_from_the_truth():
    """Rows with different extrinsics see differently re-anchored camera truths; moved into the first
    row's frame, each track is at exactly its ATE errors from the one truth drawn."""
    rng = np.random.default_rng(5)
    n = 120
    truth_imu = [np.eye(4)]
    for k in range(n - 1):
        truth_imu.append(truth_imu[-1] @ se3.exp(np.r_[1.0, 0, 0, 0, 0, 0.03 * np.sin(k / 20)]))
    truth_imu = np.array(truth_imu)
    cam_a = np.array([[0.0, 0, 1, 1.1], [-1, 0, 0, -0.3], [0, -1, 0, 0.7], [0, 0, 0, 1]])
    cam_b = np.diag([1.0, -1, -1, 1]) @ cam_a  # the mirrored extrinsic of a row without the fix
    world_T_cam = truth_imu @ cam_a
    pose_file = PoseFile(Path("t.tum"), "tum", se3.inverse(world_T_cam[0]) @ world_T_cam, 100.0 + 0.1 * np.arange(n),
                         np.arange(1, n + 1))
    evs = []
    for cam in (cam_a, cam_b):
        noisy = truth_imu @ se3.exp(rng.normal(0, [0.2, 0.2, 0.2, 0.01, 0.01, 0.01], (n, 6)))
        result = _fake_result(noisy, cam)
        evs.append(evaluate_against_poses(result, pair_truth(pose_file, result.timestamps_s, body="cam")))
    truth_xyz, tracks = B.topview_tracks(evs)
    for ev, xyz in zip(evs, tracks):
        assert np.allclose(np.linalg.norm(xyz - truth_xyz, axis=1), ev.ate_aligned.position_error_m, atol=1e-9)
    # the companion: without moving it into the first row's frame, the second row is metres off
    from visslam.eval.metrics import apply_alignment

    raw = apply_alignment(evs[1].ate_aligned.align_T, evs[1].est_world_T_body)[:, :3, 3]
    assert np.max(np.abs(np.linalg.norm(raw - truth_xyz, axis=1) - evs[1].ate_aligned.position_error_m)) > 0.5


def test_the_table_says_dash_where_a_number_does_not_apply():
    s = B.RowScore("batch", "batch", "", "", "none", 10, 0.0123456, 1234.5, 0.5, 0.5, float("nan"), float("nan"), 0,
                   1.0, 2.0, float("nan"), float("nan"), float("nan"), "n/a", 0, float("nan"), 2.0, 1.0, 1.5)
    row = B.format_table([s]).splitlines()[-1].split(" | ")
    assert row[1:3] == ["0.0123", "1234"] and row[4] == "-" and row[7] == "-" and row[8] == "-"
    assert "no row has a pose covariance" in B.nees_intervals([s])
    assert B.format_csv([s]).splitlines()[1].startswith("batch,batch,,,none,10,0.0123456,1234.5,")


# --- the real file -----------------------------------------------------------------------------

@pytest.mark.slow
def test_benchmark_on_0027_against_the_kitti_truth(real_data_dir, tmp_path, capsys):
    data, truth = real_data_dir / "0027.npz", real_data_dir / "0027_gt_cam0.tum"
    if not (data.is_file() and truth.is_file()):
        pytest.skip(f"0027.npz or its truth not in {real_data_dir}")
    out = tmp_path / "bench"
    assert main(["benchmark", str(data), "--truth", str(truth), "--truth-frame", "cam", "--rows",
                 "predict,inekf-inverse_depth", "--no-batch", "-q", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert _table_rows(text) == ["predict", "inekf-inverse_depth"]
    assert "1101 pairs by time stamp" in text and "5 of 1106 run frames without truth left out" in text
    with open(out / "benchmark.csv", newline="") as fh:
        t = {r["name"]: r for r in csv.DictReader(fh)}
    # docs/real-data.md: dead reckoning 16.4 m (se3, camera), KITTI 8.2 %; SLAM well below
    assert 10.0 < float(t["predict"]["ate_m"]) < 25.0 and 1.0 < float(t["predict"]["kitti_percent"]) < 30.0
    assert float(t["inekf-inverse_depth"]["ate_m"]) < float(t["predict"]["ate_m"])
    assert int(t["predict"]["kitti_subsequences"]) > 100 and np.isfinite(float(t["inekf-inverse_depth"]["mean_nis"]))
    assert t["inekf-inverse_depth"]["nees_verdict"] in ("consistent", "optimistic", "pessimistic")
