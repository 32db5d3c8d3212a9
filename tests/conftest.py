"""Shared test fixtures: where the real course files are (skip when absent); the working-tree
guard (``worktree_guard``: the suite fails when a test wrote into the checkout)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings
# the guard's hooks, registered by being names of this conftest
from worktree_guard import pytest_sessionfinish, pytest_sessionstart, pytest_terminal_summary  # noqa: F401

REPO = Path(__file__).resolve().parents[1]
# beside the repository; VISSLAM_REAL_DATA names another folder (e.g. from a git worktree)
REAL_DATA = Path(os.environ.get("VISSLAM_REAL_DATA", REPO.parent / "shared" / "data" / "real"))

settings.register_profile(
    "project", max_examples=60, deadline=None, derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("project")


@pytest.fixture(scope="session")
def real_data_dir() -> Path:
    if not (REAL_DATA / "03.npz").is_file():
        pytest.skip(f"real course data not found in {REAL_DATA}")
    return REAL_DATA


@pytest.fixture(scope="session")
def real_doctor_report(real_data_dir):
    """``report(name)``: every doctor check (``examine``, defaults) on a real course file, once per
    session; test_doctor_checks and test_simgen_twin read the same report of 0027.npz."""
    from visslam.diagnostics.doctor import examine
    from visslam.io.npz import load_dataset

    reports = {}

    def report(name: str):
        if name not in reports:
            reports[name] = examine(load_dataset(real_data_dir / name))
        return reports[name]

    return report
