"""Sizing cases of the velocity-frame doctor on simgen's hilly drive (tests/test_velocity_frame.py):
a family of seeds, twice the seeds for the 2N column. The verdict "level" needs the slope's 99 %
interval inside [0.5, 1.5] ("body": inside [-0.5, 0.5]) and the gyro/vision pitch agreement at
least 0.5; both are rows (the shared-signal t test behind the agreement is not shown)."""

from __future__ import annotations

import functools

import numpy as np

from tests.sizing import Case, Measure, threshold


@functools.cache
def report(seed: int, frame: str):
    from simgen.generate import generate
    from simgen.scenario import load_scenario, override
    from tests import test_velocity_frame as T
    from visslam.diagnostics.velocity_frame import diagnose

    sc = load_scenario(T.HILLS)
    return diagnose(generate(sc if frame == "level" else override(sc, imu__velocity_frame=frame), seed=seed))


def cases() -> list[Case]:
    from tests import test_velocity_frame as T

    test = "test_doctor_finds_level_velocities_on_hills_and_body_ones_too"
    n = len(T.DOCTOR_SEEDS)

    def seeds(k: int) -> list[int]:
        return [T.DOCTOR_SEEDS[0] + i for i in range(k * n)]

    def interval(k: int, frame: str, lo: float, hi: float) -> list[Measure]:
        return [Measure(1, np.array([r.slope_low, r.slope_high]), lo, hi, chi_square=False)
                for r in (report(s, frame) for s in seeds(k))]

    def agreement(k: int, frame: str) -> list[Measure]:
        return [threshold(1, report(s, frame).agreement, lo=0.5, hi=1.0, hi_is_a_limit=True) for s in seeds(k)]

    return [Case(test, f"slope 99% interval, level file, {n} seeds", "inside",
                 lambda k: interval(k, "level", 0.5, 1.5)),
            Case(test, f"gyro/vision agreement, level file, {n} seeds", "inside", lambda k: agreement(k, "level")),
            Case(test, f"slope 99% interval, body file, {n} seeds", "inside",
                 lambda k: interval(k, "body", -0.5, 0.5)),
            Case(test, f"gyro/vision agreement, body file, {n} seeds", "inside", lambda k: agreement(k, "body"))]
