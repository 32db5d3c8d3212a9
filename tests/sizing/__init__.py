"""How the fixed-seed statistical tests are sized: the table in docs/consistency.md.

For every statistical assertion of the suite: its statistic, the bound it is compared with,
the margin by which it holds and its verdict, with the test's own number of runs (or samples,
or seeds) and with twice as many. Run from the repository root (about 90 s with 2 workers):

    .venv/bin/python -m tests.sizing [--only TEXT] [--workers K]

Definitions (also in the docs):

- The bound is the acceptance region ``[lo, hi]`` of the check (one side may be infinite).
  Chi-square checks (NEES, NIS) say ``consistent`` inside, ``optimistic`` above and
  ``pessimistic`` below; other checks say ``inside``, ``above`` or ``below``.
- The margin is signed, in units of the width ``hi - lo`` (of ``|bound|`` when one side is
  infinite): how far the statistic can move before the asserted verdict changes. Checkpoint
  tests take it at the checkpoint that decides (the one closest to a bound for
  ``consistent``, the highest for ``optimistic``); a family of seeds at its worst member.
- Twice the runs: a Monte Carlo study with 2R runs extends the R-run study (run seeds are
  spawned from the scenario seed); synthetic tests draw twice the runs or samples from the
  same seed; single-dataset tests pool the test's seed with the next one; tests over several
  seeds (round-off) use twice the seeds; the preset calibration uses the next seed instead.

Modules: this one (measures, margins, the table), ``montecarlo``, ``synthetic``,
``datasets`` and ``numerics`` (the cases, one per assertion, grouped like the test files).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

FLAG_MARGIN = 0.05  # a margin under 5 % of the width is flagged, as is a verdict that changes at 2x

SIDES = {"consistent": "inside", "optimistic": "above", "pessimistic": "below",
         "inside": "inside", "above": "above", "below": "below", "outside": "outside"}


@dataclass(frozen=True)
class Measure:
    """One statistical assertion evaluated at one sample size.

    Attributes
    ----------
    n : runs, samples or seeds behind the statistic
    values : (K,) the statistic at each checkpoint or member (one value for pooled tests)
    lo, hi : acceptance region of the check
    chi_square : verdicts named consistent / optimistic / pessimistic
    hi_is_a_limit : ``hi`` only sets the width (a share cannot exceed 1), it cannot be crossed
    """

    n: int
    values: NDArray[np.float64]
    lo: float
    hi: float
    chi_square: bool = True
    hi_is_a_limit: bool = False

    @property
    def position(self) -> str:
        v = np.asarray(self.values)
        return "above" if np.any(v > self.hi) else "below" if np.any(v < self.lo) else "inside"

    @property
    def verdict(self) -> str:
        if not self.chi_square:
            return self.position
        return {"above": "optimistic", "below": "pessimistic", "inside": "consistent"}[self.position]


@dataclass(frozen=True)
class Case:
    """One row: ``measure(k)`` evaluates the assertion with k times the test's runs (k = 1, 2);
    a family (several seeds) returns one Measure per member."""

    test: str
    check: str
    asserted: str
    measure: Callable[[int], Measure | list[Measure]]


def margin(m: Measure, asserted: str) -> tuple[float, float]:
    """Signed margin (fraction of the width) of the asserted verdict, and the deciding value."""
    v, lo, hi = np.asarray(m.values, dtype=np.float64), m.lo, m.hi
    width = hi - lo if math.isfinite(lo) and math.isfinite(hi) else abs(hi if math.isfinite(hi) else lo)
    side = SIDES[asserted]
    if side == "inside":
        room = np.minimum(v - lo, np.inf if m.hi_is_a_limit else hi - v)
        i = int(np.argmin(room))
        return float(room[i] / width), float(v[i])
    if side == "above":
        i = int(np.argmax(v))
        return float((v[i] - hi) / width), float(v[i])
    if side == "below":  # one under lo and none over hi
        i = int(np.argmin(v))
        return float(min(lo - v[i], hi - v.max()) / width), float(v[i])
    i = int(np.argmax(np.maximum(lo - v, v - hi)))  # outside: a value out of the region
    return float(max(lo - v[i], v[i] - hi) / width), float(v[i])


def holds(m: Measure, asserted: str) -> bool:
    side = SIDES[asserted]
    return m.position != "inside" if side == "outside" else m.position == side


def from_check(c, chi_square: bool = True) -> Measure:
    """A Measure from a :class:`visslam.eval.consistency.ConsistencyCheck`."""
    return Measure(c.n, np.asarray(c.checkpoint_anees, dtype=np.float64), c.lo, c.hi, chi_square)


def chi2_sigma_measure(r: NDArray, sigma: float, p: float) -> Measure:
    """``mean((r / sigma)^2)`` against the region where its two-sided chi2(n) p-value exceeds p."""
    r = np.asarray(r, dtype=np.float64).ravel()
    lo, hi = chi2.ppf(p / 2, r.size) / r.size, chi2.ppf(1 - p / 2, r.size) / r.size
    return Measure(r.size, np.array([np.mean((r / sigma) ** 2)]), float(lo), float(hi), chi_square=False)


def threshold(n: int, value: float, lo: float = -np.inf, hi: float = np.inf, **kw) -> Measure:
    """A Measure of one value against a plain (not chi-square) region."""
    return Measure(n, np.array([value], dtype=np.float64), lo, hi, chi_square=False, **kw)


# --- the table ----------------------------------------------------------------------------------

def fmt(x: float) -> str:
    if not math.isfinite(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.4g}" if abs(x) >= 1e-3 or x == 0 else f"{x:.2e}"


def bound_text(m: Measure) -> str:
    if math.isfinite(m.lo) and math.isfinite(m.hi):
        return f"[{fmt(m.lo)}, {fmt(m.hi)}]"
    return f"<= {fmt(m.hi)}" if math.isfinite(m.hi) else f">= {fmt(m.lo)}"


def evaluate(case: Case) -> dict[str, str]:
    """The row of one case: N, statistic, bound, margin and verdict at 1x and 2x, and a flag."""
    row = {"test": case.test, "check": case.check, "asserted": case.asserted}
    flags = []
    for k in (1, 2):
        got = case.measure(k)
        members = got if isinstance(got, list) else [got]
        m = min(members, key=lambda x: margin(x, case.asserted)[0])
        n_ok = sum(holds(x, case.asserted) for x in members)
        mg, value = margin(m, case.asserted)
        row[f"n{k}"] = f"{m.n} x {len(members)}" if len(members) > 1 else str(m.n)
        row[f"stat{k}"], row[f"bound{k}"] = fmt(value), bound_text(m)
        row[f"margin{k}"] = f"{100 * mg:+.0f}%" if abs(mg) < 10 else ("> +1000%" if mg > 0 else "< -1000%")
        row[f"verdict{k}"] = m.verdict + (f" ({n_ok}/{len(members)} hold)" if len(members) > 1 else "")
        if n_ok < len(members):
            flags.append("FAILS" if k == 1 else "flips at 2x")
        elif k == 1 and mg < FLAG_MARGIN:
            flags.append("margin < 5%")
    row["flag"] = ", ".join(flags)
    return row


COLUMNS = [("test", "test"), ("check", "check"), ("asserted", "asserted"), ("n1", "N"), ("stat1", "statistic"),
           ("bound1", "bound"), ("margin1", "margin"), ("verdict1", "verdict"), ("n2", "2N"),
           ("stat2", "statistic"), ("bound2", "bound"), ("margin2", "margin"), ("verdict2", "verdict"),
           ("flag", "flag")]


def markdown(rows: list[dict[str, str]]) -> str:
    """The rows as a Markdown table; a test's name is shown on its first row only."""
    lines = ["| " + " | ".join(h for _, h in COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    previous = None
    for r in rows:
        cells = [r[key] for key, _ in COLUMNS]
        cells[0] = '"' if r["test"] == previous else f"`{r['test']}`"
        previous = r["test"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
