"""The gate threshold is the chi-square quantile the docs promise (4 dof)."""

from __future__ import annotations

import pytest
from scipy.stats import chi2

from visslam.errors import ConfigError
from visslam.filter.config import FilterConfig


@pytest.mark.parametrize("p", [0.5, 0.9, 0.99, 0.999, 0.999999])
def test_gate_threshold_is_chi2_quantile(p):
    assert FilterConfig(gate_probability=p).gate_threshold == pytest.approx(chi2.ppf(p, 4), rel=1e-12)


def test_gate_probability_one_disables_the_gate():
    assert FilterConfig(gate_probability=1.0).gate_threshold == float("inf")


@pytest.mark.parametrize("p", [0.0, -0.1, 1.5])
def test_gate_probability_out_of_range_is_an_error(p):
    with pytest.raises(ConfigError, match="gate_probability"):
        FilterConfig(gate_probability=p)
