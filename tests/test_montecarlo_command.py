"""``visslam montecarlo --command``: the user's program on every run's dataset, scored like the
built-in filters; failures (exit status, signal, timeout, bad estimate) one line per run."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest

from visslam.cli.main import main
from visslam.errors import ConfigError
from visslam.eval.external_filter import parse_command
from visslam.eval.montecarlo import load_montecarlo, run_montecarlo
from visslam.filter.config import FilterConfig

HERE = Path(__file__).resolve().parent
ADAPTER = HERE / "byof_adapter.py"
DOCS = HERE.parent / "docs" / "estimate-format.md"
PY = sys.executable

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")

# A few frames of the small loop: a run takes well under a second.
TINY = (HERE.parent / "scenarios" / "loop_small.toml").read_text().replace("n_frames = 400", "n_frames = 30")

# A filter in plain numpy that, by VISSLAM_RUN, writes poses without covariance (runs 0, 4),
# crashes (1), hangs (2) or writes a pose too few (3).
LIGHT = '''
import os, sys, time
import numpy as np
run = int(os.environ["VISSLAM_RUN"])
if run == 1:
    sys.exit("light: cannot open calibration")
if run == 2:
    time.sleep(60)
d = np.load(sys.argv[1])
t = d["time_stamps"].ravel()
T = np.tile(np.eye(4)[:, :, None], (1, 1, t.size))
if run == 3:
    T = T[:, :, :-1]
np.savez(sys.argv[2], time_stamps=t, world_T_imu=T)
'''


# A --serve program: one line per run; answers error for run 1, hangs on 2, dies on 3.
SERVER = '''
import os, sys, time
import numpy as np
print("starting (not an answer)", flush=True)
for line in sys.stdin:
    inp, out, run, seed = line.rstrip("\\n").split("\\t")
    with open("pids.txt", "a") as fh:
        fh.write(f"{run} {os.getpid()}\\n")
    if run == "1":
        print("error: run 1 is cursed", flush=True)
        continue
    if run == "2":
        time.sleep(60)
    if run == "3":
        sys.exit("server: dying")
    t = np.load(inp)["time_stamps"].ravel()
    np.savez(out, time_stamps=t, world_T_imu=np.tile(np.eye(4)[:, :, None], (1, 1, t.size)))
    print("ok", flush=True)
'''


@pytest.fixture(scope="module")
def scenario(tmp_path_factory):
    p = tmp_path_factory.mktemp("mc_command") / "tiny.toml"
    p.write_text(TINY)
    return p


def reference_writer(tmp_path: Path) -> Path:
    """The docs' reference writer (the python block after its heading), as a script."""
    text = DOCS.read_text()
    block = text.split("### Reference writer", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    assert len(block.strip().splitlines()) <= 15  # the promise
    p = tmp_path / "reference_writer.py"
    p.write_text(block)
    return p


@pytest.mark.slow
def test_command_study_equals_the_built_in_study_and_failed_runs_are_one_line(scenario, monkeypatch):
    """The toolkit's own filter behind --command (written in the left convention, converted
    back by the harness) gives the built-in study's numbers run for run; a run whose program
    exits 3 is one line and the others still count."""
    cmd = parse_command(f"{PY} {ADAPTER} {{input}} {{output}}", timeout_s=120)
    monkeypatch.setenv("BYOF_FAIL_RUN", "1")
    ext = run_montecarlo(scenario, 3, "slam", workers=1, progress=False, external=cmd)
    own = run_montecarlo(scenario, 3, "slam", FilterConfig(), workers=1, progress=False)
    assert ext.mode == "external" and ext.n_runs == 2
    assert len(ext.failures) == 1 and re.fullmatch(r"run 1 \(seed \d+\): exit status 3: adapter: giving up on "
                                                   r"purpose", ext.failures[0]), ext.failures
    keep = [0, 2]
    np.testing.assert_array_equal(ext.seeds, own.seeds[keep])
    np.testing.assert_allclose(ext.pose_nees, own.pose_nees[keep], rtol=1e-7)
    np.testing.assert_allclose(ext.ate_position_m, own.ate_position_m[keep], rtol=1e-12)
    own_lm = own.landmark_nees[np.isin(own.landmark_run, keep)]
    np.testing.assert_allclose(ext.landmark_nees, own_lm, rtol=1e-7)
    np.testing.assert_allclose(ext.nis, own.nis[np.isin(own.nis_run, keep)], rtol=1e-12)
    assert ext.gate_probability == own.gate_probability


@pytest.mark.slow
def test_every_kind_of_failure_is_one_summary_line_and_the_rest_counts(scenario, tmp_path, capsys, monkeypatch):
    """Five runs of a plain-numpy filter: exit status with its last stderr line, timeout, a bad
    estimate, each one line naming the run; the two good runs are scored (errors, no covariance).
    The program is named relative to the directory the command is given in."""
    (tmp_path / "light.py").write_text(LIGHT)
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "mc.npz"
    code = main(["montecarlo", str(scenario), "--runs", "5", "--command", f"{PY} light.py {{input}} {{output}}",
                 "--timeout", "1", "--workers", "1", "-q", "-o", str(out)])
    stdout, stderr = capsys.readouterr()
    assert code == 0, stderr
    assert "Traceback" not in stdout + stderr
    assert "2 runs (3 more failed), mode external" in stdout
    lines = stdout.splitlines()
    start = next(i for i, s in enumerate(lines) if s.startswith("failed runs (3 of 5"))
    failed = lines[start + 1:]
    assert len(failed) == 3
    assert re.fullmatch(r"run 1 \(seed \d+\): exit status 1: light: cannot open calibration", failed[0])
    assert re.fullmatch(r"run 2 \(seed \d+\): timed out after 1 s \(killed\): \(no stderr\)", failed[1])
    assert re.match(r"run 3 \(seed \d+\): bad estimate: .*estimate\.npz: key 'world_T_imu': shape \(4, 4, 29\)",
                    failed[2])
    for q in ("pose", "position", "rotation"):
        assert re.search(rf"^{q}\s.*no covariance$", stdout, re.M)
    mc = load_montecarlo(out)
    assert mc.n_runs == 2 and len(mc.failures) == 3 and np.all(np.isfinite(mc.ate_position_m))
    assert np.all(np.isnan(mc.pose_nees))


@pytest.mark.slow
def test_docs_reference_writer_is_scored(scenario, tmp_path, capsys):
    """The 15-line numpy writer of docs/estimate-format.md, run by --command, is read and scored
    with NEES rows (its made-up covariance is not a consistent one, which the verdict says)."""
    writer = reference_writer(tmp_path)
    code = main(["montecarlo", str(scenario), "--runs", "2", "--command", f"{PY} {writer} {{input}} {{output}}",
                 "--workers", "1", "-q", "-o", str(tmp_path / "mc.npz")])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "failed runs" not in out
    assert re.search(r"^pose\s+6\s+2\s", out, re.M), out


@pytest.mark.slow
def test_a_served_program_is_started_once_and_again_after_it_fails(scenario, tmp_path, capsys, monkeypatch):
    """--serve: one program for the runs until it overruns the timeout (killed) or dies, then a
    fresh one; its error answer, the timeout and its death are one line each; nothing is left
    running after the study."""
    import os

    (tmp_path / "server.py").write_text(SERVER)
    monkeypatch.chdir(tmp_path)
    code = main(["montecarlo", str(scenario), "--runs", "6", "--command", f"{PY} server.py", "--serve",
                 "--timeout", "1", "--workers", "1", "-q", "-o", str(tmp_path / "mc.npz")])
    out, err = capsys.readouterr()
    assert code == 0, err
    failed = out.split("failed runs (3 of 6, left out of every number above):\n", 1)[1].splitlines()
    assert re.fullmatch(r"run 1 \(seed \d+\): the program answered 'error: run 1 is cursed'", failed[0])
    assert re.fullmatch(r"run 2 \(seed \d+\): timed out after 1 s \(killed\): \(no stderr\)", failed[1])
    assert re.fullmatch(r"run 3 \(seed \d+\): exit status 1 before answering: server: dying", failed[2])
    pid = dict(line.split() for line in (tmp_path / "pids.txt").read_text().splitlines())
    assert pid["0"] == pid["1"] == pid["2"] != pid["3"] != pid["4"] == pid["5"]
    for p in set(pid.values()):
        with pytest.raises(ProcessLookupError):
            os.kill(int(p), 0)


def test_a_program_failing_every_run_is_one_line_exit_2(scenario, tmp_path, capsys):
    code = main(["montecarlo", str(scenario), "--runs", "2", "--command",
                 f"{PY} -c \"import sys; sys.exit('boom')\" {{input}} {{output}}", "--workers", "1", "-q",
                 "-o", str(tmp_path / "mc.npz")])
    out, err = capsys.readouterr()
    assert code == 2 and out == "" and err.count("\n") == 1
    assert re.fullmatch(r"visslam montecarlo: error: all 2 runs failed; the first: run 0 \(seed \d+\): exit status 1: "
                        r"boom\n", err), err
    assert not (tmp_path / "mc.npz").exists()


@pytest.mark.parametrize("template,words", [
    ("{input} {output}", "first word must be the program"),
    (f"{PY} x.py {{output}}", "has no {input}"),
    (f"{PY} x.py {{input}}", "has no {output}"),
    ("no-such-program-here {input} {output}", "not found"),
    (f"{PY} server.py {{input}}", "a --serve program reads {input} from its stdin"),
    (f"{PY} 'unclosed {{input}} {{output}}", "closing quotation"),
])
def test_bad_command_templates_fail_before_any_run(template, words):
    with pytest.raises(ConfigError, match=re.escape(words)):
        parse_command(template, serve="--serve" in words)


@pytest.mark.parametrize("name", ["", "a/b.npz", "input.npz", ".."])
def test_output_name_must_be_a_plain_other_file_name(name):
    with pytest.raises(ConfigError, match="--output-name"):
        parse_command(f"{PY} x.py {{input}} {{output}}", output_name=name)


def test_timeout_must_be_positive():
    with pytest.raises(ConfigError, match="--timeout"):
        parse_command(f"{PY} x.py {{input}} {{output}}", timeout_s=0.0)


def test_command_options_are_checked(scenario, capsys):
    assert main(["montecarlo", str(scenario), "--runs", "1", "--mode", "slam", "--command",
                 f"{PY} x {{input}} {{output}}"]) == 2
    assert "one of --mode, --command" in capsys.readouterr().err
    assert main(["montecarlo", str(scenario), "--runs", "1"]) == 2
    assert "give --mode MODE" in capsys.readouterr().err
    assert main(["montecarlo", str(scenario), "--runs", "1", "--mode", "predict", "--timeout", "3"]) == 2
    assert "only with --command" in capsys.readouterr().err
    assert main(["montecarlo", str(scenario), "--runs", "1", "--mode", "predict", "--serve"]) == 2
    assert "--serve: only with --command" in capsys.readouterr().err


def test_braces_other_than_the_two_reach_the_program_as_typed():
    cmd = parse_command(f"{PY} -c 'print({{1: 2}})' {{input}} {{output}}")
    assert cmd.argv[2] == "print({1: 2})"
    assert parse_command(f"{PY} /some/where/myekf.py --fast {{input}} {{output}}").label == "myekf.py"


def tiny_dataset():
    from visslam.core.stereo import StereoCamera
    from visslam.io.dataset import Dataset, Observations

    n = 5
    obs = Observations.from_arrays(np.arange(2), np.arange(2), np.full((2, 4), 100.0), n, 2)
    cam = StereoCamera(np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]), 0.5, np.eye(4))
    return Dataset(np.arange(n) * 0.1, np.zeros((n, 3)), np.zeros((n, 3)), cam, obs)


def test_an_interrupted_study_stops_the_running_programs(tmp_path):
    """Workers ignore Ctrl-C and would wait for a hung program: stop_programs kills the process
    groups the running programs recorded, and a program started after it is killed at once."""
    import threading
    import time
    from dataclasses import replace

    from visslam.eval.external_filter import RunFailed, run_command, stop_programs

    registry = tmp_path / "registry"
    registry.mkdir()
    cmd = replace(parse_command("sh -c 'sleep 30' {input} {output}"), registry=str(registry))
    outcome: list[str] = []

    def run() -> None:
        try:
            run_command(cmd, tiny_dataset())
        except RunFailed as exc:
            outcome.append(str(exc))

    t0 = time.perf_counter()
    worker = threading.Thread(target=run)
    worker.start()
    while not any(p.name.isdigit() for p in registry.iterdir()):
        time.sleep(0.01)
        assert time.perf_counter() - t0 < 10
    assert stop_programs(registry) == 1
    worker.join(10)
    assert outcome == ["killed by signal SIGKILL: (no stderr)"]
    with pytest.raises(RunFailed, match="SIGKILL"):  # started after the stop: killed by its worker
        run_command(cmd, tiny_dataset())
    assert time.perf_counter() - t0 < 5
    assert [p.name for p in registry.iterdir()] == ["stop"]
