"""A fifth method, defined outside the project: the test of swarm/methods' plug-in path copies
this module into a folder with an entry point of ``gsl_swarm.methods`` and flies it in both
runtimes (tests/swarm/test_method_plugin.py).

Sweep: every robot visits the free candidate cells nearest to the map's corners, a different
corner first for each robot, remembers where its sensor read the most, shares that reading with
its peers (a ``meas`` batch of one) at every corner, and declares the team's best reading's place
once it has visited every corner. Readings of different units are not comparable, which is why
nobody would use it; what it shows is that a method needs nothing but this module.
"""

from __future__ import annotations

import numpy as np

from swarm.methods.base import DECLARED, Method
from swarm.wire import MeasurementsMessage


class Sweep(Method):
    name = "toy-sweep"
    label = "Sweep (a test's method)"
    short = "SW"

    def __init__(self, robot, wind_rng=None):
        super().__init__(robot, wind_rng)
        centers = robot.grid.centers_m()
        lo, hi = centers.min(axis=0), centers.max(axis=0)
        corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
        nearest = [centers[int(np.argmin(np.hypot(*(centers - c).T)))] for c in corners]
        k = robot.team.index(robot.id) % 4
        self.waypoints = nearest[k:] + nearest[:k]
        self.best: tuple[float, np.ndarray] | None = None  # (value, where) of the team's best reading
        self._started = False

    def take(self, t_s, pos, value):
        if self.best is None or value > self.best[0]:
            self.best = (float(value), np.asarray(pos, dtype=float).copy())

    def receive(self, msg):
        if isinstance(msg, MeasurementsMessage) and msg.values.size:
            self.take(msg.t_sim, msg.positions_m[0], float(msg.values[0]))
        return True

    def advance(self, obs, rejoined):
        robot = self.robot
        out = robot.periodic_state(obs)
        if self.phase == DECLARED:
            return np.zeros(2), out
        if not self._started:
            self._started = True
            robot.go_to(obs.pose, self.waypoints[0])
        robot.traffic(obs)
        command, arrived = robot.drive(obs)
        if arrived:
            self.waypoints.pop(0)
            if self.best is not None:
                self.iteration += 1
                value, where = self.best
                out.append(
                    MeasurementsMessage(
                        robot.id, robot.next_seq(), obs.t_s, self.iteration, where[None], np.array([value])
                    )
                )
            if not self.waypoints:
                self.declared_xy = None if self.best is None else self.best[1]
                self.phase = DECLARED
                out.append(robot.state_message(obs))
                return np.zeros(2), out
            robot.go_to(obs.pose, self.waypoints[0])
        return command, out

    def final_belief(self):
        n = self.robot.grid.n_candidates
        log_b = np.full(n, -np.inf)
        if self.best is None:
            return np.full(n, -np.log(n))
        log_b[int(np.argmin(np.hypot(*(self.robot.grid.centers_m() - self.best[1]).T)))] = 0.0
        return log_b
