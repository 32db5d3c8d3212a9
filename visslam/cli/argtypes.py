"""Argument types shared by the commands: each turns bad text into argparse's one-line error."""

from __future__ import annotations

import argparse
import os
import re
from pathlib import Path

from visslam.errors import ConfigError


def _parse(text: str, convert: type, what: str) -> int | float:
    try:
        return convert(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None


def positive_int(text: str) -> int:
    """An integer >= 1."""
    v = _parse(text, int, "an integer")
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def nonnegative_int(text: str) -> int:
    """An integer >= 0."""
    v = _parse(text, int, "an integer")
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {v}")
    return v


def positive_float(text: str) -> float:
    """A finite number > 0."""
    v = _parse(text, float, "a number")
    if not 0 < v < float("inf"):
        raise argparse.ArgumentTypeError(f"must be > 0, got {v}")
    return v


def probability(text: str) -> float:
    """A significance level or probability strictly between 0 and 1."""
    v = positive_float(text)
    if v >= 1:
        raise argparse.ArgumentTypeError(f"must be in (0, 1), got {v}")
    return v


def floats(text: str) -> list[float]:
    """One number or comma-separated numbers."""
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or comma-separated numbers, got {text!r}") from None


def positive_floats(text: str) -> tuple[float, ...]:
    """Comma-separated numbers, each > 0 (e.g. segment lengths in metres)."""
    values = tuple(floats(text))
    if not values or min(values) <= 0:
        raise argparse.ArgumentTypeError(f"values must be > 0, got {text!r}")
    return values


def nonnegative_float(text: str) -> float:
    """A finite number >= 0."""
    v = _parse(text, float, "a number")
    if not 0 <= v < float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {v}")
    return v


def unit_interval(text: str) -> float:
    """A number in (0, 1] (e.g. a gate probability, where 1 = no gate)."""
    v = positive_float(text)
    if v > 1:
        raise argparse.ArgumentTypeError(f"must be in (0, 1], got {v}")
    return v


def path(text: str) -> Path:
    """A file or folder name: not empty (an empty name would silently mean the current folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"expected a file or folder name, got {text!r}")
    return Path(text)


# x100 in covariance = x10 in sigma keeps any scenario's noise within the filter's maxima;
# x1e-6 = x1e-3 in sigma keeps it above the smallest non-zero sigma
NOISE_SCALE_RANGE = (1e-6, 100.0)


def noise_scale(text: str) -> float:
    """A covariance scale in [1e-6, 100] for ``montecarlo --scale-w/--scale-v``."""
    v = positive_float(text)
    lo, hi = NOISE_SCALE_RANGE
    if not lo <= v <= hi:
        raise argparse.ArgumentTypeError(f"must be in [{lo:g}, {hi:g}], got {v:g}")
    return v


def check_can_create(folder: Path, flag: str) -> None:
    """Raise a one-line ConfigError naming ``flag`` when ``folder`` is not a folder that exists
    or could be created and written; creates nothing (so a failed command leaves nothing behind)."""
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"{flag} {folder}: exists and is not a directory")
    base = folder.resolve()
    while not base.exists():
        base = base.parent
    if not base.is_dir():
        raise ConfigError(f"{flag} {folder}: cannot write there ({base} is not a directory)")
    if not os.access(base, os.W_OK | os.X_OK):
        raise ConfigError(f"{flag} {folder}: cannot write there (no permission to write in {base})")


def check_single_values(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Refuse ``--flag=--`` in one line: Python 3.11's argparse drops the ``--`` and stores an
    empty list without calling the option's type, so the command would get a list for a name."""
    sub = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
    command = getattr(args, "command", None)
    sub_parser = sub.choices.get(command) if sub is not None and command else parser
    for action in sub_parser._actions:
        if action.option_strings and action.nargs is None and getattr(args, action.dest, None) == []:
            sub_parser.error(f"argument {'/'.join(action.option_strings)}: expected one value")


SIGNIFICANCE_MIN = 1e-12  # below this the chi-square bounds are no longer finite numbers


def significance(text: str) -> float:
    """A significance level alpha in [1e-12, 1)."""
    v = probability(text)
    if v < SIGNIFICANCE_MIN:
        raise argparse.ArgumentTypeError(f"must be in [{SIGNIFICANCE_MIN:g}, 1), got {v:g}")
    return v


_FRAME_RANGE = re.compile(r"^\s*(-?\d*)\s*:\s*(-?\d*)\s*$")


def split_frame_range(text: str) -> tuple[int | None, int | None]:
    """The ends of ``A:B`` (either may be omitted: None); ValueError when ``text`` is not of that form.
    Bounds are the caller's (they depend on the file or scenario)."""
    m = _FRAME_RANGE.match(text)
    if not m:
        raise ValueError(f"expected A:B (a half-open range of frame numbers, e.g. 0:100), got {text!r}")
    a, b = m.groups()
    return (int(a) if a else None), (int(b) if b else None)


def frame_range(text: str) -> tuple[int, int | None]:
    """``A:B`` (half-open, 0-based), ``A:`` to the end, ``:B`` from the start."""
    try:
        start, stop = split_frame_range(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    start = 0 if start is None else start
    if start < 0 or (stop is not None and stop <= start):
        raise argparse.ArgumentTypeError(f"expected A:B with 0 <= A < B, got {text!r}")
    return start, stop


class Renamed(tuple):
    """The choices of an option, which also admits (but never lists) the old names of renamed
    choices, so that :class:`RefuseRenamed` can refuse them with a hint instead of argparse's
    "invalid choice" and its usage text."""

    def __new__(cls, names, renamed):
        out = super().__new__(cls, names)
        out.renamed = dict(renamed)
        return out

    def __contains__(self, value: object) -> bool:
        return super().__contains__(value) or value in self.renamed


class RefuseRenamed(argparse.Action):
    """Store a choice; an old name (``Renamed``) exits with status 2 and one line,
    ``hint(old name)``."""

    def __init__(self, option_strings, dest, hint=None, **kwargs):
        super().__init__(option_strings, dest, **kwargs)
        self.hint = hint

    def __call__(self, parser, namespace, values, option_string=None):
        if values in getattr(self.choices, "renamed", {}):
            parser.exit(2, f"{parser.prog}: error: argument {option_string}: {self.hint(values)}\n")
        setattr(namespace, self.dest, values)
