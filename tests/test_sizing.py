"""The sizing table's helper (python -m tests.sizing): its margins mean what the docs say, and
every row names a test that exists (a renamed test would leave a stale row)."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest

TESTS = Path(__file__).resolve().parent
if str(TESTS.parent) not in sys.path:  # `tests.sizing` is imported as from the repository root
    sys.path.insert(0, str(TESTS.parent))

from tests.sizing import Measure, holds, margin
from tests.sizing import __main__ as sizing_main


def chi(values, lo=2.0, hi=4.0) -> Measure:
    return Measure(1, np.asarray(values, dtype=float), lo, hi)


@pytest.mark.parametrize("values,asserted,expected", [
    ([3.0], "consistent", 0.5),  # centre: half the width to either bound
    ([2.5, 3.8], "consistent", 0.1),  # the checkpoint closest to a bound decides
    ([4.5], "consistent", -0.25),  # already out: negative
    ([3.0, 5.0], "optimistic", 0.5),  # the highest checkpoint decides
    ([3.0, 3.5], "optimistic", -0.25),
    ([1.0, 3.0], "pessimistic", 0.5),
    ([1.0, 4.5], "pessimistic", -0.25),  # a checkpoint above makes it optimistic instead
])
def test_margin_is_a_signed_fraction_of_the_interval_width(values, asserted, expected):
    m = chi(values)
    assert margin(m, asserted)[0] == pytest.approx(expected)
    assert holds(m, asserted) == (expected > 0)


def test_one_sided_margins_are_relative_to_the_bound():
    assert margin(Measure(1, np.array([0.25]), -np.inf, 0.5, False), "inside")[0] == pytest.approx(0.5)
    assert margin(Measure(1, np.array([0.75]), -np.inf, 0.5, False), "outside")[0] == pytest.approx(0.5)
    share = Measure(1, np.array([1.0]), 0.5, 1.0, False, hi_is_a_limit=True)
    assert margin(share, "inside")[0] == pytest.approx(1.0)  # a share of 1 cannot cross its upper end


@pytest.mark.slow
def test_every_row_names_an_existing_test():
    defined = {m for f in TESTS.glob("test_*.py") for m in re.findall(r"^def (test_\w+)\(", f.read_text(), re.MULTILINE)}
    names = {case.test for group in sizing_main.GROUPS for case in group()}
    current = {re.sub(r"\[.*\]$", "", n) for n in names if not n.startswith("(replaced)")}
    assert len(current) >= 25  # every group of the table is there
    assert current <= defined, sorted(current - defined)
