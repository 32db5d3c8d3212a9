"""The optional dependency of the batch: ``gtsam`` (PyPI wheel, extra ``[batch]``)."""

from __future__ import annotations

from types import ModuleType

from visslam.errors import ConfigError

INSTALL_HINT = "pip install '.[batch]'"


def require_gtsam() -> ModuleType:
    """Import ``gtsam``, or raise a one-line ConfigError saying how to install it."""
    try:
        import gtsam
    except ImportError:
        raise ConfigError(f"the batch smoother needs gtsam, an optional extra: {INSTALL_HINT}") from None
    return gtsam


def gtsam_version() -> str:
    """The installed gtsam distribution's version ("unknown" when it has no metadata)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("gtsam")
    except PackageNotFoundError:
        return "unknown"
