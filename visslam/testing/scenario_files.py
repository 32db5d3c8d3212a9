"""Scenarios given as text: written once to a private temporary folder for the generator, which
reads files (visslam calls generators by entry point, never by name)."""

from __future__ import annotations

import atexit
import hashlib
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

_TMP: Path | None = None


@dataclass(frozen=True)
class ScenarioText:
    """A scenario's TOML text and a short name for reports (``str()`` is the name)."""

    text: str
    name: str = "scenario"

    def __str__(self) -> str:
        return self.name


def _folder() -> Path:
    global _TMP
    if _TMP is None:
        _TMP = Path(tempfile.mkdtemp(prefix="visslam-testing-"))
        atexit.register(shutil.rmtree, _TMP, ignore_errors=True)
    return _TMP


def scenario_path(scenario: str | os.PathLike[str] | ScenarioText) -> Path:
    """A file holding ``scenario``: the path itself, or the text written to a temporary file
    named by its hash (the same text, the same file)."""
    if isinstance(scenario, ScenarioText):
        digest = hashlib.sha256(scenario.text.encode()).hexdigest()[:16]
        p = _folder() / f"{scenario.name}_{digest}.toml"
        if not p.exists():
            tmp = p.with_suffix(".part")
            tmp.write_text(scenario.text, encoding="utf-8")
            tmp.replace(p)
        return p
    return Path(scenario)


def scenario_name(scenario: str | os.PathLike[str] | ScenarioText) -> str:
    return scenario.name if isinstance(scenario, ScenarioText) else Path(scenario).name


def generate_dataset(scenario: str | os.PathLike[str] | ScenarioText, seed: int, *,
                     map_seed: int | None = None, generator: str | None = None) -> Any:
    """The dataset of ``scenario`` with ``seed`` from the installed generator."""
    from visslam.eval.montecarlo import find_generator

    return find_generator(generator)(str(scenario_path(scenario)), seed=seed, map_seed=map_seed)
