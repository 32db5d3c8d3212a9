"""``python -m tests.sizing``: print the sizing table (Markdown) of the fixed-seed statistical tests."""

from __future__ import annotations

import argparse
import sys
import time
import warnings

import numpy as np

from tests.sizing import (FLAG_MARGIN, datasets, doctor, evaluate, markdown, montecarlo, numerics, synthetic,
                          velocity_frame_doctor)

GROUPS = (montecarlo.cases, montecarlo.replaced_cases, montecarlo.velocity_frame_cases, synthetic.cases,
          synthetic.single_run_cases, datasets.loop_cases, datasets.accuracy_cases, datasets.simgen_cases,
          datasets.preset_cases, velocity_frame_doctor.cases, numerics.cases, doctor.cases)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.sizing", description=__doc__)
    parser.add_argument("--only", default="", help="rows whose test name contains this text")
    parser.add_argument("--workers", type=int, default=1,
                        help="processes for the Monte Carlo studies that need no monkeypatch (same results)")
    args = parser.parse_args(argv)
    montecarlo.WORKERS = args.workers
    np.seterr(all="ignore")
    warnings.simplefilter("ignore", RuntimeWarning)
    t0 = time.perf_counter()
    rows = []
    for group in GROUPS:
        for case in group():
            if args.only in case.test:
                rows.append(evaluate(case))
                print(f"{time.perf_counter() - t0:7.1f} s  {case.test}: {case.check}", file=sys.stderr)
    print(markdown(rows))
    flagged = sum(bool(r["flag"]) for r in rows)
    print(f"\n{len(rows)} checks, {flagged} flagged (margin under {100 * FLAG_MARGIN:.0f}% of the width, or a "
          f"verdict that changes with twice the runs); {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
