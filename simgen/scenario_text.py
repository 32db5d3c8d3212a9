"""Scenario TOML text from section dataclasses: the inverse of :func:`simgen.scenario.parse_scenario`.

Generic over the dataclasses (each field's :class:`~simgen.schema.Spec` says how to write it), so
a new section or field is written without changes here: ``scenario_text({"imu": ImuConfig(...),
"track_errors": TrackErrorsConfig(...)})``. Only fields that differ from their defaults are
written; the result parses back to the same values.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence


def _scalar(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            raise ValueError("a scenario cannot hold NaN")
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(float(value))
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string is a JSON string for these characters
    raise TypeError(f"cannot write {value!r} ({type(value).__name__}) into a scenario")


def _value(value: object, kind: str) -> str:
    if kind == "table":
        if not value:
            return "[]"
        rows = ",\n".join("  [" + ", ".join(_scalar(float(x)) for x in row) + "]" for row in value)
        return "[\n" + rows + ",\n]"
    if kind in ("vec", "interval"):
        return "[" + ", ".join(_scalar(float(x)) for x in value) + "]"
    if kind == "float":
        return _scalar(float(value))
    return _scalar(value)


def section_text(name: str, config: object) -> str:
    """``[name]`` and every field of the dataclass ``config`` that differs from its default."""
    lines = [f"[{name}]"]
    for f in dataclasses.fields(config):
        spec = f.metadata.get("spec")
        if spec is None:
            continue
        value = getattr(config, f.name)
        if value == f.default:
            continue
        lines.append(f"{f.name} = {_value(value, spec.kind)}")
    return "\n".join(lines)


def scenario_text(sections: Mapping[str, object], seed: int = 0, comments: Sequence[str] = ()) -> str:
    """A scenario file: ``comments`` (as ``#`` lines), ``seed``, then one table per section.

    Parameters
    ----------
    sections : section name -> its config dataclass, in the order to write
    seed : the top-level seed
    comments : header lines (without ``#``)
    """
    head = [f"# {c}" if c else "#" for c in comments]
    parts = ["\n".join([*head, f"seed = {int(seed)}"])]
    parts += [section_text(name, cfg) for name, cfg in sections.items()]
    return "\n\n".join(parts) + "\n"
