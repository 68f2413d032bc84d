"""The one error a decoder raises."""

from __future__ import annotations

from swarm.errors import GslError


class ProtocolError(GslError, ValueError):
    """A message that cannot be decoded; names the key and the sender it came from."""

    def __init__(self, key: str, sender: object, problem: str):
        self.key = key
        self.sender = sender
        self.problem = problem
        super().__init__(f"{key} (sender {sender}): {problem}")
