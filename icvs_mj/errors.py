"""Errors the tool reports to a person (exit code 2), never as a traceback."""

from __future__ import annotations


class ICVSError(Exception):
    """Base class of every error icvs_mj reports with a clear message."""


class ScenarioError(ICVSError):
    """An invalid scenario file or override.  The message names the file, the field path and the value."""

    def __init__(self, message: str, *, path: str | None = None, field: str | None = None, value=None):
        self.path = path
        self.field = field
        self.value = value
        where = f"{path}: " if path else ""
        super().__init__(f"{where}{message}")


class OutputExistsError(ICVSError):
    """An output folder already holds results and --force was not given."""
