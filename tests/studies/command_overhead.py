"""``python -m tests.studies.command_overhead [SCENARIO.toml] --runs R --filter-s 1.0``

The per-run overhead of ``visslam montecarlo --command`` (write the run's course npz, start the
user's program, let it read the npz and write its estimate npz, read and check that) against the
same filter called in this process as a plugin (given the Dataset, returning an Estimate),
for a filter that takes ``--filter-s`` seconds of its own (it sleeps the rest of that time
after a dead-reckoning pass, so it does not load the shared cores).

Both studies are run in turn on the same seeds (plugin, command, plugin, command, ... one run
each, as farm-bench pairs its commands), one worker; it prints the median wall and CPU time per
run (generation, filter, scoring) of the plugin, of the same filter as a plain numpy script
(``python``), the same kept running (``python --serve``: started once, one run per stdin line;
its start-up is paid once, in the first run), and as a compiled program (``c++``, ``command_overhead_filter.cpp``, when g++ is
there), with the overhead against the plugin; the goal is at most 15 % per run. Not part of
the test suite (tens of seconds).
"""

from __future__ import annotations

import argparse
import inspect
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from visslam.io.dataset import Dataset
from visslam.io.estimate import Estimate

DEFAULT_SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "loop_small.toml"
FILTER_S = 1.0  # the filter's own time (module level: the plugin reads it; set by --filter-s)


def dead_reckoning(t: np.ndarray, v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(4, 4, N) first-order dead reckoning, as the command's script computes it."""
    T = np.tile(np.eye(4)[:, :, None], (1, 1, t.size))
    for k in range(t.size - 1):
        tau, (a, b, c) = t[k + 1] - t[k], w[:, k]
        step = np.eye(4) + tau * np.array([[0, -c, b, v[0, k]], [c, 0, -a, v[1, k]], [-b, a, 0, v[2, k]], [0, 0, 0, 0]])
        T[:, :, k + 1] = T[:, :, k] @ step
        U, _, Vt = np.linalg.svd(T[:3, :3, k + 1])
        T[:3, :3, k + 1] = U @ Vt
    return T


def one_second_filter(dataset: Dataset) -> Estimate:
    """The plugin: dead reckoning, a growing covariance, then sleep to FILTER_S in all."""
    t0 = time.perf_counter()
    t = dataset.timestamps_s
    T = dead_reckoning(t, dataset.linear_velocity_imu.T, dataset.angular_velocity_imu.T)
    P = np.arange(1, t.size + 1) * 1e-3 * np.eye(6)[:, :, None]
    time.sleep(max(0.0, FILTER_S - (time.perf_counter() - t0)))
    return Estimate(t, T, P)


# The command: the same filter as a plain numpy script (the user's side of the interface): the
# plugin's dead_reckoning (its source, one copy) and the run from an input to an output npz.
FILTER = "import sys, time\nimport numpy as np\n\n" + inspect.getsource(dead_reckoning) + '''

def run(inp, out):
    t0 = time.perf_counter()  # reading the input is the filter's work too (not numpy's import)
    d = np.load(inp)
    t = d["time_stamps"].ravel()
    T = dead_reckoning(t, d["linear_velocity"], d["angular_velocity"])
    P = np.arange(1, t.size + 1) * 1e-3 * np.eye(6)[:, :, None]
    time.sleep(max(0.0, FILTER_S - (time.perf_counter() - t0)))
    np.savez(out, time_stamps=t, world_T_imu=T, pose_covariance=P)
'''
SCRIPT = FILTER + "\nrun(sys.argv[1], sys.argv[2])\n"
# The same as a --serve program: started once, one run per stdin line.
SERVER = FILTER + '''
for line in sys.stdin:
    run(*line.split("\\t")[:2])
    print("ok", flush=True)
'''


def _cpu_s() -> float:
    """CPU seconds of this process, of its finished children, and of the --serve programs still
    running (which getrusage counts only once they are reaped)."""
    from visslam.eval.external_filter import _SERVERS

    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    running = 0.0
    for s in _SERVERS.values():
        try:
            fields = Path(f"/proc/{s.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
            running += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime
        except (OSError, IndexError, ValueError):
            pass
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime + running


def _compile(tmp: Path) -> Path | None:
    """The C++ filter built with g++ -O2, or None without a compiler."""
    gxx = shutil.which("g++")
    if gxx is None:
        return None
    exe = tmp / "filter"
    subprocess.run([gxx, "-O2", "-o", str(exe), str(Path(__file__).with_name("command_overhead_filter.cpp"))],
                   check=True)
    return exe


def main(argv: list[str] | None = None) -> int:
    global FILTER_S
    from visslam.eval.external_filter import PluginFilter, parse_command
    from visslam.eval.montecarlo import EXTERNAL_MODE, RunOutcome, RunTask, run_seeds, scenario_seed, simulate_and_filter
    from visslam.filter.config import FilterConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[1])
    ap.add_argument("scenario", nargs="?", type=Path, default=DEFAULT_SCENARIO)
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--filter-s", type=float, default=1.0)
    args = ap.parse_args(argv)
    FILTER_S = args.filter_s
    seed0 = scenario_seed(args.scenario)
    with tempfile.TemporaryDirectory(prefix="command-overhead-") as tmp:
        script = Path(tmp) / "filter.py"
        script.write_text(SCRIPT.replace("FILTER_S", repr(args.filter_s)))
        server = Path(tmp) / "server.py"
        server.write_text(SERVER.replace("FILTER_S", repr(args.filter_s)))
        filters = {"plugin": PluginFilter(f"{__name__}:one_second_filter"),
                   "python": parse_command(f"{sys.executable} {script} {{input}} {{output}}"),
                   "python --serve": parse_command(f"{sys.executable} {server}", serve=True)}
        exe = _compile(Path(tmp))
        if exe is not None:
            filters["c++"] = parse_command(f"{exe} {{input}} {{output}} {args.filter_s!r}", output_name="estimate.txt")
        wall: dict[str, list[float]] = {k: [] for k in filters}
        cpu: dict[str, list[float]] = {k: [] for k in filters}
        # one run of each in turn (the worker's whole job: generate, filter, score): all see the
        # same machine load, as farm-bench pairs its commands
        for i, seed in enumerate(run_seeds(seed0, args.runs)):
            for name, flt in filters.items():
                task = RunTask(i, str(args.scenario), seed, seed0, EXTERNAL_MODE, FilterConfig(), external=flt)
                c0 = _cpu_s()
                out = simulate_and_filter(task)
                cpu[name].append(_cpu_s() - c0)
                assert isinstance(out, RunOutcome), out
                wall[name].append(out.total_time_s)
                frames = out.timestamps_s.size
        from visslam.eval.external_filter import stop_servers

        stop_servers()
    load = os.getloadavg()[0]
    print(f"{args.scenario.name}: {frames} frames; filter {args.filter_s:g} s (sleeping); {args.runs} runs each, "
          f"in turn, one worker; load average {load:.1f} on {os.cpu_count()} cores")
    print(f"{'filter':<15} {'wall/run [s]':>13} {'overhead':>9} {'cpu/run [s]':>12} {'cpu overhead':>13}")
    w0, c0 = statistics.median(wall["plugin"]), statistics.median(cpu["plugin"])
    for name in filters:
        ratios = [(a - b) / b for a, b in zip(wall[name], wall["plugin"])]  # pair by pair
        w, c = statistics.median(wall[name]), statistics.median(cpu[name])
        # cpu overhead relative to a run whose filter computes for FILTER_S instead of sleeping
        cpu_over = (c - c0) / (c0 + args.filter_s)
        print(f"{name:<15} {w:>13.3f} {100 * statistics.median(ratios):>8.1f}% {c:>12.3f} {100 * cpu_over:>12.1f}%")
    print("overhead: median over runs of (command - plugin) / plugin wall time, paired run by run; cpu overhead: "
          "(command - plugin) cpu / (plugin cpu + the filter's own seconds); goal <= 15 % per run")
    return 0


if __name__ == "__main__":
    sys.exit(main())
