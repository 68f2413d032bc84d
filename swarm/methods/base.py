"""The interface of a localization method, and the records every method keeps.

A method is what a robot does with its sensing and its peers' messages: what it makes of a
reading, what it takes from a peer's belief or measurement batch, when it decides and where it
goes, what it estimates and what it shares. Everything else a robot has is shared by every
method and lives in ``swarm.robot.Robot``: the sensor and its health check, the peers' state
messages, the traffic rule and the path follower, the recovery of lost messages, the sequence
numbers and the end-of-mission report. A method gets the robot it runs on (its ``robot``) and
uses those parts through the robot's public methods; it never subclasses the robot.

A method is one module that defines a subclass of :class:`Method` and registers it by name in
``swarm.methods`` (``register``); the mission's ``method`` key picks it, and both runtimes fly it
unchanged (docs/architecture.md, §2).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np

from swarm import fusion
from swarm.allocation import Allocation
from swarm.grids import BeliefGrid, OccupancyGrid, PredictionTable
from swarm.observation import Observation
from swarm.params import RobotParams
from swarm.sensor import SensorParams
from swarm.wire import Message, StateMessage

MOVING, WAITING, DECLARED = "moving", "waiting", "declared"
CREDIBLE_MASS = 0.9  # the credible region the report carries (docs/architecture.md, the result record)

# a recovery want: (peer, kind, iteration) — the message of ``kind`` ("belief" or "meas") that
# ``peer`` shared at ``iteration`` (swarm.recovery)
Want = tuple[int, str, int]


@dataclass
class IterationRecord:
    """What one iteration (or one decision) decided, kept for figures and analysis."""

    iteration: int
    t_s: float
    fused_log_belief: np.ndarray
    entropy_nats: float
    allocation: Allocation | None
    goal_xy: np.ndarray | None
    peers_used: tuple[int, ...]


@dataclass(frozen=True)
class BeliefPoison:
    """A fault (docs/reliability.md): the robot shares a belief that is zero within ``radius_m`` of
    ``xy`` — an adversary that knows the true source."""

    xy: tuple[float, float]
    radius_m: float = 0.5


class RobotParts(Protocol):
    """The robot's shared parts a method uses (swarm.robot.Robot has them): who it is and what it
    knows, its peers' latest states, its goal, and the calls that plan, drive and number messages."""

    id: int
    team: tuple[int, ...]
    params: RobotParams
    grid: BeliefGrid
    occupancy: OccupancyGrid
    inflated: OccupancyGrid
    table: PredictionTable
    sensor_params: SensorParams
    sensor_failed: bool
    belief_codec: str
    poison: BeliefPoison | None
    peer_states: dict[int, StateMessage]
    goal: np.ndarray | None

    def live_team(self) -> tuple[int, ...]: ...
    def next_seq(self) -> int: ...
    def state_message(self, obs: Observation) -> StateMessage: ...
    def periodic_state(self, obs: Observation) -> list[Message]: ...
    def go_to(self, pose: np.ndarray, goal_xy) -> bool: ...
    def park(self, xy) -> None: ...
    def drop_path(self) -> None: ...
    def is_free(self, xy) -> bool: ...
    def traffic(self, obs: Observation) -> None: ...
    def drive(self, obs: Observation) -> tuple[np.ndarray, bool]: ...
    def giving_way(self) -> bool: ...


class Method(ABC):
    """One localization method running on one robot.

    Class attributes a method sets: ``name`` (the mission's ``method`` value), ``label`` and
    ``short`` (for tables and figures), ``paper`` (one of the paper's two methods, the default
    design of ``gsl-bench``), ``needs_anemometer`` (whether the robot carries one: the build then gives
    it the anemometer's own generator), ``regions`` (whether it allocates regions that a
    recorder can redraw from the beliefs).

    What every method keeps, read by the robot's report and the runtimes: ``phase`` (MOVING,
    WAITING or DECLARED), ``iteration`` (the recovery key of its shares), ``history`` (one
    :class:`IterationRecord` a decision), ``declared_xy`` (None until it declares),
    ``final_entropy_nats`` and ``share_timeouts``.
    """

    name: ClassVar[str]
    label: ClassVar[str]
    short: ClassVar[str]
    paper: ClassVar[bool] = False
    needs_anemometer: ClassVar[bool] = False
    regions: ClassVar[bool] = False

    def __init__(self, robot: RobotParts, wind_rng: np.random.Generator | None = None):
        self.robot = robot
        self.params: RobotParams = robot.params
        self.phase = MOVING
        self.iteration = 0
        self.history: list[IterationRecord] = []
        self.declared_xy: np.ndarray | None = None
        self.final_entropy_nats = math.log(robot.grid.n_candidates)
        self.share_timeouts = 0  # iterations decided without every peer's share

    # ----------------------------------------------------------------- sensing
    @abstractmethod
    def take(self, t_s: float, pos: np.ndarray, value: float) -> None:
        """One reading of the robot's gas sensor (its raw value) at ``pos``, in time order."""

    def sense_wind(self, t_s: np.ndarray, wind_mps: np.ndarray, positions_m: np.ndarray | None = None) -> None:
        """The world's wind at the samples (K, 2) (taken at ``positions_m`` (K, 2)), for a method
        whose robot has an anemometer; a method without one ignores it."""
        return None

    def wind_fit(self) -> float | None:
        """How well the method's wind model explains its anemometer's readings (swarm/wind_weighting.py);
        None for a method that weighs no models by the wind."""
        return None

    # --------------------------------------------------------------- messages
    @abstractmethod
    def receive(self, msg: Message) -> bool:
        """A peer's belief or measurement batch (state messages go to the robot); False when the
        message does not fit this mission (the robot counts it malformed)."""

    def resolve(
        self, delivered: Sequence[Message], recovered: Sequence[Message] = ()
    ) -> tuple[list[Message], list[Message], list[Message]]:
        """The inbox: the delivered messages with every delta belief rebuilt from this robot's
        copy of its reference (docs/protocol.md §4.1), in order, then the recovered ones; the
        deltas whose reference it lacks (lost: recovery asks for them whole) and those that do not
        fit it (malformed). A method that shares no beliefs has nothing to rebuild."""
        return [*delivered, *recovered], [], []

    def lost(self, msg: Message) -> Want | None:
        """The recovery want for a peer's message the link model dropped, or None when this
        method does not need it again."""
        return None

    def has(self, want: Want) -> bool:
        """Whether the message ``want`` names is in."""
        return False

    def waited_for(self) -> Sequence[Want]:
        """What the robot waits for now, to poll for after ``recover_poll_s`` (the safety net)."""
        return ()

    # ----------------------------------------------------------------- deciding
    @abstractmethod
    def advance(self, obs: Observation, rejoined: frozenset[int]) -> tuple[np.ndarray, list[Message]]:
        """One control period after this step's readings and messages are in: (motion command,
        messages to publish). ``rejoined``: peers that came back to life this step."""

    # ---------------------------------------------------------------- estimate
    @abstractmethod
    def final_belief(self) -> np.ndarray:
        """The (N_e,) log belief the estimate comes from."""

    def local_belief(self) -> np.ndarray:
        """The robot's own belief before any fusion with its peers' (figures)."""
        return self.final_belief()

    def estimate(self) -> tuple[np.ndarray, bool]:
        """(x, y) of the source estimate and whether it was declared: the declared cell, or the
        MAP of :meth:`final_belief`."""
        if self.declared_xy is not None:
            return np.asarray(self.declared_xy, dtype=float), True
        return self.robot.grid.centers_m()[int(np.argmax(self.final_belief()))], False

    def model_fit(self) -> float | None:
        """How well the method's plume model explains the robot's readings (ReportMessage.model_fit);
        None for a method without one."""
        return None

    def credible_cells(self, mass: float = CREDIBLE_MASS) -> np.ndarray:
        """Candidate indices of the ``mass`` credible region of :meth:`final_belief`."""
        return fusion.credible_region(self.final_belief(), mass)
