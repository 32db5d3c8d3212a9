"""Entry point ``visslam.generators: simgen`` so visslam can generate data without importing simgen."""

from __future__ import annotations

from simgen.generate import generate as _generate
from simgen.scenario import load_scenario
from visslam.io.dataset import Dataset


def generate(scenario_path: str, *, seed: int, map_seed: int | None = None) -> Dataset:
    """Load the scenario file and generate its dataset with ``seed`` (and ``map_seed``)."""
    return _generate(load_scenario(scenario_path, for_file=False), seed, map_seed=map_seed)


def validate(scenario_path: str) -> None:
    """Parse and check the scenario file without generating (raises ScenarioError, one line)."""
    load_scenario(scenario_path, for_file=False)  # the plugin's datasets stay in memory


# visslam looks for ``generate.validate`` to check a scenario before it starts any worker
generate.validate = validate  # type: ignore[attr-defined]
