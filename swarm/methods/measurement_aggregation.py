"""Measurement Aggregation, the paper's baseline: the robots share their readings (``meas``
batches) and every robot ranks the team's readings as one set, so the team's belief is the one
pooled estimate; readings taken while a robot waits for its peers are held back to the next
iteration, so every robot decides on the same pool."""

from __future__ import annotations

import numpy as np

from swarm import fusion
from swarm.methods.base import Want
from swarm.methods.rank import RankSearch
from swarm.wire import BeliefMessage, MeasurementsMessage, Message


class MeasurementAggregation(RankSearch):
    name = "measurement-aggregation"
    label = "Measurement Aggregation"
    short = "MA"
    paper = True

    def __init__(self, robot, wind_rng=None):
        super().__init__(robot, wind_rng)
        self._unshared: list[tuple[np.ndarray, float]] = []  # own readings not yet sent
        self._meas_have: dict[int, set[int]] = {}  # iterations of each peer's batches taken

    def holds_while_waiting(self) -> bool:
        return True

    def add_reading(self, pos: np.ndarray, value: float) -> None:
        super().add_reading(pos, value)
        self._unshared.append((np.asarray(pos, dtype=float), float(value)))

    def receive(self, msg: Message) -> bool:
        if not isinstance(msg, MeasurementsMessage):
            return super().receive(msg)
        have = self._meas_have.setdefault(msg.sender, set())
        if msg.iteration in have:
            return True  # a recovered copy of a batch already pooled
        have.add(msg.iteration)
        preds = self.robot.table.predict(msg.positions_m)
        for z, p in zip(msg.values, preds):
            self.estimator.add(float(z), p, stream=msg.sender)
        return True

    def lost(self, msg: Message) -> Want | None:
        if isinstance(msg, MeasurementsMessage):
            return (msg.sender, "meas", msg.iteration)
        return super().lost(msg)

    def has(self, want: Want) -> bool:
        peer, kind, iteration = want
        if kind == "meas":
            return iteration in self._meas_have.get(peer, set())
        return super().has(want)

    def shares(self, t_s: float) -> list[Message]:
        if not self._unshared:
            return []
        pos = np.array([p for p, _ in self._unshared])
        vals = np.array([v for _, v in self._unshared])
        self._unshared = []
        robot = self.robot
        return [MeasurementsMessage(robot.id, robot.next_seq(), t_s, self.iteration, pos, vals)]

    def fused(self, shares: dict[int, BeliefMessage], used: tuple[int, ...]) -> np.ndarray:
        # the pooled set now holds every robot's readings up to its share of this iteration
        # (readings taken while waiting are held back), so every robot gets the same belief
        return fusion.normalize_log(self.estimator.log_belief())
