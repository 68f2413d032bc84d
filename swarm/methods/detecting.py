"""What the field's baselines share: readings become detections, and the team shares them.

Each reading becomes a hit or a miss of the robot's adaptive detector (swarm/detection.py); the
team shares its hits and misses as measurement batches (the ``meas`` message: positions, and
values 1 = hit, 0 = miss; infotaxis sends ±c_θ, the threshold each reading was judged by, a value
> 0 being a hit either way), every ``SHARE_PERIOD_S``; a method built on it turns them into goals
(``think``) and a declaration. The robot's sensor model, drivers, planner, traffic rule, state
messages, liveness, report and recovery of lost batches are the robot's, as for every method.
"""

from __future__ import annotations

import math
from abc import abstractmethod
from dataclasses import dataclass

import numpy as np

from swarm import fusion
from swarm.detection import CurveType, Detector
from swarm.methods.base import DECLARED, MOVING, Method, RobotParts, Want
from swarm.observation import Observation
from swarm.response import SensorType
from swarm.wire import MeasurementsMessage, Message


@dataclass(frozen=True)
class Hit:
    """One reading as a detection: when, where, by which robot, hit or miss."""

    t_s: float
    xy: np.ndarray
    robot: int
    hit: bool


class DetectingMethod(Method):
    """The common part of a detection-based method; a method built on it implements ``think``
    (and may override ``final_belief``, ``estimate`` and ``credible_cells``)."""

    SHARE_PERIOD_S = 2.0  # a batch of hits and misses this often

    def __init__(self, robot: RobotParts, wind_rng: np.random.Generator | None = None):
        super().__init__(robot, wind_rng)
        self.id = robot.id
        self.grid = robot.grid
        self.table = robot.table.nominal()  # the baselines fly the map as written, not an ensemble
        s = robot.sensor_params
        self.curve = CurveType(
            s.curve_scale_ppm,
            s.curve_exponent,
            SensorType(s.tau_rise_s, s.tau_decay_s, s.load_ohm, s.supply_v),
            s.calibrated,
        )
        self.detector = Detector(self.params.detection, self.curve)
        self.detections: list[Hit] = []  # own and peers', in arrival order
        self._own_new: list[Hit] = []  # own, since the last batch
        self._next_batch_s = 0.0
        self._meas_have: dict[int, set[int]] = {}  # iterations of each peer's batches taken
        self.phase = MOVING

    # ----------------------------------------------------------------- sensing
    def take(self, t_s: float, pos: np.ndarray, value: float) -> None:
        hit, _ = self.detector.update(t_s, value)
        h = Hit(t_s, np.asarray(pos, dtype=float).copy(), self.id, bool(hit))
        self.detections.append(h)
        self._own_new.append(h)
        self.on_detection(h)

    def on_detection(self, h: Hit) -> None:
        """A reading became a detection (own, or a peer's): a method may update its model."""

    # --------------------------------------------------------------- messages
    def receive(self, msg: Message) -> bool:
        if not isinstance(msg, MeasurementsMessage):
            return True  # a detection-based robot takes no beliefs
        have = self._meas_have.setdefault(msg.sender, set())
        if msg.iteration in have:
            return True  # a recovered copy of a batch already taken
        have.add(msg.iteration)
        for xy, v in zip(msg.positions_m, msg.values):
            h = Hit(msg.t_sim, np.asarray(xy, dtype=float), msg.sender, bool(v > 0))
            self.detections.append(h)
            self.peer_detection(h, float(v))
        return True

    def peer_detection(self, h: Hit, value: float) -> None:
        """A peer's detection arrived (``value``: its batch's value, > 0 for a hit)."""
        self.on_detection(h)

    def lost(self, msg: Message) -> Want | None:
        if isinstance(msg, MeasurementsMessage):
            return (msg.sender, "meas", msg.iteration)
        return None

    def has(self, want: Want) -> bool:
        peer, kind, iteration = want
        return kind == "meas" and iteration in self._meas_have.get(peer, set())

    def batch(self, t_s: float) -> list[Message]:
        """The robot's hits and misses since its last batch, every SHARE_PERIOD_S."""
        if t_s < self._next_batch_s or not self._own_new:
            return []
        self._next_batch_s = t_s + self.SHARE_PERIOD_S
        pos = np.array([h.xy for h in self._own_new]).reshape(-1, 2)
        vals = np.array([1.0 if h.hit else 0.0 for h in self._own_new])
        self._own_new = []
        self.iteration += 1  # a detection-based method's iteration counts its batches (the recovery key)
        return [MeasurementsMessage(self.id, self.robot.next_seq(), t_s, self.iteration, pos, vals)]

    # ---------------------------------------------------------------- planning
    def go_to(self, pose: np.ndarray, goal_xy) -> bool:
        """Plan a path from ``pose`` to ``goal_xy``; False when there is none."""
        return self.robot.go_to(pose, goal_xy)

    def is_free(self, xy) -> bool:
        return self.robot.is_free(xy)

    def live_team(self) -> tuple[int, ...]:
        return self.robot.live_team()

    def declare(self, xy) -> None:
        self.declared_xy = np.asarray(xy, dtype=float).reshape(2).copy()
        self.phase = DECLARED
        self.robot.drop_path()

    def final_belief(self) -> np.ndarray:
        """The last decision's belief; a method that keeps none has the flat prior."""
        if self.history:
            return self.history[-1].fused_log_belief
        n = self.grid.n_candidates
        return fusion.normalize_log(np.full(n, -math.log(n)))

    @abstractmethod
    def think(self, obs: Observation, arrived: bool) -> None:
        """Choose the next goal (``go_to``) or declare (``declare``); ``arrived``: the robot
        reached its goal (or has none)."""

    # -------------------------------------------------------------------- step
    def advance(self, obs: Observation, rejoined: frozenset[int]) -> tuple[np.ndarray, list[Message]]:
        robot = self.robot
        outbox: list[Message] = self.batch(obs.t_s)
        outbox += robot.periodic_state(obs)
        if self.phase == DECLARED:
            return np.zeros(2), outbox
        robot.traffic(obs)
        command, arrived = robot.drive(obs)
        self.think(obs, arrived)
        if self.phase == DECLARED:
            outbox.append(robot.state_message(obs))
            return np.zeros(2), outbox
        if arrived:
            command, _ = robot.drive(obs)
        return command, outbox
