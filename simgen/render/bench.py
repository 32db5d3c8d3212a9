"""``simgen bench-render``: rendering timed as a whole rendering runs (one renderer set up
once, consecutive pairs written to a folder), with CPU time and the machine's load."""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from simgen.render.sequence import RenderOptions, prepare, render_to_dir, renderer
from simgen.scenario import Scenario


def bench_render(scenario: Scenario, seed: int, options: RenderOptions, frames: tuple[int, int], pairs: int,
                 repeats: int, threads: int = 1) -> Iterator[str]:
    """Lines of a benchmark: one per run of ``pairs`` consecutive pairs (runs spread over
    ``frames``, half-open), then the median seconds per pair with the load average."""
    a, b = frames
    setup = prepare(scenario, seed, None, options)
    n = min(pairs, b - a)
    starts = np.linspace(a, b - n, repeats).round().astype(int)
    per_pair, gaps, cpu = [], [], []
    with renderer(setup, scenario, threads) as stereo:  # set up once, as for a whole rendering
        for i, k0 in enumerate(starts):
            with tempfile.TemporaryDirectory(prefix="simgen-bench-render-") as tmp:
                cpu0 = time.process_time()  # all threads of this process: the work, whatever the load
                stamps = [time.perf_counter()]
                render_to_dir(
                    scenario, Path(tmp), seed, frames=(int(k0), int(k0) + n), options=options, setup=setup,
                    stereo=stereo, progress=lambda _done: stamps.append(time.perf_counter()),
                )
                total = time.perf_counter() - stamps[0]  # includes the last frame's files and render.json
                cpu.append((time.process_time() - cpu0) / n)
            per_pair.append(total / n)
            gaps += np.diff(stamps).tolist()
            yield f"run {i + 1}: frames {k0}:{k0 + n}, {per_pair[-1]:.3f} s per pair (CPU {cpu[-1]:.3f} s)"
    c = scenario.camera
    load = os.getloadavg()
    yield (
        f"{c.width_px} x {c.height_px}, {setup.caster.engine}, {setup.scene.n_faces} triangles, "
        f"{threads} thread{'s' if threads > 1 else ''}: "
        f"median {statistics.median(per_pair):.3f} s per stereo pair incl. writing over {repeats} runs "
        f"of {n} pairs (median frame-to-frame {statistics.median(gaps):.3f} s, "
        f"CPU time {statistics.median(cpu):.3f} s per pair), "
        f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}, {os.cpu_count()} cores"
    )
