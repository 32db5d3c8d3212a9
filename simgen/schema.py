"""Declarative field specs for scenario sections: type, default, unit, allowed range, doc.

A section is a frozen dataclass whose fields carry a :class:`Spec` in their metadata;
:func:`parse_section` validates a TOML table against it (unknown keys are errors) and
:func:`section_markdown` documents it, so the docs can never drift from the checks.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal

from simgen.errors import ScenarioError

Kind = Literal["float", "int", "bool", "str", "vec", "interval", "table"]


@dataclass(frozen=True)
class Spec:
    """How one field is checked and documented.

    ``vec``: ``n`` numbers (a single number is broadcast); ``interval``: ``[min, max]`` with
    ``min <= max``; ``table``: a list of rows of ``n`` numbers. ``lo``/``hi`` bound every
    number; ``open_lo``/``open_hi`` make the bound exclusive.
    """

    kind: Kind
    doc: str
    unit: str = ""
    lo: float = -math.inf
    hi: float = math.inf
    open_lo: bool = False
    open_hi: bool = False
    n: int = 0
    choices: tuple[str, ...] = ()
    min_rows: int = 0

    def range_text(self) -> str:
        """The allowed values as text, e.g. ``(0, 1000000]`` or ``one of 'A', 'B'``."""
        if self.kind == "str":
            return "one of " + ", ".join(repr(c) for c in self.choices) if self.choices else "text"
        if self.kind == "bool":
            return "true or false"
        left = "(" if self.open_lo or self.lo == -math.inf else "["
        right = ")" if self.open_hi or self.hi == math.inf else "]"
        lo = "-inf" if self.lo == -math.inf else _num(self.lo)
        hi = "inf" if self.hi == math.inf else _num(self.hi)
        return f"{left}{lo}, {hi}{right}"


def _num(x: float) -> str:
    if isinstance(x, int):
        return str(x)
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e15 else repr(float(x))


def spec(default: Any, kind: Kind, doc: str, **kw: Any) -> Any:
    """A dataclass field with a :class:`Spec` attached (``default`` must be immutable)."""
    return dataclasses.field(default=default, metadata={"spec": Spec(kind, doc, **kw)})


def _fail(source: str, name: str, s: Spec, got: Any, what: str | None = None) -> ScenarioError:
    expected = (
        what
        or {
            "float": f"a number in {s.range_text()}",
            "int": f"an integer in {s.range_text()}",
            "bool": "true or false",
            "str": s.range_text(),
            "vec": f"a number or a list of {s.n} numbers, each in {s.range_text()}",
            "interval": f"[min, max] with min <= max, both in {s.range_text()}",
            "table": f"a list of rows of {s.n} numbers, each in {s.range_text()}",
        }[s.kind]
    )
    return ScenarioError(source, name, f"must be {expected}, got {got!r}")


def _number(source: str, name: str, s: Spec, x: Any, integer: bool = False) -> float:
    ok_type = isinstance(x, int) if integer else isinstance(x, (int, float))
    if isinstance(x, bool) or not ok_type:
        raise _fail(source, name, s, x)
    v = x if integer else float(x)  # ints compare exactly (seeds up to 2**63 - 1)
    if not math.isfinite(v) or v < s.lo or v > s.hi or (s.open_lo and v == s.lo) or (s.open_hi and v == s.hi):
        raise _fail(source, name, s, x)
    return int(x) if integer else v


def convert(source: str, name: str, s: Spec, x: Any) -> Any:
    """Check value ``x`` of field ``name`` against ``s`` and return it in canonical form."""
    if s.kind == "float":
        return _number(source, name, s, x)
    if s.kind == "int":
        return _number(source, name, s, x, integer=True)
    if s.kind == "bool":
        if not isinstance(x, bool):
            raise _fail(source, name, s, x)
        return x
    if s.kind == "str":
        if not isinstance(x, str) or (s.choices and x not in s.choices):
            raise _fail(source, name, s, x)
        return x
    if s.kind == "vec":
        if isinstance(x, (int, float)) and not isinstance(x, bool):
            x = [x] * s.n
        if not isinstance(x, list) or len(x) != s.n:
            raise _fail(source, name, s, x)
        try:
            return tuple(_number(source, name, s, v) for v in x)
        except ScenarioError:
            raise _fail(source, name, s, x) from None
    if s.kind == "interval":
        if not isinstance(x, list) or len(x) != 2:
            raise _fail(source, name, s, x)
        try:
            a, b = (_number(source, name, s, v) for v in x)
        except ScenarioError:
            raise _fail(source, name, s, x) from None
        if a > b:
            raise _fail(source, name, s, x)
        return (a, b)
    # table
    rows_ok = isinstance(x, list) and all(isinstance(r, list) and len(r) == s.n for r in x)
    if not rows_ok:
        raise _fail(source, name, s, x)
    if len(x) < s.min_rows and len(x) != 0:
        raise _fail(source, name, s, x, f"empty or at least {s.min_rows} rows of {s.n} numbers")
    try:
        return tuple(tuple(_number(source, name, s, v) for v in r) for r in x)
    except ScenarioError:
        raise _fail(source, name, s, x) from None


def did_you_mean(name: str, allowed) -> str:
    """`` (did you mean 'x'?)`` for the closest allowed name, or nothing."""
    import difflib

    close = difflib.get_close_matches(name, list(allowed), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""


def parse_section(cls: type, table: Any, source: str, section: str) -> Any:
    """Build section dataclass ``cls`` from TOML ``table``; unknown keys are errors."""
    if not isinstance(table, dict):
        raise ScenarioError(source, section, f"must be a table [{section}], got {table!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise ScenarioError(
            source, f"{section}.{unknown[0]}", f"unknown field{did_you_mean(unknown[0], fields)} "
            f"(allowed in [{section}]: {', '.join(fields)})"
        )
    values = {k: convert(source, f"{section}.{k}", fields[k].metadata["spec"], v) for k, v in table.items()}
    return cls(**values)


def section_markdown(cls: type, section: str) -> str:
    """A markdown table documenting every field of section ``cls``."""
    lines = [
        f"### `[{section}]`" if section else "### top level",
        "",
        "| field | type | unit | default | allowed | meaning |",
        "|---|---|---|---|---|---|",
    ]
    for f in dataclasses.fields(cls):
        s: Spec = f.metadata["spec"]
        kind = {"vec": f"{s.n} numbers", "table": f"rows of {s.n}", "interval": "[min, max]"}.get(
            s.kind, s.kind
        )
        default = _default_text(f.default)
        lines.append(f"| `{f.name}` | {kind} | {s.unit or '-'} | {default} | {s.range_text()} | {s.doc} |")
    return "\n".join(lines) + "\n"


def _default_text(d: Any) -> str:
    if isinstance(d, bool):
        return "`true`" if d else "`false`"
    if isinstance(d, str):
        return f'`"{d}"`'
    if isinstance(d, tuple):
        if not d:
            return "`[]`"
        return "`[" + ", ".join(_num(v) if not isinstance(v, tuple) else str(list(v)) for v in d) + "]`"
    return f"`{_num(d)}`"
