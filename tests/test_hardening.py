"""Hardening: damaged or unusual containers and absurd values give one line and exit 2 (or
load correctly when they are valid), and the filter never writes non-finite results.

Each case builds its file from a valid generated one and checks every command that loads it
through ``visslam info``: exit status 2, one line on stderr naming the file (and the key where
there is one), no traceback.
"""

from __future__ import annotations

import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from simgen.generate import generate
from simgen.scenario import load_scenario, override
from visslam.cli.main import main
from visslam.io.npz import load_dataset, save_dataset

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "loop_small.toml"


@pytest.fixture(scope="module")
def valid(tmp_path_factory) -> Path:
    ds = generate(override(load_scenario(SCENARIO), trajectory__n_frames=30), seed=1)
    return save_dataset(ds, tmp_path_factory.mktemp("valid") / "valid.npz")


def members(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


def one_line_error(capsys, argv: list[str], *needles: str) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in err, err
    return err


def test_fortran_ordered_features_load_like_c_ordered(valid, tmp_path):
    arrays = members(valid)
    arrays["features"] = np.asfortranarray(arrays["features"])
    f = tmp_path / "fortran.npz"
    np.savez(f, **arrays)
    a, b = load_dataset(valid).observations, load_dataset(f).observations
    assert np.array_equal(a.frame, b.frame) and np.array_equal(a.landmark, b.landmark)
    assert np.array_equal(a.z_px, b.z_px)


def patch_member(src: Path, dst: Path, member: str, local: dict[int, bytes], central: dict[int, bytes]) -> None:
    """Copy ``src`` to ``dst`` with bytes of one member's local and central headers replaced."""
    data = bytearray(src.read_bytes())
    with zipfile.ZipFile(src) as zf:
        info = zf.getinfo(member)
    for off, b in local.items():
        data[info.header_offset + off:info.header_offset + off + len(b)] = b
    name = member.encode()
    i = data.find(b"PK\x01\x02")
    while i >= 0:  # the member's central-directory entry
        n = struct.unpack("<H", data[i + 28:i + 30])[0]
        if data[i + 46:i + 46 + n] == name:
            for off, b in central.items():
                data[i + off:i + off + len(b)] = b
            break
        i = data.find(b"PK\x01\x02", i + 4)
    dst.write_bytes(bytes(data))


def test_encrypted_member_is_one_line(valid, tmp_path, capsys):
    f = tmp_path / "encrypted.npz"
    patch_member(valid, f, "K.npy", {6: b"\x01\x00"}, {8: b"\x01\x00"})
    one_line_error(capsys, ["info", str(f)], "encrypted.npz", "K")


def test_unknown_compression_method_is_one_line(valid, tmp_path, capsys):
    f = tmp_path / "method.npz"
    patch_member(valid, f, "K.npy", {8: b"\x63\x00"}, {10: b"\x63\x00"})
    one_line_error(capsys, ["info", str(f)], "method.npz", "K")


def test_corrupt_deflate_stream_is_one_line(valid, tmp_path, capsys):
    with zipfile.ZipFile(valid) as zf:
        info = zf.getinfo("features.npy")
        assert info.compress_type == zipfile.ZIP_DEFLATED
    data = bytearray(valid.read_bytes())
    start = info.header_offset + 30 + len(info.filename) + len(info.extra)
    for i in range(start + 10, start + 60):
        data[i] ^= 0xFF
    f = tmp_path / "deflate.npz"
    f.write_bytes(bytes(data))
    one_line_error(capsys, ["info", str(f)], "deflate.npz")


def raw_member(valid: Path, dst: Path, key: str, payload: bytes) -> None:
    """``valid`` with the member ``key`` replaced by raw .npy bytes."""
    with zipfile.ZipFile(valid) as src, zipfile.ZipFile(dst, "w") as out:
        for item in src.infolist():
            out.writestr(item.filename, payload if item.filename == key + ".npy" else src.read(item.filename))


def npy_bytes(header: str, data: bytes = b"\x00" * 16) -> bytes:
    h = header.encode("latin1")
    h += b" " * (-(10 + len(h) + 1) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(h)) + h + data


@pytest.mark.parametrize("key", ["K", "features"])
def test_a_header_claiming_a_huge_shape_is_refused_before_reading(valid, tmp_path, capsys, key):
    f = tmp_path / "huge.npz"
    shape = "(3, 3000000000)" if key == "K" else "(4, 1000000, 1000000)"
    raw_member(valid, f, key, npy_bytes(f"{{'descr': '<f8', 'fortran_order': False, 'shape': {shape}, }}"))
    one_line_error(capsys, ["info", str(f)], "huge.npz", key)


@pytest.mark.parametrize("header", ["{'descr': '<f8', 'fortran_order': False, 'shape': (3, 3), ",
                                    "not a dict at all ((((", "{'descr': '<f8', 'shape': (3, 3)}"])
def test_an_unparsable_npy_header_is_one_line(valid, tmp_path, capsys, header):
    f = tmp_path / "header.npz"
    raw_member(valid, f, "K", npy_bytes(header))
    one_line_error(capsys, ["info", str(f)], "header.npz", "K")


@pytest.mark.slow
@settings(max_examples=15, deadline=None)
@given(st.sampled_from(["linear_velocity", "b", "K", "imu_T_cam"]), st.floats(1e150, 1e300))
def test_absurd_finite_values_never_give_non_finite_results(valid, tmp_path_factory, key, big):
    """Finite but absurd inputs: refused with one line naming the key, or run to finite results."""
    arrays = members(valid)
    a = arrays[key].astype(np.float64).copy()
    if key == "K":
        a[0, 0] = big
    elif key == "imu_T_cam":
        a[0, 3] = big
    else:
        a.flat[0] = big
    arrays[key] = a
    d = tmp_path_factory.mktemp("absurd")
    f = d / "absurd.npz"
    np.savez(f, **arrays)
    out = d / "out"
    code = main(["run", str(f), "--out", str(out), "--quiet", "--fix-extrinsic", "none"])
    if code == 0:
        with np.load(out / "results.npz", allow_pickle=False) as r:
            for name in ("world_T_imu", "pose_covariance"):
                assert np.all(np.isfinite(r[name])), name
    else:
        assert code == 2 and not (out / "results.npz").exists()


@pytest.mark.parametrize("flag,value,needle", [("--sigma-px", "1e200", "--sigma-px"), ("--sigma-v", "inf", "--sigma-v"),
                                               ("--sigma-w", "1e150", "--sigma-w"), ("--sigma-px", "1,2", "--sigma-px")])
def test_absurd_noise_flags_are_one_line_and_leave_no_folder(valid, tmp_path, capsys, flag, value, needle):
    out = tmp_path / "out"
    one_line_error(capsys, ["run", str(valid), flag, value, "--out", str(out), "--quiet"], needle)
    assert not out.exists()


@pytest.mark.parametrize("value", ["1e200", "inf"])
def test_absurd_initial_pose_sigma_in_a_config_file_is_one_line(valid, tmp_path, capsys, value):
    cfg = tmp_path / "c.toml"
    cfg.write_text(f"[filter]\ninitial_pose_sigma = {value}\n")
    out = tmp_path / "out"
    one_line_error(capsys, ["run", str(valid), "--config", str(cfg), "--out", str(out), "--quiet"],
                   "initial_pose_sigma")
    assert not out.exists()


def test_a_non_finite_estimate_is_refused_and_leaves_no_folder(valid, tmp_path, capsys, monkeypatch):
    """Whatever slips past the range checks: a run whose poses go non-finite exits 2 in one line,
    writes nothing and removes the --out folder it created."""
    import visslam.filter.predict as predict

    real = predict.predict_mean
    monkeypatch.setattr("visslam.filter.variants.invariant_pose.predict_mean",
                        lambda mu, u, tau: real(mu, u, tau) * np.nan)
    out = tmp_path / "out"
    one_line_error(capsys, ["run", str(valid), "--out", str(out), "--quiet", "--fix-extrinsic", "none"],
                   "valid.npz", "not finite from frame 1")
    assert not out.exists()


@pytest.mark.parametrize("key,value", [("noise_sigma_pixel", 1e200), ("time_stamps", 1e300)])
def test_absurd_values_in_the_file_name_their_key(valid, tmp_path, capsys, key, value):
    arrays = members(valid)
    a = arrays[key].astype(np.float64).copy()
    a.flat[-1] = value
    arrays[key] = a
    f = tmp_path / "absurd.npz"
    np.savez(f, **arrays)
    one_line_error(capsys, ["info", str(f)], "absurd.npz", key)


def test_montecarlo_on_a_binary_scenario_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"\xff\xfe\x00bad")
    one_line_error(capsys, ["montecarlo", str(bad), "--runs", "2", "--mode", "predict", "--no-progress",
                            "--out", str(tmp_path / "mc.npz")], "bad.toml", "UTF-8")


def test_preview_of_a_scenario_without_observations_writes_a_png(tmp_path):
    from simgen.cli import main as simgen_main

    sc = tmp_path / "empty.toml"
    sc.write_text('seed = 1\n[trajectory]\nkind = "loop"\nn_frames = 5\n[landmarks]\ncorridor_density_per_m = 0.0\n')
    assert simgen_main(["preview", str(sc), "-o", str(tmp_path / "p.png")]) == 0
    assert (tmp_path / "p.png").stat().st_size > 1000


def _lever_arm_extrinsic(valid: Path) -> np.ndarray:
    """The file's ``imu_T_cam`` with a KITTI-like lever arm (a zero translation transposes into a
    rigid transform, a rotation of its own)."""
    X = members(valid)["imu_T_cam"].copy()
    X[:3, 3] = [1.58, 0.0, 0.65]
    return X


NOT_RIGID = {
    "transposed": lambda X: X.T.copy(),  # [[R', 0], [t', 1]]
    "bottom row [t, 1]": lambda X: np.vstack([X[:3], np.append(X[:3, 3], 1.0)]),
    "not orthonormal": lambda X: X @ np.diag([1.0 + 1e-4, 1.0, 1.0, 1.0]),
}


@pytest.mark.parametrize("fmt", ["B", "A"])
@pytest.mark.parametrize("defect", NOT_RIGID)
def test_an_extrinsic_that_is_not_a_rigid_transform_is_one_line_for_info_run_and_doctor(
        valid, tmp_path, capsys, fmt, defect):
    """Issue 18: a transposed extrinsic (bottom row ``[t, 1]``) must be refused by every command
    that reads the file, in both formats (A stores ``cam_T_imu``), and ``run`` writes nothing."""
    from visslam.core import se3

    arrays = members(valid)
    X = _lever_arm_extrinsic(valid)
    key = "imu_T_cam" if fmt == "B" else "cam_T_imu"
    stored = X if fmt == "B" else se3.inverse(X)
    del arrays["imu_T_cam"]
    if fmt == "A":
        arrays["rotational_velocity"] = arrays.pop("angular_velocity")
    good, bad = tmp_path / "good.npz", tmp_path / "bad.npz"
    np.savez(good, **arrays, **{key: stored})
    assert load_dataset(good).format == fmt  # the file is valid but for the defect
    np.savez(bad, **arrays, **{key: NOT_RIGID[defect](stored)})
    run = ["run", str(bad), "--out", str(tmp_path / "run"), "-q"]
    for argv in (["info", str(bad)], ["doctor", str(bad)], run):
        one_line_error(capsys, argv, "bad.npz", f"'{key}'", "rigid")
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_eval_takes_the_results_file_as_well_as_its_folder(valid, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(valid), "--out", str(out), "--quiet", "--fix-extrinsic", "none"]) == 0
    assert main(["run", str(valid), "--quiet", "--fix-extrinsic", "none"]) == 0
    assert "nothing written" in capsys.readouterr().out
    assert main(["eval", str(out / "results.npz"), "--truth", str(valid), "--no-plots"]) == 0
    assert str(out / "results.npz") in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.parametrize("key,make", [
    ("world_T_imu", lambda a: a[..., :-1]),                       # one frame fewer than the stamps
    ("world_T_imu", lambda a: np.where(np.arange(a.shape[-1]) == 3, np.nan, a)),
    ("wall_time_s", lambda a: np.array("fast")),
    ("wall_time_s", lambda a: np.array([1.0, 2.0])),
    ("mode", lambda a: np.array([1, 2])),
    ("n_updates", lambda a: a.astype(np.float64) + 0.5),
])
def test_eval_on_a_malformed_results_file_is_one_line(valid, tmp_path, capsys, key, make):
    out = tmp_path / "run"
    assert main(["run", str(valid), "--out", str(out), "--quiet", "--fix-extrinsic", "none"]) == 0
    capsys.readouterr()
    arrays = members(out / "results.npz")
    arrays[key] = make(arrays[key])
    np.savez(out / "results.npz", **arrays)
    one_line_error(capsys, ["eval", str(out), "--truth", str(valid), "--no-plots"], "results.npz", key)


def test_stale_temporaries_of_a_killed_writer_are_removed_on_the_next_write(tmp_path):
    import os
    import time

    from visslam.io.atomic import atomic_write

    target = tmp_path / "results.npz"
    old = tmp_path / ".results.npz.abc123.tmp"
    old.write_bytes(b"x" * 100)
    fresh = tmp_path / ".results.npz.def456.tmp"  # another writer's, in progress
    fresh.write_bytes(b"y")
    two_hours_ago = time.time() - 7200
    os.utime(old, (two_hours_ago, two_hours_ago))
    atomic_write(target, lambda fh: fh.write(b"new"))
    assert target.read_bytes() == b"new" and not old.exists() and fresh.exists()


# A simgen generate that stops with its output whole in the temporary, before the rename (where a
# SIGKILL leaves the biggest temporary): prints "ready", then waits to be killed.
_HANGING_GENERATE = """
import os, sys, time
def hang(fd):
    print("ready", flush=True)
    time.sleep(600)
os.fsync = hang
from simgen.cli import main
sys.exit(main(["generate", sys.argv[1], "-o", sys.argv[2], "-q"]))
"""


@pytest.mark.slow
def test_temporaries_of_a_simgen_generate_killed_with_sigkill_are_removed_at_the_next_write(tmp_path):
    """Issue 18: a killed generate's ``.k10.npz.*.tmp`` stayed beside the output after later runs
    (only temporaries over an hour old were removed). The temporary names its writer's pid: the
    next write removes a dead writer's at once and keeps a live writer's (its companion here)."""
    import subprocess
    import sys

    from simgen.cli import main as simgen_main

    out = tmp_path / "k10.npz"
    scenario = Path(__file__).resolve().parent / "data" / "mc_predict.toml"

    def hanging_generate() -> subprocess.Popen:
        proc = subprocess.Popen([sys.executable, "-c", _HANGING_GENERATE, str(scenario), str(out)],
                                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        assert proc.stdout.readline().strip() == "ready"
        return proc

    live = hanging_generate()  # started first: the killed one's start keeps the live one's temporary
    try:
        killed = hanging_generate()
        killed.kill()
        killed.wait()
        temps = {p.name: p.stat().st_size for p in tmp_path.glob(".k10.npz.*.tmp")}
        assert len(temps) == 2 and min(temps.values()) > 0, temps
        assert simgen_main(["generate", str(scenario), "-o", str(out), "-q"]) == 0
        left = [p.name for p in tmp_path.glob(".k10.npz.*.tmp")]
        assert len(left) == 1 and f"-{live.pid}." in left[0], (left, killed.pid, live.pid)
    finally:
        live.kill()
        live.wait()
    assert load_dataset(out).timestamps_s.size > 0


@pytest.mark.slow
def test_a_rerun_replaces_the_whole_set(valid, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(valid), "--out", str(out), "--quiet", "--fix-extrinsic", "none"]) == 0
    stale = out / "trajectory.tum"
    before = stale.stat().st_mtime_ns
    assert main(["run", str(valid), "--out", str(out), "--quiet", "--fix-extrinsic", "none"]) == 0
    assert stale.stat().st_mtime_ns >= before and (out / "topview.png").exists()


@pytest.mark.slow
def test_spellings_are_one_convention_with_aliases(valid, tmp_path, capsys):
    """-o/--out and -q/--quiet on every command that writes or shows progress; --repeat(s)."""
    from simgen.cli import main as simgen_main

    assert main(["run", str(valid), "-q", "-o", str(tmp_path / "a"), "--fix-extrinsic", "none"]) == 0
    assert (tmp_path / "a" / "results.npz").is_file()
    assert main(["bench", str(valid), "--repeat", "1", "--fix-extrinsic", "none"]) == 0
    with pytest.raises(SystemExit) as e:
        simgen_main(["--version"])
    assert e.value.code == 0 and "simgen" in capsys.readouterr().out


@pytest.mark.parametrize("name", ["ekf:cartesian", "inekf:inverse_depth"])
def test_a_near_zero_disparity_never_makes_the_covariance_indefinite(valid, name):
    """With --min-disparity 0 an observation at disparity 1e-6 px is used: every pose covariance
    stays positive definite (an indefinite update is refused), whatever the filter."""
    from dataclasses import replace

    from visslam.filter.config import FilterConfig
    from visslam.filter.noise import from_dataset
    from visslam.filter.run import run_filter
    from visslam.io.dataset import Observations

    ds = load_dataset(valid)
    obs = ds.observations
    z = obs.z_px.copy()
    z[5, 2] = z[5, 0] - 1e-6  # one observation at disparity 1e-6 px
    ds = replace(ds, observations=Observations.from_arrays(obs.frame, obs.landmark, z, obs.n_frames, obs.n_landmarks))
    variant, chart = name.split(":")
    r = run_filter(ds, "slam", FilterConfig(noise=from_dataset(ds), variant=variant, landmark_chart=chart,
                                            min_disparity_px=0.0))
    assert np.all(np.isfinite(r.world_T_imu))
    assert all(np.linalg.eigvalsh(C).min() > 0 for C in r.pose_covariance)


def terminate_when(argv: list[str], ready, timeout_s: float = 60.0) -> None:
    """Start ``python argv``, send SIGTERM once ``ready(pid)`` holds (or it has ended), and check
    it stopped as an interrupted command does: exit 130, last line "interrupted", no traceback."""
    import signal
    import subprocess
    import sys
    import time

    proc = subprocess.Popen([sys.executable, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        if ready(proc.pid):
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=timeout_s)
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert err.strip().splitlines()[-1].endswith("interrupted")


@pytest.mark.slow
def test_sigterm_during_a_monte_carlo_study_is_one_line_and_writes_nothing(tmp_path):
    """Terminated while its workers start (the worst moment): no worker traceback, exit 130."""
    out = tmp_path / "mc.npz"

    def first_worker_exists(pid: int) -> bool:
        f = Path(f"/proc/{pid}/task/{pid}/children")
        return f.exists() and bool(f.read_text().strip())

    terminate_when(["-m", "visslam.cli.main", "montecarlo", str(SCENARIO), "--runs", "40", "--mode", "slam",
                    "--workers", "2", "-q", "-o", str(out)], first_worker_exists)
    assert not out.exists() and not any(p.name.startswith(".mc.npz") for p in tmp_path.iterdir())


def test_preview_refuses_a_name_that_is_not_png(tmp_path, capsys):
    from simgen.cli import main as simgen_main

    assert simgen_main(["preview", str(SCENARIO), "-o", str(tmp_path / "p.jpg")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "p.jpg" in err and ".png" in err
    assert not (tmp_path / "p.jpg").exists()


@pytest.mark.slow
def test_sigterm_during_simgen_render_leaves_only_whole_files(tmp_path):
    """Terminated mid-run: exit 130, one line, no temporaries; the frames written are whole and
    render.json (written last) is absent, so the folder reads as incomplete."""
    out = tmp_path / "img"
    terminate_when(["-m", "simgen", "render", str(SCENARIO.parent / "canyon_kitti.toml"), "-o", str(out),
                    "--frames", "0:60", "-q"],
                   lambda pid: (out / "left").is_dir() and len(list((out / "left").glob("*.png"))) >= 2)
    leftovers = [p.name for p in out.rglob(".*")]
    assert leftovers == [] and not (out / "render.json").exists()
    import cv2

    for png in (out / "left").glob("*.png"):
        assert cv2.imread(str(png), cv2.IMREAD_UNCHANGED) is not None
