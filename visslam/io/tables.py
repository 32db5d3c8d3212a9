"""A table (headers + rows of cells) as CSV, Markdown or LaTeX, written atomically.

Cells are strings or numbers; numbers are printed with ``%.4g`` (NaN as ``-``). The format of
a file follows its suffix: ``.csv``, ``.md`` / ``.markdown``, ``.tex``.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Sequence
from pathlib import Path

from visslam.errors import ConfigError
from visslam.io.atomic import atomic_write

FORMATS = ("csv", "md", "tex")
SUFFIXES = {".csv": "csv", ".md": "md", ".markdown": "md", ".tex": "tex"}
Cell = str | int | float


def cell_text(x: Cell) -> str:
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        return "-" if not math.isfinite(x) else f"{x:.4g}"
    return str(x)


def to_csv(headers: Sequence[str], rows: Sequence[Sequence[Cell]]) -> str:
    """RFC 4180 CSV (numbers at full precision, NaN as an empty cell: machine-readable)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(headers)
    for r in rows:
        w.writerow(["" if isinstance(x, float) and not math.isfinite(x) else (repr(x) if isinstance(x, float) else x)
                    for x in r])
    return buf.getvalue()


def to_markdown(headers: Sequence[str], rows: Sequence[Sequence[Cell]]) -> str:
    """A GitHub-flavoured Markdown table (``|`` in a cell escaped)."""
    def line(cells: Sequence[str]) -> str:
        return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"

    numeric = [all(isinstance(r[i], (int, float)) and not isinstance(r[i], bool) for r in rows) if rows else False
               for i in range(len(headers))]
    out = [line(list(headers)), "|" + "|".join("---:" if n else "---" for n in numeric) + "|"]
    out += [line([cell_text(x) for x in r]) for r in rows]
    return "\n".join(out) + "\n"


_TEX_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
                "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}


def tex_escape(text: str) -> str:
    return "".join(_TEX_SPECIAL.get(ch, ch) for ch in text)


def to_latex(headers: Sequence[str], rows: Sequence[Sequence[Cell]]) -> str:
    """A ``tabular`` with booktabs rules (``\\usepackage{booktabs}``), special characters escaped."""
    numeric = [all(isinstance(r[i], (int, float)) and not isinstance(r[i], bool) for r in rows) if rows else False
               for i in range(len(headers))]
    spec = "".join("r" if n else "l" for n in numeric)
    out = [f"\\begin{{tabular}}{{{spec}}}", "\\toprule",
           " & ".join(tex_escape(h) for h in headers) + " \\\\", "\\midrule"]
    out += [" & ".join(tex_escape(cell_text(x)) for x in r) + " \\\\" for r in rows]
    out += ["\\bottomrule", "\\end{tabular}"]
    return "\n".join(out) + "\n"


def render(fmt: str, headers: Sequence[str], rows: Sequence[Sequence[Cell]]) -> str:
    """The table in ``fmt`` (one of :data:`FORMATS`)."""
    if fmt == "csv":
        return to_csv(headers, rows)
    if fmt == "md":
        return to_markdown(headers, rows)
    if fmt == "tex":
        return to_latex(headers, rows)
    raise ConfigError(f"table format must be one of {', '.join(FORMATS)}, got '{fmt}'")


def format_of(path: str | os.PathLike[str]) -> str:
    """The format a file name asks for by its suffix.

    Raises
    ------
    ConfigError
        naming the file when the suffix is none of ``.csv``, ``.md``, ``.markdown``, ``.tex``.
    """
    p = Path(path)
    fmt = SUFFIXES.get(p.suffix.lower())
    if fmt is None:
        raise ConfigError(f"{p}: unknown table format '{p.suffix or '(no suffix)'}' "
                          f"(use {', '.join(SUFFIXES)})")
    return fmt


def write_table(path: str | os.PathLike[str], headers: Sequence[str], rows: Sequence[Sequence[Cell]]) -> Path:
    """Write the table in the format of ``path``'s suffix, atomically; returns the path."""
    text = render(format_of(path), headers, rows)
    return atomic_write(path, lambda fh: fh.write(text.encode("utf-8")))
