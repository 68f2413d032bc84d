"""A radio of limited range, and the relays that carry shares over several hops (pure).

Zenoh carries every message to every subscriber, so a range is simulated where link loss is: on
each robot's receive path (swarm.linkloss, swarm.lockstep.deliver). A receiver hears a sender
when they are at most ``range_m`` apart, the range shortened by ``wall_factor`` for every wall the
straight line between them crosses (``range_m * wall_factor ** walls``; 0 stops the radio at any
wall, 1 lets it through every wall). Where the robots are is what the world's lockstep clock says:
every live robot's true pose at the tick the message is delivered in (both runtimes read the same
clock, so they decide alike). A robot whose pose the clock does not give (a real robot, a clock in
real time) is heard: on real robots the radio is the real one.

Beyond the range a share travels by relays (``RelayMessage`` on ``gsl/relay/<id>``): a robot passes
on, verbatim and once, every peer share it hears for the first time, directly or relayed. Shares are
told apart by (origin, seq, t_sim), and a receiver takes only the first copy of each, so a belief
that reaches it by two paths is fused once: its product of experts holds one factor per origin
robot, the latest belief that robot computed from its own readings (beliefs are never fused on the
way, which would count an expert twice).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numba
import numpy as np

from swarm.wire import LinkLossSpec, Message

__all__ = ["IN_TOUCH_S", "Radio", "RelayBook", "Walls"]

# with a radio of limited range, a robot plans and waits only with the peers it has heard from
# (directly, or a share of theirs relayed) within this long (simulated s): waiting for a robot out
# of reach would cost the share timeout on every iteration
IN_TOUCH_S = 30.0


@numba.njit(cache=True)
def _crossings(solid, cell_m, x0, y0, x1, y1):  # pragma: no cover - compiled
    """Walls (runs of solid cells) on the segment (x0, y0) → (x1, y1), sampled every cell/4."""
    ny, nx = solid.shape
    n = int(math.ceil(math.hypot(x1 - x0, y1 - y0) / (0.25 * cell_m))) + 1
    walls = 0
    inside = False
    for k in range(n + 1):
        t = k / n
        i = min(max(int(math.floor((x0 + t * (x1 - x0)) / cell_m)), 0), nx - 1)
        j = min(max(int(math.floor((y0 + t * (y1 - y0)) / cell_m)), 0), ny - 1)
        s = solid[j, i]
        if s and not inside:
            walls += 1
        inside = s
    return walls


@dataclass(frozen=True)
class Walls:
    """The solid cells a radio wave crosses: ``solid`` (ny, nx), row j at y, of ``cell_m`` cells."""

    solid: np.ndarray
    cell_m: float

    def __post_init__(self):
        object.__setattr__(self, "solid", np.ascontiguousarray(self.solid, dtype=np.bool_))

    def crossed(self, a: np.ndarray, b: np.ndarray) -> int:
        """How many walls the straight line from ``a`` to ``b`` (x, y in m) crosses."""
        return int(_crossings(self.solid, float(self.cell_m), float(a[0]), float(a[1]), float(b[0]), float(b[1])))


@dataclass
class Radio:
    """Who hears whom under a specification's range (``from_spec``: None when it has none)."""

    range_m: float
    wall_factor: float = 1.0
    walls: Walls | None = None
    positions: dict[int, np.ndarray] = field(default_factory=dict)
    _reach: dict[tuple[int, int], bool] = field(default_factory=dict)

    @classmethod
    def from_spec(cls, spec: LinkLossSpec, walls: Walls | None) -> Radio | None:
        return None if spec.range_m is None else cls(float(spec.range_m), float(spec.wall_factor), walls)

    def set_positions(self, positions: Mapping[int, np.ndarray]) -> None:
        """Where the robots are now (x, y in m; a robot left out keeps the place it had)."""
        for rid, xy in positions.items():
            self.positions[int(rid)] = np.asarray(xy, dtype=float)[:2].copy()
        self._reach = {}

    def reach_m(self, a: int, b: int) -> float:
        """The range between robots ``a`` and ``b`` after the walls between them (inf: unknown)."""
        pa, pb = self.positions.get(a), self.positions.get(b)
        if pa is None or pb is None:
            return math.inf
        if self.walls is None or self.wall_factor == 1.0:
            return self.range_m
        walls = self.walls.crossed(pa, pb)
        return self.range_m if walls == 0 else self.range_m * self.wall_factor**walls

    def hears(self, receiver: int, sender: int) -> bool:
        """Whether ``receiver`` hears ``sender`` where they are now (symmetric)."""
        key = (min(receiver, sender), max(receiver, sender))
        hit = self._reach.get(key)
        if hit is None:
            pa, pb = self.positions.get(receiver), self.positions.get(sender)
            if pa is None or pb is None:
                hit = True
            else:
                d = math.hypot(*(pa - pb))
                hit = d <= self.range_m and d <= self.reach_m(receiver, sender)
            self._reach[key] = hit
        return hit


class RelayBook:
    """What one robot has heard of its peers' shares, directly or relayed (the first copy of each
    is taken, the rest are duplicates), and what it is to pass on."""

    KEEP_S = 120.0  # shares older than this (simulated s) are forgotten: their copies are long in

    def __init__(self, robot: int):
        self.robot = int(robot)
        self._heard: dict[tuple[int, int, float], None] = {}
        self.heard_at: dict[int, float] = {}  # robot -> when this robot last heard of it (simulated s)
        self.duplicates = 0
        self.relays_taken = 0

    def touch(self, robot: int, t_sim: float) -> None:
        """Robot ``robot`` was heard of at ``t_sim`` (a message of its own, or its share relayed)."""
        self.heard_at[int(robot)] = max(float(t_sim), self.heard_at.get(int(robot), 0.0))

    def first(self, msg: Message) -> bool:
        """Whether ``msg`` (a share of ``msg.sender``) is heard for the first time; it now is."""
        key = (int(msg.sender), int(msg.seq), float(msg.t_sim))
        if key in self._heard:
            self.duplicates += 1
            return False
        self._heard[key] = None
        if len(self._heard) > 4096:
            newest = max(t for _, _, t in self._heard)
            self._heard = {k: None for k in self._heard if k[2] > newest - self.KEEP_S}
        return True
