"""Today's filters reproduce the results stored before the filter-core redesign (issue 18).

Every variant x chart and the predict and mapping modes, on a short generated scenario and a
slice of the real ``03.npz``, against ``tests/data/golden/filter_golden.npz`` (written by
``python -m tests.golden_results --write`` with main's code). Bit-identical
(``np.array_equal``, NaN equal to NaN) unless a case is listed in ``REORDERED`` with the
reason its floating-point sums were deliberately reordered.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests import golden_results as G
from tests.conftest import REAL_DATA

# case -> relative tolerance, for cases whose sums the redesign reordered (say where and why)
REORDERED: dict[str, float] = {}


@pytest.fixture(scope="module")
def stored():
    with np.load(G.GOLDEN, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


@pytest.fixture(scope="module")
def datasets():
    return {}


CASES = G.all_cases(REAL_DATA if (REAL_DATA / "03.npz").is_file() else None)
ALL_NAMES = [n for n, _, _ in G.CASES] + [n for n, _, _ in G.REAL_CASES]


def compare(name: str, got: dict, stored: dict) -> list[str]:
    """Names of the fields that differ (or are missing on one side)."""
    want = {k.split("/", 1)[1]: v for k, v in stored.items() if k.startswith(name + "/")}
    bad = sorted(set(want) ^ set(got))
    rtol = REORDERED.get(name)
    for field in sorted(set(want) & set(got)):
        a, b = got[field], want[field]
        if rtol is None or a.dtype.kind != "f":
            same = a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
        else:
            same = a.shape == b.shape and np.allclose(a, b, rtol=rtol, atol=rtol * np.nanmax(np.abs(b), initial=0.0),
                                                      equal_nan=True)
        if not same:
            bad.append(field)
    return bad


@pytest.mark.parametrize("name", ALL_NAMES)
def test_filter_reproduces_the_stored_results(name, stored, datasets):
    if name not in CASES:
        pytest.skip(f"real course data not found in {REAL_DATA}")
    factory, mode, options = CASES[name]
    if factory not in datasets:
        datasets[factory] = factory()
    assert any(k.startswith(name + "/") for k in stored), f"{name} is not in {G.GOLDEN.name}: rewrite it"
    got = G.run_case(datasets[factory], mode, options)
    assert compare(name, got, stored) == []


def test_companion_comparison_catches_a_last_bit_change(stored):
    """The comparison is sensitive: one pose entry moved by one ulp is reported."""
    name = "slam_ekf_cartesian"
    got = {k.split("/", 1)[1]: v.copy() for k, v in stored.items() if k.startswith(name + "/")}
    got["world_T_imu"][-1, 0, 3] = np.nextafter(got["world_T_imu"][-1, 0, 3], np.inf)
    assert compare(name, got, stored) == ["world_T_imu"]
    del got["nis"]
    assert compare(name, got, stored) == ["nis", "world_T_imu"]


def test_golden_cases_exercise_the_gate_and_the_track_policy(stored):
    """The scenario is not trivial: the gate rejects, tracks split and end, NIS is recorded."""
    for name in ("slam_ekf_cartesian", "slam_inekf_inverse_depth"):
        assert stored[f"{name}/n_rejected"].sum() > 0 and stored[f"{name}/n_split"].sum() > 0
        assert stored[f"{name}/nis"].size > 1000
