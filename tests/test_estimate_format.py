"""The estimate interchange format (visslam.io.estimate) and ``visslam eval`` on it: round trips,
the harness's numbers equal for the same estimate in any convention and form, TUM/KITTI without
covariance, and one line (exit 2) for every bad field."""

from __future__ import annotations

import re

import numpy as np
import pytest

from visslam.cli.main import main
from visslam.core import se3
from visslam.core.stereo import StereoCamera
from visslam.errors import DatasetError
from visslam.filter.result import FilterResult
from visslam.io.dataset import Dataset, GroundTruth, Observations
from visslam.io.estimate import (TRIU, CovarianceConvention, Estimate, read_estimate, sidecar_path, validate,
                                 write_estimate)
from visslam.io.npz import save_dataset
from visslam.io.results import save_result

N, M, TAU = 60, 12, 0.1


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    """A generated-like dataset file, and a run whose errors follow its covariance."""
    rng = np.random.default_rng(21)
    v, w = np.tile([5.0, 0.0, 0.0], (N, 1)), np.tile([0.0, 0.0, 0.05], (N, 1))
    T = [np.eye(4)]
    for k in range(N - 1):
        T.append(T[-1] @ se3.exp(TAU * np.r_[v[k], w[k]]))
    T = np.array(T)
    m = rng.uniform(-20, 60, (M, 3))
    obs = Observations.from_arrays(np.arange(M), np.arange(M), rng.uniform(100, 200, (M, 4)), N, M)
    cam = StereoCamera(np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]), 0.5, np.eye(4))
    ds = Dataset(np.arange(N) * TAU, v, w, cam, obs, ground_truth=GroundTruth(T, m, v, w, np.zeros(M, bool)))
    d = tmp_path_factory.mktemp("estimate")
    truth = save_dataset(ds, d / "truth.npz")
    A = rng.normal(size=(6, 6))
    P = (A @ A.T + np.eye(6)) * 1e-4 * (1 + np.arange(N)[:, None, None])
    xi = np.einsum("nij,nj->ni", np.linalg.cholesky(P), rng.normal(size=(N, 6)))
    est = T @ se3.inverse(se3.exp(xi))  # log(est^-1 T_true) = xi
    Pl = np.tile(np.diag([0.04, 0.09, 0.25]), (M, 1, 1))
    mapped = np.arange(M) < M - 2
    m_est = np.where(mapped[:, None], m - rng.normal(size=(M, 3)) * np.sqrt([0.04, 0.09, 0.25]), np.nan)
    Pl = np.where(mapped[:, None, None], Pl, np.nan)
    nis = rng.chisquare(4, 300)
    zeros = np.zeros(N, np.int64)
    result = FilterResult("slam", np.arange(N) * TAU, est, P, m_est, Pl, mapped, zeros, zeros, zeros, zeros, nis,
                          np.zeros(300, np.int64), np.zeros(300, np.int64), np.zeros(N), 0.1,
                          {"gate_probability": "1.0"})
    save_result(result, d / "results.npz")
    right = Estimate(result.timestamps_s, np.moveaxis(est, 0, -1), np.moveaxis(P, 0, -1),
                     CovarianceConvention.RIGHT, m_est, Pl, nis)
    return d, truth, right


def in_convention(est: Estimate, convention: CovarianceConvention) -> Estimate:
    """``est`` (right) with its pose covariance rewritten in ``convention``: the inverse of the
    harness's map, A^-1 P A^-T."""
    from visslam.core.perturbation import to_right_jacobian

    A = to_right_jacobian(convention.value, est.poses)
    Ai = np.linalg.inv(A)
    P = Ai @ est.pose_covariances @ np.swapaxes(Ai, 1, 2)
    return Estimate(est.time_stamps, est.world_T_imu, np.moveaxis(P, 0, -1), convention, est.m_world,
                    est.landmark_covariance, est.nis)


def evaluate(capsys, path, truth, *extra) -> tuple[int, str, str]:
    code = main(["eval", str(path), "--truth", str(truth), "--no-plots", *extra])
    out, err = capsys.readouterr()
    return code, out, err


_INTERNAL: dict[str, str] = {}


def internal_report(d, truth) -> str:
    """``visslam eval`` of the internal results.npz (once per module: it does not change)."""
    import contextlib
    import io

    key = str(d)
    if key not in _INTERNAL:
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            assert main(["eval", str(d / "results.npz"), "--truth", str(truth), "--no-plots"]) == 0
        _INTERNAL[key] = buf.getvalue()
    return _INTERNAL[key]


def body(report: str) -> str:
    """The report without its first line (which names the file and what it is)."""
    return report.split("\n", 1)[1]


def test_npz_and_text_round_trip(tmp_path, case):
    _, _, right = case
    est = in_convention(right, CovarianceConvention.OPENVINS)
    back = read_estimate(write_estimate(tmp_path / "e.npz", est))
    assert back.covariance_convention is CovarianceConvention.OPENVINS
    np.testing.assert_allclose(back.pose_covariance, est.pose_covariance, rtol=1e-12, atol=1e-18)
    np.testing.assert_array_equal(np.isnan(back.m_world), np.isnan(est.m_world))
    poses_only = Estimate(est.time_stamps, est.world_T_imu, est.pose_covariance, est.covariance_convention)
    text = read_estimate(write_estimate(tmp_path / "e.txt", poses_only))
    assert text.covariance_convention is CovarianceConvention.OPENVINS
    np.testing.assert_allclose(text.world_T_imu, est.world_T_imu, atol=1e-8)
    np.testing.assert_allclose(text.pose_covariance, est.pose_covariance, rtol=1e-12, atol=0)  # %.17g: exact up to symmetrizing
    first = (tmp_path / "e.txt").read_text().splitlines()
    assert first[0] == "# covariance_convention: openvins" and len(first[1].split()) == 29


@pytest.mark.parametrize("convention", list(CovarianceConvention))
def test_eval_of_an_estimate_in_any_convention_equals_the_internal_results(capsys, tmp_path, case, convention):
    """The same run as visslam's results.npz and as an estimate npz whose covariance is written
    in another convention: the harness converts it back, every number of the report is equal."""
    d, truth, right = case
    internal = internal_report(d, truth)
    path = write_estimate(tmp_path / "est.npz", in_convention(right, convention))
    code, external, _ = evaluate(capsys, path, truth)
    assert code == 0
    assert "estimate of an external filter" in external.splitlines()[0]
    assert body(external) == body(internal)
    assert "consistent" in external


def test_text_estimate_with_sidecar_reads_as_the_npz(capsys, tmp_path, case):
    """A plain TUM file plus its covariance sidecar (22 numbers a line, left-wv declared in the
    sidecar) gives the run the npz gives (to the text's 9 decimals), and eval scores it."""
    from visslam.eval.estimate_result import load_run

    d, truth, right = case
    est = in_convention(right, CovarianceConvention.LEFT_WV)
    poses = Estimate(est.time_stamps, est.world_T_imu, est.pose_covariance, est.covariance_convention)
    from_npz = load_run(write_estimate(tmp_path / "p.npz", poses))
    tum = tmp_path / "traj.txt"
    write_estimate(tum, Estimate(est.time_stamps, est.world_T_imu))
    cov = est.pose_covariances[:, TRIU[0], TRIU[1]]
    rows = [" ".join([f"{t:.9f}"] + [f"{x:.17g}" for x in c]) for t, c in zip(est.time_stamps, cov)]
    sidecar_path(tum).write_text("# covariance_convention: left-wv\n" + "\n".join(rows) + "\n")
    from_text = load_run(tum)
    np.testing.assert_allclose(from_text.world_T_imu, from_npz.world_T_imu, atol=1e-8)
    np.testing.assert_allclose(from_text.pose_covariance, from_npz.pose_covariance, rtol=1e-6,
                               atol=1e-9 * np.abs(from_npz.pose_covariance).max())
    np.testing.assert_allclose(from_npz.pose_covariance, np.moveaxis(right.pose_covariance, -1, 0), rtol=1e-9,
                               atol=1e-15)
    code, out, err = evaluate(capsys, tum, truth)
    assert code == 0, err
    assert "pose covariance left-wv (converted to right)" in out.splitlines()[0]
    assert re.search(r"^pose\s+6\s+1\s.*consistent", out, re.M), out


def test_tum_and_kitti_without_covariance_report_errors_and_no_covariance_rows(capsys, tmp_path, case):
    d, truth, right = case
    internal = internal_report(d, truth)
    tum = write_estimate(tmp_path / "traj.txt", Estimate(right.time_stamps, right.world_T_imu))
    code, out, err = evaluate(capsys, tum, truth)
    assert code == 0, err
    for q in ("pose", "position", "rotation"):
        assert re.search(rf"^{q}\s.*no covariance$", out, re.M), out
    ate = [line for line in internal.splitlines() if line.strip().startswith("align none")]
    assert ate[0] in out  # the errors are the run's (9 decimals in TUM: the 4 printed agree)
    assert "no landmarks mapped" in out
    kitti = tmp_path / "poses.txt"
    np.savetxt(kitti, right.poses[:, :3, :].reshape(N, 12), fmt="%.12g")
    code, out_k, err = evaluate(capsys, kitti, truth)
    assert code == 0, err
    assert ate[0] in out_k and "no covariance" in out_k


def test_estimate_against_external_tum_truth(capsys, tmp_path, case):
    """An estimate npz against truth poses in a TUM file (the external-truth path): NEES rows
    from the converted covariance."""
    d, truth, right = case
    from visslam.io.npz import load_dataset
    from visslam.io.results import save_tum

    ds = load_dataset(truth)
    tum_truth = save_tum(tmp_path / "gt.tum", ds.timestamps_s, ds.ground_truth.world_T_imu)
    path = write_estimate(tmp_path / "e.npz", in_convention(right, CovarianceConvention.LEFT))
    code, out, err = evaluate(capsys, path, tum_truth)
    assert code == 0, err
    assert re.search(r"^pose\s+6\s+1\s", out, re.M)
    kitti = tmp_path / "poses.txt"
    np.savetxt(kitti, right.poses[:, :3, :].reshape(N, 12), fmt="%.12g")
    code, _, err = evaluate(capsys, kitti, tum_truth)
    assert code == 2 and "KITTI poses have no time stamps" in err


def raw_npz(path, right: Estimate, **changes):
    """An estimate npz written by hand (no validation), with keys changed or removed (None)."""
    keys = {"time_stamps": right.time_stamps, "world_T_imu": right.world_T_imu,
            "pose_covariance": right.pose_covariance, "covariance_convention": np.array("right"),
            "m_world": right.m_world.T, "landmark_covariance": np.moveaxis(right.landmark_covariance, 0, -1),
            "nis": right.nis}
    for k, v in changes.items():
        if v is None:
            keys.pop(k)
        else:
            keys[k] = v
    np.savez(path, **keys)
    return path


def _bad_rotation(T):
    T = T.copy()
    T[0, 0, 5] = 2.0
    return T


def _with(a, index, value):
    a = np.array(a, dtype=float)
    a[index] = value
    return a


BAD_NPZ = {
    "missing poses": ({"world_T_imu": None}, "world_T_imu", "missing"),
    "pose shape": ({"world_T_imu": lambda r: r.world_T_imu[:, :, :-1]}, "world_T_imu", "shape"),
    "covariance shape": ({"pose_covariance": lambda r: r.pose_covariance[:, :, 0]}, "pose_covariance", "axes"),
    "NaN pose": ({"world_T_imu": lambda r: _with(r.world_T_imu, (0, 3, 7), np.nan)}, "world_T_imu", "non-finite"),
    "Inf covariance": ({"pose_covariance": lambda r: _with(r.pose_covariance, (1, 1, 3), np.inf)},
                       "pose_covariance", "non-finite"),
    "not a rotation": ({"world_T_imu": lambda r: _bad_rotation(r.world_T_imu)}, "world_T_imu", "not a rotation"),
    "not PSD": ({"pose_covariance": lambda r: _with(r.pose_covariance, (2, 2, 4), -1.0)}, "pose_covariance",
                "positive semi-definite"),
    "asymmetric": ({"pose_covariance": lambda r: _with(r.pose_covariance, (0, 5, 4), 1.0)}, "pose_covariance",
                   "not symmetric"),
    "undeclared convention": ({"covariance_convention": np.array("jpl")}, "covariance_convention",
                              "unknown convention"),
    "convention not a string": ({"covariance_convention": np.array(3.0)}, "covariance_convention", "string"),
    "decreasing times": ({"time_stamps": lambda r: _with(r.time_stamps, 5, 0.0)}, "time_stamps", "increase"),
    "shifted times": ({"time_stamps": lambda r: r.time_stamps + 0.5}, "time_stamps", "dataset's frame 0"),
    "fewer poses": ({"time_stamps": lambda r: r.time_stamps[:-1], "world_T_imu": lambda r: r.world_T_imu[..., :-1],
                     "pose_covariance": lambda r: r.pose_covariance[..., :-1]}, "time_stamps", "frames"),
    "landmark count": ({"m_world": lambda r: r.m_world.T[:, :-1], "landmark_covariance":
                        lambda r: np.moveaxis(r.landmark_covariance, 0, -1)[..., :-1]}, "m_world", "landmark columns"),
    "landmark half NaN": ({"m_world": lambda r: _with(r.m_world.T, (0, 0), np.nan)}, "m_world", "non-finite"),
    "negative NIS": ({"nis": lambda r: _with(r.nis, 2, -1.0)}, "nis", "negative"),
}


@pytest.mark.parametrize("name", list(BAD_NPZ))
def test_bad_estimate_npz_is_one_line_naming_file_and_field_exit_2(capsys, tmp_path, case, name):
    _, truth, right = case
    changes, key, words = BAD_NPZ[name]
    path = raw_npz(tmp_path / "bad.npz", right,
                   **{k: (v(right) if callable(v) else v) for k, v in changes.items()})
    code, out, err = evaluate(capsys, path, truth)
    assert code == 2
    assert out == "" and err.count("\n") == 1 and "Traceback" not in err, err
    assert str(path) in err and f"'{key}'" in err and words in err, err


BAD_TEXT = {
    "numbers per line": ("0 1 2 3 0 0 0 1 5 5\n", "10 numbers"),
    "ragged": ("0 1 2 3 0 0 0 1\n0.1 1 2 3 0 0 0\n", "line 2"),
    "not a number": ("0 1 2 x 0 0 0 1\n", "'x' is not a number"),
    "quaternion norm": ("0 1 2 3 0 0 0 2\n", "norm"),
    "undeclared convention": ("# covariance_convention: jpl\n0 1 2 3 0 0 0 1\n", "unknown convention"),
    "NaN": ("0 1 2 nan 0 0 0 1\n", "non-finite"),
}


@pytest.mark.parametrize("name", list(BAD_TEXT))
def test_bad_text_estimate_is_one_line_exit_2(capsys, tmp_path, case, name):
    _, truth, _ = case
    text, words = BAD_TEXT[name]
    path = tmp_path / "bad.txt"
    path.write_text(text)
    code, out, err = evaluate(capsys, path, truth)
    assert code == 2 and err.count("\n") == 1 and str(path) in err and words in err, err


def test_sidecar_with_other_time_stamps_names_the_sidecar(capsys, tmp_path, case):
    _, truth, right = case
    tum = write_estimate(tmp_path / "traj.txt", Estimate(right.time_stamps, right.world_T_imu))
    cov = right.pose_covariances[:, TRIU[0], TRIU[1]]
    rows = [" ".join([f"{t + (0.01 if k == 7 else 0):.9f}"] + [f"{x:.17g}" for x in c])
            for k, (t, c) in enumerate(zip(right.time_stamps, cov))]
    sidecar_path(tum).write_text("\n".join(rows) + "\n")
    code, _, err = evaluate(capsys, tum, truth)
    assert code == 2 and str(sidecar_path(tum)) in err and "line 8" in err and "does not match" in err, err


def test_course_layout_time_stamps_are_read(tmp_path, case):
    """time_stamps (1, N) as the course's input files have them (a user copying them over)."""
    _, _, right = case
    path = raw_npz(tmp_path / "e.npz", right, time_stamps=right.time_stamps[None, :])
    np.testing.assert_array_equal(read_estimate(path).time_stamps, right.time_stamps)
    bad = raw_npz(tmp_path / "b.npz", right, time_stamps=np.tile(right.time_stamps, (2, 1)))
    with pytest.raises(DatasetError, match="'time_stamps': shape"):
        read_estimate(bad)


def test_validate_projects_rotations_and_symmetrizes():
    rng = np.random.default_rng(3)
    T = se3.exp(rng.normal(size=(3, 6)))
    T[:, :3, :3] *= 1 + 1e-5  # a rotation read from float32 text: close, not exact
    A = rng.normal(size=(3, 6, 6))
    P = A @ np.swapaxes(A, 1, 2)
    P[:, 0, 1] += 1e-5 * np.abs(P).max()  # a filter's rounding drift: accepted, symmetrized
    est = validate(Estimate(np.arange(3.0), np.moveaxis(T, 0, -1), np.moveaxis(P, 0, -1)))
    R = est.poses[:, :3, :3]
    np.testing.assert_allclose(np.swapaxes(R, 1, 2) @ R, np.broadcast_to(np.eye(3), (3, 3, 3)), atol=1e-12)
    np.testing.assert_array_equal(est.pose_covariance, np.swapaxes(est.pose_covariance, 0, 1))
    with pytest.raises(DatasetError, match="'world_T_imu'"):
        validate(Estimate(np.arange(3.0), np.zeros((4, 4, 3))))


def test_landmarks_without_covariance_are_scored_and_say_so(capsys, tmp_path, case):
    """Landmarks given without their covariance: the map error is computed, the landmark row reads
    "no covariance"; the pose rows are tested as usual."""
    _, truth, right = case
    est = Estimate(right.time_stamps, right.world_T_imu, right.pose_covariance, m_world=right.m_world)
    code, out, err = evaluate(capsys, write_estimate(tmp_path / "e.npz", est), truth)
    assert code == 0, err
    assert re.search(r"^map\s+10 landmarks: RMSE", out, re.M), out
    assert re.search(r"^landmark\s+3\s.*no covariance$", out, re.M), out
    assert re.search(r"^pose\s+6\s+1\s", out, re.M)


def test_an_estimate_with_no_landmarks_round_trips(tmp_path):
    """An empty map ((0, 3) points, (0, 3, 3) covariances) is a valid estimate, not a traceback."""
    n = 4
    est = Estimate(time_stamps=0.1 * np.arange(n), world_T_imu=np.repeat(np.eye(4)[:, :, None], n, axis=2),
                   pose_covariance=None, m_world=np.zeros((0, 3)), landmark_covariance=np.zeros((0, 3, 3)))
    write_estimate(tmp_path / "empty_map.npz", est)
    back = read_estimate(tmp_path / "empty_map.npz")
    assert back.m_world.shape == (0, 3) and back.landmark_covariance.shape == (0, 3, 3)
