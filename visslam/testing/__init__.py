"""Test your own filter with the harness, in pytest and hypothesis (``docs/testing-your-filter.md``).

- :func:`check_consistency` (``filter_fn(dataset) -> Estimate``, a scenario, runs, alpha) ->
  :class:`ConsistencyResult`, whose ``str`` is the verdict table;
- :func:`assert_consistent`: the same, raising :class:`ConsistencyError` (an AssertionError)
  with the whole table in its message;
- :mod:`visslam.testing.strategies`: hypothesis strategies for small scenarios and datasets
  (imported on use: it needs the ``hypothesis`` package).
"""

from visslam.testing.consistency import (
                                         ConsistencyError,
                                         ConsistencyResult,
                                         assert_consistent,
                                         check_consistency,
                                         score_estimate,
)
from visslam.testing.scenario_files import ScenarioText, generate_dataset

__all__ = ["ConsistencyError", "ConsistencyResult", "ScenarioText", "assert_consistent", "check_consistency",
           "generate_dataset", "score_estimate"]
