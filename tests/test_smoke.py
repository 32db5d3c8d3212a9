import numpy as np

from visslam.core import se3


def test_exp_of_zero_is_identity():
    assert np.array_equal(se3.exp(np.zeros(6)), np.eye(4))
