"""Errors of the scenario generator; all are ``visslam`` errors so CLIs print one line."""

from __future__ import annotations

from visslam.errors import ConfigError


class ScenarioError(ConfigError):
    """A scenario file is invalid: the message names the file, the field and what is allowed."""

    def __init__(self, source: object, field: str | None, message: str) -> None:
        self.source = str(source)
        self.field = field
        where = f"{self.source}: field '{field}'" if field else self.source
        super().__init__(f"{where}: {message}")
