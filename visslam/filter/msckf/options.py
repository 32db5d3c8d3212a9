"""The MSCKF's options in a run's metadata (``FilterResult.info``, a Monte Carlo study's info):
written beside the variant's name, read back by ``visslam eval``, ``montecarlo`` and ``compare``.
Files written before the options were recorded have neither key and read as before."""

from __future__ import annotations

from collections.abc import Mapping

NAME = "msckf"
KEYS = ("msckf_window", "msckf_min_track")


def options_info(config) -> dict[str, str]:
    """``{"msckf_window": "20", "msckf_min_track": "3"}`` for an ``msckf`` run (``config`` a
    FilterConfig), else nothing."""
    if config.variant != NAME:
        return {}
    return {key: str(getattr(config, key)) for key in KEYS}


def describe(info: Mapping[str, str]) -> str:
    """``", window 20 clones, min track 3"`` when ``info`` has the options, else ``""``."""
    if not all(key in info for key in KEYS):
        return ""
    return f", window {info['msckf_window']} clones, min track {info['msckf_min_track']}"


def label_suffix(info: Mapping[str, str]) -> str:
    """``"(w20,t3)"`` for a study label, when ``info`` has the options, else ``""``."""
    if not all(key in info for key in KEYS):
        return ""
    return f"(w{info['msckf_window']},t{info['msckf_min_track']})"
