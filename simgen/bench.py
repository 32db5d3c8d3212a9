"""``simgen bench``: generation (and writing) timed over repeats, with CPU time, peak
memory and the machine's load, so figures from a shared machine can be judged."""

from __future__ import annotations

import os
import resource
import statistics
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from simgen.generate import generate
from simgen.limits import DENSE_MAX_FRAMES
from simgen.scenario import Scenario, override
from visslam.io.npz import save_dataset


def bench_scenario(scenario: Scenario, frames: int | None, layout: str | None) -> Scenario:
    """``scenario`` with ``frames`` frames and the ``layout`` to write (default: its own,
    or sparse beyond the dense maximum, since the dense file grows as N^2)."""
    chosen = layout or scenario.output.layout
    changes: dict[str, object] = {"output__layout": chosen}
    if frames is not None:
        if frames > DENSE_MAX_FRAMES and layout is None:
            changes["output__layout"] = "sparse"
        changes["trajectory__n_frames"] = frames
    return override(scenario, **changes)


def bench(scenario: Scenario, repeat: int, seed: int | None, write: bool) -> Iterator[str]:
    """Lines of a benchmark: one per run, then the medians, peak RSS and load average."""
    times, cpus, writes = [], [], []
    layout = scenario.output.layout
    for i in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        d = generate(scenario, seed)
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)  # less sensitive than wall time to a shared machine
        line = f"run {i + 1}: generate {times[-1]:.2f} s (cpu {cpus[-1]:.2f} s)"
        if write:
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                out = save_dataset(d, Path(tmp) / "bench.npz", layout=layout)  # type: ignore[arg-type]
                writes.append(time.perf_counter() - t0)
                line += f", write {writes[-1]:.2f} s ({layout}, {out.stat().st_size / 1e6:.0f} MB)"
        yield f"{line} ({d.n_frames} frames, {d.n_landmarks} columns, {len(d.observations)} observations)"
        del d
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    wrote = f", write {statistics.median(writes):.2f} s" if writes else ""
    yield (
        f"median generate {statistics.median(times):.2f} s (cpu {statistics.median(cpus):.2f} s){wrote} "
        f"over {repeat} runs, peak RSS {peak_mb:.0f} MB, "
        f"load average {os.getloadavg()[0]:.2f} ({os.cpu_count()} cores)"
    )
