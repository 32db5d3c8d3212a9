"""Checks of a dataset from the data alone (the ``visslam doctor`` command)."""
