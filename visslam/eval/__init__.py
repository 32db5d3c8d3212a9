"""Evaluation against ground truth: error metrics, consistency statistics, Monte Carlo."""
