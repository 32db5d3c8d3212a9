"""TUM and KITTI poses files and KITTI times files: good ones read back, bad ones are one line
naming the file and the line, through the library and through ``visslam eval`` (exit 2)."""

from __future__ import annotations

import numpy as np
import pytest

from visslam.cli.main import main
from visslam.core import se3
from visslam.errors import DatasetError
from visslam.filter.result import FilterResult
from visslam.io.results import save_result, save_tum
from visslam.io.trajectory_files import read_pose_file, read_times_file

GOOD_TUM = """# timestamp tx ty tz qx qy qz qw
1317386425.562502384 0.0 0.0 0.0 0.0 0.0 0.0 1.0

1317386425.666404486 -0.004597 -0.002002 0.091543 -0.000158114 -0.003189828 -0.000273861 0.999994862
1317386425.770397186,-0.010011,-0.004360,0.185737,-0.000158114,-0.006702611,-0.000524404,0.999977387
"""
# the first lines of KITTI odometry poses/07.txt
GOOD_KITTI = """1.000000e+00 -1.822835e-10 5.241111e-10 -5.551115e-17 -1.822835e-10 9.999999e-01 -5.072855e-10 -3.330669e-16 5.241111e-10 -5.072855e-10 9.999999e-01 2.220446e-16
9.999976e-01 5.163112e-04 -2.166237e-03 -4.597269e-03 -5.182105e-04 9.999997e-01 -8.761085e-04 -2.002170e-03 2.165784e-03 8.772290e-04 9.999973e-01 9.154268e-02
"""


def test_tum_file_reads_back(tmp_path):
    rng = np.random.default_rng(1)
    T = se3.exp(rng.normal(size=(20, 6)))
    t = 1e9 + np.arange(20) * 0.1
    save_tum(tmp_path / "a.tum", t, T)
    f = read_pose_file(tmp_path / "a.tum")
    assert f.kind == "tum" and f.n_poses == 20
    np.testing.assert_allclose(f.world_T_body, T, atol=1e-8)
    np.testing.assert_allclose(f.timestamps_s, t, atol=1e-6)
    (tmp_path / "b.txt").write_text(GOOD_TUM)  # comments, blank lines, commas
    f = read_pose_file(tmp_path / "b.txt")
    assert f.kind == "tum" and f.n_poses == 3 and f.line_numbers.tolist() == [2, 4, 5]
    np.testing.assert_allclose(f.world_T_body[1, :3, 3], [-0.004597, -0.002002, 0.091543])


def test_kitti_file_reads_back_projected_onto_rotations(tmp_path):
    (tmp_path / "07.txt").write_text(GOOD_KITTI)
    f = read_pose_file(tmp_path / "07.txt")
    assert f.kind == "kitti" and f.timestamps_s is None and f.n_poses == 2
    np.testing.assert_allclose(f.world_T_body[1, :3, 3], [-4.597269e-03, -2.002170e-03, 9.154268e-02])
    R = f.world_T_body[:, :3, :3]
    np.testing.assert_allclose(np.swapaxes(R, 1, 2) @ R, np.tile(np.eye(3), (2, 1, 1)), atol=1e-12)
    np.testing.assert_allclose(R[1], [[9.999976e-01, 5.163112e-04, -2.166237e-03],
                                      [-5.182105e-04, 9.999997e-01, -8.761085e-04],
                                      [2.165784e-03, 8.772290e-04, 9.999973e-01]], atol=1e-6)


def test_times_file_reads_back(tmp_path):
    (tmp_path / "times.txt").write_text("0.000000e+00\n1.038900e-01\n# end\n2.078800e-01\n")
    np.testing.assert_allclose(read_times_file(tmp_path / "times.txt"), [0.0, 0.10389, 0.20788])


TUM_LINE = "1.0 0 0 0 0 0 0 1\n"
KITTI_LINE = "1 0 0 0 0 1 0 0 0 0 1 0\n"
BAD_POSE_FILES = {
    "five_numbers": ("1 2 3 4 5\n", "line 1: 5 numbers; a TUM line has 8"),
    "mixed_counts": (TUM_LINE + "# c\n" + KITTI_LINE, "line 3: 12 numbers, but the file's first pose line (line 1) has 8"),
    "not_a_number": (TUM_LINE + "2.0 0 0 x 0 0 0 1\n", "line 2: 'x' is not a number"),
    "nan": (TUM_LINE + "2.0 0 0 nan 0 0 0 1\n", "line 2: has a non-finite value"),
    "zero_quaternion": ("1.0 0 0 0 0 0 0 0\n", "line 1: quaternion (qx qy qz qw) has norm 0"),
    "not_increasing": (TUM_LINE + "2.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 0 1\n", "line 3: time stamp 2 is not after"),
    "not_a_rotation": (KITTI_LINE + "1 0 0 0 0 2 0 0 0 0 1 0\n", "line 2: the 3x3 block"),
    "mirror": ("1 0 0 0 0 1 0 0 0 0 -1 0\n", "line 1: the 3x3 block"),
    "comments_only": ("# nothing\n\n", "has no poses"),
    "binary": (b"\x00\x01PK", "binary file"),
    "latin1": (b"1.0 0 0 0 0 0 0 1 \xe9\n", "not UTF-8"),
}


def _write(path, content):
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    return path


@pytest.mark.parametrize("case", sorted(BAD_POSE_FILES))
def test_bad_pose_file_names_file_and_line(tmp_path, case):
    content, needle = BAD_POSE_FILES[case]
    p = _write(tmp_path / f"{case}.txt", content)
    with pytest.raises(DatasetError) as exc:
        read_pose_file(p)
    assert str(p) in str(exc.value) and needle in str(exc.value), str(exc.value)


@pytest.mark.parametrize("content,needle", [
    ("0.0\n0.1 0.2\n", "line 2: 2 numbers"),
    ("0.0\n0.1\n0.1\n", "line 3: time stamp"),
    ("", "has no time stamps"),
    ("0.0\nabc\n", "line 2: 'abc' is not a number"),
])
def test_bad_times_file_names_file_and_line(tmp_path, content, needle):
    p = _write(tmp_path / "times.txt", content)
    with pytest.raises(DatasetError) as exc:
        read_times_file(p)
    assert str(p) in str(exc.value) and needle in str(exc.value), str(exc.value)


def test_missing_and_directory(tmp_path):
    for p, needle in ((tmp_path / "none.txt", "no such file"), (tmp_path, "is a directory")):
        with pytest.raises(DatasetError, match=needle):
            read_pose_file(p)


@pytest.fixture
def run_dir(tmp_path):
    n = 10
    zeros = np.zeros(n, np.int64)
    res = FilterResult("predict", np.arange(n) * 0.1, np.tile(np.eye(4), (n, 1, 1)), np.tile(np.eye(6), (n, 1, 1)),
                       np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros(0, bool), zeros, zeros, zeros, zeros,
                       np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(n), 0.0, {},
                       imu_T_cam=np.eye(4))
    save_result(res, tmp_path / "run" / "results.npz")
    return tmp_path / "run"


@pytest.mark.parametrize("case", sorted(BAD_POSE_FILES))
def test_cli_bad_truth_file_is_one_line_exit_2(tmp_path, run_dir, capsys, case):
    content, needle = BAD_POSE_FILES[case]
    p = _write(tmp_path / f"{case}.txt", content)
    before = sorted(x.name for x in run_dir.iterdir())
    assert main(["eval", str(run_dir), "--truth", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(p) in err and needle in err and "Traceback" not in err, err
    assert sorted(x.name for x in run_dir.iterdir()) == before  # no plots of a failed evaluation


def test_cli_bad_times_file_is_one_line_exit_2(tmp_path, run_dir, capsys):
    poses = _write(tmp_path / "07.txt", KITTI_LINE * 10)
    times = _write(tmp_path / "times.txt", "0.0\n0.1 x\n")
    assert main(["eval", str(run_dir), "--truth", str(poses), "--truth-times", str(times)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(times) in err and "line 2" in err


def test_cli_good_files_of_either_kind(tmp_path, run_dir, capsys):
    save_tum(tmp_path / "t.tum", np.arange(10) * 0.1, np.tile(np.eye(4), (10, 1, 1)))
    _write(tmp_path / "07.txt", KITTI_LINE * 10)
    for name, kind in (("t.tum", "TUM"), ("07.txt", "KITTI poses")):
        assert main(["eval", str(run_dir), "--truth", str(tmp_path / name), "--no-plots"]) == 0
        out = capsys.readouterr().out
        assert f"({kind}, 10 poses)" in out and "10 pairs" in out
