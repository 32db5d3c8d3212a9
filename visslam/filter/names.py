"""Names of filter components that were renamed: old results and configs stay readable, and an
old name on the command line or in a config file is refused with a one-line hint."""

from __future__ import annotations

# old variant name -> current name
RENAMED_VARIANTS: dict[str, str] = {"iekf": "inekf"}
_WHY = {"iekf": "the invariant EKF; IEKF usually names the iterated EKF"}


def renamed_variant_hint(name: object) -> str | None:
    """The one-line hint for a renamed variant name (None when ``name`` was not renamed)."""
    if not isinstance(name, str) or name not in RENAMED_VARIANTS:
        return None
    new = RENAMED_VARIANTS[name]
    return (f"{name} was renamed {new} ({_WHY[name]}); use --filter {new} or [filter] variant = \"{new}\"")


def current_variant_info(info: dict[str, str]) -> dict[str, str]:
    """Run metadata with a renamed variant name replaced by the current one (the name as written
    kept in ``filter_as_written``): results written before a rename read like new ones."""
    old = info.get("filter")
    if old not in RENAMED_VARIANTS:
        return info
    return {**info, "filter": RENAMED_VARIANTS[old], "filter_as_written": old}
