"""The worked example of docs/testing-your-filter.md, run by the project's suite: a student's EKF
(examples/student_ekf/ekf.py) passes its property-based consistency test, and the broken copy
(ekf_broken.py, one sign in F) fails it with the verdict table in the message."""

import sys
from pathlib import Path

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "student_ekf"
sys.path.insert(0, str(EXAMPLE))  # the example imports its siblings as a student's project would

from test_student_ekf import (test_student_ekf_is_consistent_on_drawn_scenarios,  # noqa: E402,F401
                              test_the_same_property_catches_the_broken_copy)


def test_the_broken_copy_differs_from_the_filter_in_one_code_line():
    """The demo means something only while ekf_broken.py is ekf.py with one bug."""
    def code(name):
        return [ln for ln in (EXAMPLE / name).read_text().splitlines()[1:]]
    a, b = code("ekf.py"), code("ekf_broken.py")
    assert len(a) == len(b)
    differ = [(x, y) for x, y in zip(a, b) if x != y]
    assert len(differ) == 1 and "expm(-tau * curly_hat(u))" in differ[0][0]
