"""Argument types shared by the commands: each turns bad text into argparse's one-line error."""

from __future__ import annotations

import argparse


def positive_int(text: str) -> int:
    """An integer >= 1."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got '{text}'") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def positive_float(text: str) -> float:
    """A finite number > 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got '{text}'") from None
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
        raise argparse.ArgumentTypeError(f"values must be > 0, got '{text}'")
    return values
