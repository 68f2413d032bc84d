"""The world node: its state machine without I/O (``machine``: ``WorldMachine``), its checkpoints
(``checkpoint``) and the thin Zenoh adapter that runs the machine on a session (``adapter``:
``WorldNode``).

``WorldNode`` is imported from ``world.node.adapter``, not from here: this ``__init__`` runs
whenever any module of the package is imported, so if it imported the adapter the state machine
could not be imported without zenoh (tests/test_layering.py, rule 3)."""

from __future__ import annotations

from world.node.checkpoint import CheckpointError, checkpoint_mission, read_checkpoint
from world.node.machine import WorldMachine, WorldOutcome, WorldTimeouts

__all__ = ["CheckpointError", "WorldMachine", "WorldOutcome", "WorldTimeouts", "checkpoint_mission",
           "read_checkpoint"]
