"""Sizing cases of the fixed-seed tests of numerics and plots: the covariance forms under
round-off (tests/test_filter_update.py) and the error envelopes (tests/test_eval_plots.py)."""

from __future__ import annotations

import numpy as np

from tests.sizing import Case, Measure, threshold


def cases() -> list[Case]:
    from tests import test_eval_plots as EP
    from tests import test_filter_update as U

    def envelopes(k: int) -> Measure:
        dp, dw, sig_p, sig_w, _ = EP.sampled_errors_and_envelopes(k * EP.ENVELOPE_SAMPLES)
        rel = np.r_[dp.std(axis=0) / sig_p, dw.std(axis=0) / sig_w] - 1.0
        return Measure(dp.shape[0], rel, -0.03, 0.03, chi_square=False)

    bound = U.round_off_bound(6 + 3 * U.N_LANDMARKS)

    def worst_ratios(k: int, update) -> np.ndarray:
        seeds = range(k * len(U.ROUND_OFF_SEEDS))  # the test's seeds first
        return np.array([min(U.round_off_sequence(update, s)) for s in seeds])

    def joseph(k: int) -> Measure:
        w = worst_ratios(k, U.joseph_update)
        return threshold(w.size, w.min(), lo=bound)

    def short(k: int) -> Measure:
        w = worst_ratios(k, U.short_form_update)
        return threshold(w.size, np.mean(w < bound), 0.5, 1.0, hi_is_a_limit=True)

    return [
        Case("test_error_envelopes_match_the_spread_of_sampled_errors", "std / envelope - 1, 6 axes", "inside",
             envelopes),
        Case("test_joseph_form_stays_positive_semidefinite_to_round_off_under_a_vague_prior_and_precise_pixels",
             "worst lambda_min / lambda_max of the seeds", "inside", joseph),
        Case("test_companion_the_short_form_loses_positive_semidefiniteness_on_the_same_updates",
             "share of seeds below the round-off bound", "inside", short),
    ]
