"""The swarm's error hierarchy: messages name the file, key or peer that is wrong."""

from __future__ import annotations

from pathlib import Path


class GslError(Exception):
    """Base of every error this project raises on bad input."""


class ConfigError(GslError, ValueError):
    """A configuration file or value is invalid; carries the file and the dotted key."""

    def __init__(self, path: str | Path, key: str, problem: str):
        self.path = str(path)
        self.key = key
        self.problem = problem
        super().__init__(f"{self.path}: {key}: {problem}")
