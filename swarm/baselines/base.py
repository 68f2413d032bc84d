"""What the field baselines share with the paper's robots, and what they do instead.

A baseline robot is a ``Robot`` (swarm/robot.py) with the same sensor model, drivers, planner,
traffic rule, state messages, liveness, report and recovery of lost messages, so it flies the
same worlds over the same wire in both runtimes. What it does with its readings is its own: each
reading becomes a hit or a miss of the robot's adaptive detector (swarm/detection.py), the team
shares its hits and misses as measurement batches (the ``meas`` message: positions, and values
1 = hit, 0 = miss; infotaxis sends ±c_θ, the threshold each reading was judged by, a value > 0
being a hit either way), and a subclass turns them into goals (``think``) and a declaration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm.detection import CurveType, Detector
from swarm.planner import plan_path
from swarm.response import SensorType
from swarm.robot import DECLARED, MOVING, Observation, Robot, StepOutput
from swarm.wire import MeasurementsMessage, Message


@dataclass(frozen=True)
class Hit:
    """One reading as a detection: when, where, by which robot, hit or miss, and its drop."""

    t_s: float
    xy: np.ndarray
    robot: int
    hit: bool


class BaselineRobot(Robot):
    """The common part of a baseline robot; subclasses implement ``think`` (and may override
    ``estimate``, ``final_belief`` and ``credible_cells``)."""

    SHARE_PERIOD_S = 2.0  # a batch of hits and misses this often

    def __init__(self, *args, wind_rng: np.random.Generator | None = None, **kwargs):
        super().__init__(*args, **kwargs)
        self._wind_rng = wind_rng  # the anemometer's own stream (swarm.anemometer), if it has one
        s = self.sensor_params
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
        self.phase = MOVING

    # ----------------------------------------------------------------- sensing
    def _sense(self, obs: Observation) -> None:
        self._sense_readings(obs, self._detect)
        if len(obs.sample_t_s) and obs.wind_mps is not None:
            self.sense_wind(obs.sample_t_s, obs.wind_mps)

    def _detect(self, t_s: float, pos: np.ndarray, value: float) -> None:
        hit, _ = self.detector.update(t_s, value)
        h = Hit(t_s, np.asarray(pos, dtype=float).copy(), self.id, bool(hit))
        self.detections.append(h)
        self._own_new.append(h)
        self.on_detection(h)

    def sense_wind(self, t_s: np.ndarray, wind_mps: np.ndarray) -> None:
        """The world's wind at the samples (K, 2): a method with an anemometer reads it."""

    def on_detection(self, h: Hit) -> None:
        """A reading became a detection (own, or a peer's): a subclass may update its model."""

    # --------------------------------------------------------------- messages
    def _receive(self, inbox: list[Message]) -> None:
        peers_meas = [m for m in inbox if isinstance(m, MeasurementsMessage)]
        super()._receive([m for m in inbox if not isinstance(m, MeasurementsMessage)])
        for msg in peers_meas:
            if msg.sender == self.id or msg.sender not in self.team:
                continue
            have = self._meas_have.setdefault(msg.sender, set())
            if msg.iteration in have:
                continue  # a recovered copy of a batch already taken
            have.add(msg.iteration)
            for xy, v in zip(msg.positions_m, msg.values):
                h = Hit(msg.t_sim, np.asarray(xy, dtype=float), msg.sender, bool(v > 0))
                self.detections.append(h)
                self.peer_detection(h, float(v))

    def peer_detection(self, h: Hit, value: float) -> None:
        """A peer's detection arrived (``value``: its batch's value, > 0 for a hit)."""
        self.on_detection(h)

    def _note_lost(self, lost: list[Message]) -> None:
        for msg in lost:
            if isinstance(msg, MeasurementsMessage):
                self._dropped.add((msg.sender, "meas", msg.iteration))

    def _batch(self, t_s: float) -> list[Message]:
        """The robot's hits and misses since its last batch, every SHARE_PERIOD_S."""
        if t_s < self._next_batch_s or not self._own_new:
            return []
        self._next_batch_s = t_s + self.SHARE_PERIOD_S
        pos = np.array([h.xy for h in self._own_new]).reshape(-1, 2)
        vals = np.array([1.0 if h.hit else 0.0 for h in self._own_new])
        self._own_new = []
        self.iteration += 1  # a baseline's iteration counts its batches (the recovery key)
        return [MeasurementsMessage(self.id, self._next_seq(), t_s, self.iteration, pos, vals)]

    # ---------------------------------------------------------------- planning
    def go_to(self, pose: np.ndarray, goal_xy) -> bool:
        """Plan a path from ``pose`` to ``goal_xy``; False when there is none."""
        goal = np.asarray(goal_xy, dtype=float).reshape(2)
        path = plan_path(self._inflated, np.asarray(pose[:2], dtype=float), goal)
        self._goal = goal
        self._path = None if path is None else np.asarray(path, dtype=float)
        self._path_index = 0
        self._holding = self._diverted = False
        return path is not None

    def declare(self, xy) -> None:
        self.declared_xy = np.asarray(xy, dtype=float).reshape(2).copy()
        self.phase = DECLARED
        self._path = None

    def is_free(self, xy) -> bool:
        """Whether a robot fits at ``xy`` (the planner's inflated map)."""
        occ = self._inflated
        j, i = int(xy[1] // occ.cell_size_m), int(xy[0] // occ.cell_size_m)
        return 0 <= j < occ.solid.shape[0] and 0 <= i < occ.solid.shape[1] and not occ.solid[j, i]

    def think(self, obs: Observation, arrived: bool) -> None:
        """Choose the next goal (``go_to``) or declare (``declare``); ``arrived``: the robot
        reached its goal (or has none)."""
        raise NotImplementedError

    # -------------------------------------------------------------------- step
    def _advance(self, obs: Observation, inbox: list[Message], alive: frozenset[int] | None) -> StepOutput:
        self._receive(inbox)
        self._sense(obs)
        if alive is not None:
            self._alive = frozenset(alive)
        outbox: list[Message] = []
        if not self._started:
            self._started = True
            self._phase_start_s = obs.t_s
        outbox += self._batch(obs.t_s)
        if obs.t_s >= self._next_state_s:
            self._next_state_s = obs.t_s + self.params.state_period_s
            outbox.append(self._state(obs))
        if self.phase == DECLARED:
            return StepOutput(np.zeros(2), outbox)
        self._traffic(obs)
        command, arrived = self._drive(obs)
        self.think(obs, arrived)
        if self.phase == DECLARED:
            outbox.append(self._state(obs))
            return StepOutput(np.zeros(2), outbox)
        if arrived:
            command, _ = self._drive(obs)
        return StepOutput(command, outbox)
