"""Write a matplotlib figure to PNG atomically (temp file in the same directory, then rename)."""

from __future__ import annotations

import os
from pathlib import Path

from matplotlib.figure import Figure

from visslam.io.atomic import atomic_write


def save_png(fig: Figure, path: str | os.PathLike[str], dpi: int = 120) -> Path:
    """Save ``fig`` to ``path`` (PNG) without ever leaving a partial file; returns the path."""
    return atomic_write(path, lambda fh: fig.savefig(fh, dpi=dpi, format="png"))
