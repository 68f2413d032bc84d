"""The lockstep rules both runtimes follow: how a sensing becomes the robot's observation, in
which order and through which link model a robot's messages are delivered, how bytes are counted,
what status a command carries and how many ticks a mission has.

The batch runtime (tools/batch.py) and the Zenoh robot node (swarm/node/) call these functions
instead of each writing them, so for the same seed the two records are identical
(docs/architecture.md, the two runtimes)."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Protocol

import numpy as np

from swarm.linkloss import ReceiverLinks
from swarm.robot import DECLARED, Observation, Robot
from swarm.wire import Message


class Reading(Protocol):
    """A sensing as either runtime has it: the world's ``Sensing`` (``t_s``) in memory, a
    ``SenseReply`` (``t_sim``) on the wire; both carry the pose and the samples."""

    @property
    def pose(self) -> np.ndarray: ...

    @property
    def sample_t_s(self) -> np.ndarray: ...

    @property
    def positions_m(self) -> np.ndarray: ...

    @property
    def concentration_ppm(self) -> np.ndarray: ...


def observation(reading: Reading, t_s: float) -> Observation:
    """The robot's observation of one tick: the reading's pose and samples at time ``t_s``."""
    return Observation(
        t_s=t_s,
        pose=reading.pose,
        sample_t_s=reading.sample_t_s,
        positions_m=reading.positions_m,
        concentration_ppm=reading.concentration_ppm,
    )


def deliver(messages: Iterable[Message], links: ReceiverLinks | None) -> tuple[list[Message], int]:
    """The messages a robot takes this tick, in (sender, seq) order, less those its receive-side
    link model drops (it draws once per message, in that order, in both runtimes); returns the
    delivered messages and the number dropped."""
    delivered, dropped = [], 0
    for msg in sorted(messages, key=lambda m: (m.sender, m.seq)):
        if links is not None and not links.delivers(msg.sender, msg.t_sim):
            dropped += 1
            continue
        delivered.append(msg)
    return delivered, dropped


def mesh_bytes(payload: bytes, team_size: int) -> int:
    """Bytes one publication costs on a full mesh: the payload once for every peer."""
    return len(payload) * (team_size - 1)


def command_status(robot: Robot) -> str:
    """The status a robot's command (and the world's end-of-mission check) carries."""
    return "declared" if robot.phase == DECLARED else "searching"  # wire STATUSES


def max_steps(max_time_s: float, control_period_s: float) -> int:
    """Ticks in a mission of ``max_time_s`` at one command every ``control_period_s``."""
    return math.ceil(max_time_s / control_period_s)
