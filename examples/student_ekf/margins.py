"""How close the example's property test comes to changing its verdict (docs/testing-your-filter.md).

For each scenario the property test draws (the same three: hypothesis is derandomized), prints
every quantity's statistic, interval and margin with the test's runs and with twice the runs
(the first runs are the test's), for the student's filter and the broken copy. Margin: the
distance to the nearer bound in units of the interval width, signed so that positive means the
verdict shown holds (docs/consistency.md, "How the statistical tests are sized").

    PYTHONPATH=. python examples/student_ekf/margins.py
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hypothesis import Phase, given, settings  # noqa: E402

import ekf  # noqa: E402
import ekf_broken  # noqa: E402
from test_student_ekf import ALPHA, RANGES, RUNS, course_filter  # noqa: E402
from visslam.testing import check_consistency  # noqa: E402
from visslam.testing import strategies as vst  # noqa: E402


def drawn_scenarios():
    """The scenarios the property test draws (its settings, no filter run)."""
    seen = []

    @settings(max_examples=3, deadline=None, derandomize=True, database=None, phases=(Phase.generate,))
    @given(scenario=vst.scenarios(ranges=RANGES))
    def record(scenario):
        seen.append(scenario)
    record()
    return seen


def margin(c):
    width = c.hi - c.lo
    if c.verdict == "optimistic":
        return (c.anees - c.hi) / width
    if c.verdict == "pessimistic":
        return (c.lo - c.anees) / width
    return min(c.anees - c.lo, c.hi - c.anees) / width


def main():
    print("| filter | scenario | quantity | N | ANEES | interval | margin | verdict | 2N | ANEES | interval | margin | verdict |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for student in (ekf, ekf_broken):
        for scenario in drawn_scenarios():
            r1 = check_consistency(course_filter(student), scenario, runs=RUNS, alpha=ALPHA, label=student.__name__)
            r2 = check_consistency(course_filter(student), scenario, runs=2 * RUNS, alpha=ALPHA, label=student.__name__)
            by2 = {c.quantity: c for c in r2.checks}
            for c in r1.checks:
                d = by2[c.quantity]
                print(f"| {student.__name__} | {scenario.name} | {c.quantity} | {c.n} | {c.anees:.4g} | "
                      f"[{c.lo:.3f}, {c.hi:.3f}] | {100 * margin(c):+.0f}% | {c.verdict} | {d.n} | {d.anees:.4g} | "
                      f"[{d.lo:.3f}, {d.hi:.3f}] | {100 * margin(d):+.0f}% | {d.verdict} |")


if __name__ == "__main__":
    main()
