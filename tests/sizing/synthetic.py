"""Sizing cases of the tests on synthetic errors: tests/test_consistency_stats.py and the
single-run verdicts of tests/test_eval_cli.py."""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np

from tests.sizing import Case, Measure, from_check, threshold


def cases() -> list[Case]:
    from tests import test_consistency_stats as T
    from visslam.eval import consistency as C

    out = [Case("test_matched_errors_are_consistent", f"{b} ANEES, {len(T.MATCHED_SEEDS)} seeds", "consistent",
                lambda k, b=b: [from_check(T.matched_check(s, b, k * T.POSE_RUNS)) for s in T.MATCHED_SEEDS])
           for b in ("pose", "position", "rotation")]
    out += [Case(f"test_mis_claimed_covariance_is_caught[{t}-{c}]", "pose ANEES", expected,
                 lambda k, t=t, c=c: from_check(T.mis_claimed_check(t, c, k * T.POSE_RUNS)))
            for t, c, expected in T.MIS_CLAIMED]
    claims = [("P", "consistent"), ("0.1 P", "optimistic"), ("10 P", "pessimistic")]
    for i, (claim, expected) in enumerate(claims):
        out.append(Case("test_landmark_pooled_verdicts", f"landmark ANEES, claimed {claim}, "
                        f"{len(T.LANDMARK_SEEDS)} seeds", expected,
                        lambda k, i=i: [from_check(T.landmark_checks(s, k * T.LANDMARKS)[i])
                                        for s in T.LANDMARK_SEEDS]))
    for i, (what, expected) in enumerate([("gate ignored", "pessimistic"), ("gate-aware", "consistent"),
                                          ("x3, gate-aware", "optimistic")]):
        out.append(Case("test_gated_nis_is_not_called_pessimistic", f"NIS mean, {what}", expected,
                        lambda k, i=i: from_check(T.gated_nis_checks(k * T.NIS_SAMPLES)[i])))

    def tail(k: int, which: str) -> Measure:
        x, wild = T.tail_samples(k * T.TAIL_SAMPLES)
        if which == "chi2":
            return threshold(x.size, C.tail_fraction(x, 3), 0.008, 0.012)
        if which == "wild mean":
            return from_check(C.pooled_test(wild, 3, "landmark"))
        if which == "wild tail":
            return threshold(x.size, C.pooled_test(wild, 3, "landmark").tail_fraction, hi=0.015)
        tail10 = C.pooled_test(10 * x, 3, "landmark").tail_fraction
        return threshold(x.size, tail10, 0.5, 1.0, hi_is_a_limit=True)

    test = "test_tail_fraction_separates_wild_values_from_an_overconfident_bulk"
    out += [Case(test, "tail share of chi2(3)", "inside", lambda k: tail(k, "chi2")),
            Case(test, "ANEES with 0.2 % wild values", "optimistic", lambda k: tail(k, "wild mean")),
            Case(test, "tail share with 0.2 % wild values", "inside", lambda k: tail(k, "wild tail")),
            Case(test, "tail share of 10 x chi2(3)", "inside", lambda k: tail(k, "10x"))]
    return out


def single_run_cases() -> list[Case]:
    """``visslam eval`` verdicts of one synthetic run; twice the runs is a second run from the same rng."""
    from tests import test_eval_cli as T
    from visslam.eval import consistency as C
    from visslam.eval.run_eval import evaluate_run

    @functools.cache
    def runs(scale: float, k: int):
        rng = np.random.default_rng(11)
        ds = T._truth(rng)
        results = [T._result(rng, ds.ground_truth, scale) for _ in range(k)]  # the test's run first
        return [evaluate_run(r, ds.ground_truth) for r in results], np.concatenate([r.nis for r in results])

    def measure(k: int, scale: float, quantity: str, not_optimistic: bool = False) -> Measure:
        evs, nis = runs(scale, k)
        if k == 1:
            c = {c.quantity: c for c in evs[0].checks}[quantity]
        elif quantity == "pose":
            c = C.checkpoint_test(np.stack([e.pose_nees["pose"] for e in evs]), 6, "pose")
        elif quantity == "landmark":
            c = C.pooled_test(np.concatenate([e.landmark_nees for e in evs]), 3, "landmark")
        else:
            c = C.pooled_test(nis, 4, "nis")
        m = from_check(c)
        return replace(m, lo=-np.inf, chi_square=False) if not_optimistic else m

    out = []
    for scale, expected in ((1.0, "consistent"), (0.1, "optimistic"), (10.0, "pessimistic")):
        test = f"test_single_run_verdicts[{scale}-{expected}]"
        out.append(Case(test, "landmark ANEES", expected, lambda k, s=scale: measure(k, s, "landmark")))
        out.append(Case(test, "NIS mean", "consistent", lambda k, s=scale: measure(k, s, "nis")))
        if expected == "pessimistic":  # the test asserts only "not optimistic" for the pose here
            out.append(Case(test, "pose NEES, not optimistic", "inside",
                            lambda k, s=scale: measure(k, s, "pose", not_optimistic=True)))
        else:
            out.append(Case(test, "pose NEES", expected, lambda k, s=scale: measure(k, s, "pose")))
    return out
