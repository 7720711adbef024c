"""Exception types of denserradar.

Every error caused by bad input data derives from :class:`DenserRadarError`, so the CLI can print a
clear one-line message (file + problem) instead of a traceback, and batch jobs can skip a bad frame.
"""

from __future__ import annotations

from pathlib import Path


class DenserRadarError(Exception):
    """Base class of all errors raised on bad input or bad configuration."""


class DataFormatError(DenserRadarError):
    """A file exists but its content is wrong (truncated, wrong shape, NaN, garbled)."""

    def __init__(self, path: str | Path | None, problem: str):
        self.path = None if path is None else Path(path)
        self.problem = problem
        super().__init__(f"{path}: {problem}" if path is not None else problem)

    def __reduce__(self):  # picklable, so errors raised in worker processes reach the parent intact
        return (type(self), (self.path, self.problem))


class MissingDataError(DenserRadarError):
    """A file or folder that the dataset layout requires is absent."""

    def __init__(self, path: str | Path, problem: str = "not found"):
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{path}: {problem}")

    def __reduce__(self):
        return (type(self), (self.path, self.problem))


class ConfigError(DenserRadarError):
    """A configuration file or option is invalid."""
