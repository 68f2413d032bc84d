"""The project's error family: every error raised on bad input derives from :class:`GslError`, and
names what is wrong (the file and the dotted key, the checkpoint, the peer) both in its message and
as attributes. Each also derives from the built-in type it replaced (``ValueError``, or
``KeyError`` for an unknown name), so code that catches those keeps working. A CLI catches
``GslError`` once, prints the one-line message and exits 2.

The wire's :class:`swarm.wire.ProtocolError` (a message that cannot be decoded; key and sender)
belongs to the family too. Pure: world/ may import this module (tests/test_layering.py).
"""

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


class MapError(GslError, ValueError):
    """A map file is unreadable or invalid; the message names the file and the dotted key."""

    def __init__(self, path: str | Path, key: str, problem: str):
        self.path = str(path)
        self.key = key
        self.problem = problem
        super().__init__(f"{self.path}: {key}: {problem}")


class CheckpointError(GslError, ValueError):
    """A world checkpoint that cannot be resumed: missing, corrupt, or of another mission."""

    def __init__(self, path: str | Path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"checkpoint {self.path}: {problem}")


class DDPMCheckpointError(GslError, ValueError):
    """A DDPM checkpoint is unreadable, corrupted or made for another model; names the file."""

    def __init__(self, path: str | Path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class UnknownNameError(GslError, KeyError):
    """A name that is not in a registry (a plume model, a built-in config); carries the kind of
    thing, the name and the known names."""

    def __init__(self, kind: str, name: object, known: tuple[str, ...] | list[str]):
        self.kind = kind
        self.name = name
        self.known = tuple(known)
        super().__init__(f"unknown {kind} {name!r} (known: {', '.join(self.known)})")

    def __str__(self) -> str:  # KeyError would print the repr of the message
        return str(self.args[0])
