"""The robot node on a driver (docs/protocol.md §8): the same robot core and the same peer
protocol, with its body, pose and sensor owned by a driver process instead of the world.

A driver (``swarm-driver --sim``, a ROS 2 bridge, or a real robot's own driver) publishes the
body's pose estimate (``odom``) and its raw sensors — the gas sensor's measured value in its own
unit (``gas``: V, Ω, or ppm for a calibrated instrument) and, where fitted, an anemometer
(``wind``) — each stamped with the driver's clock, and takes velocity commands (``drive``).
``DriverLink`` keeps what the driver reported and turns it into the robot's ``Observation``: the
readings in the sensor's unit (a resistance through the sensor type's load circuit, so the
robot's own rank features are computed as in simulation), each at the position the robot
*believed* it was at when it was taken (the pose estimate interpolated at the reading's time).

``DriverRobotMachine`` runs without lockstep and without the world's clock: it steps whenever
its driver's clock has moved on by a control period (an ``odom`` at or after the next step's
time), on whatever has arrived by then — peers' beliefs as they come, late ones at the next
step, readings that arrive late with their own times — and sends its command to its driver.
Its phases: ``peers`` (every peer's liveliness token and the driver's first pose, both within
``NodeTimeouts.start_s``) → ``drive`` (the steps) → ``report`` → ``done``. The mission ends for a
robot when the world (a simulation's referee) says so with a ``done`` clock, when it and every
live peer have declared, or at ``max_time_s`` of its driver's clock. A driver whose pose is
stale (no ``odom`` for ``DriverTimeouts.pose_stale_s`` wall seconds) is a fault: the robot
stops its body, leaves the team (``Leave``: its liveliness token is withdrawn, so the peers'
allocation goes on without it), reports and exits with code 3.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from swarm.linkloss import ReceiverLinks
from swarm.node.machine import PEERS, Event, Leave, NodeTimeouts, RobotMachine, WorldLost
from swarm.observation import Observation
from swarm.radio import Walls
from swarm.recovery import RecoveryLinks
from swarm.robot import DECLARED, Robot
from swarm.sensor import SensorParams
from swarm.wire import DriveCommand, GasReadings, Odometry, ProtocolError, WindReadings, Wire

DRIVE = "drive"  # the machine's phase of the steps


@dataclass(frozen=True)
class DriverTimeouts:
    """Bounded waits of a robot on a driver (wall seconds; docs/protocol.md §8)."""

    pose_stale_s: float = 2.0  # no odometry this long: the driver is faulty, the robot leaves
    keep_poses_s: float = 60.0  # the pose history kept to place late readings (driver-clock s)


# ------------------------------------------------------------------------ events, actions
@dataclass(frozen=True)
class DriverSample:
    """A payload on one of this robot's driver keys (odom, gas, wind)."""

    key: str
    payload: bytes


# --------------------------------------------------------------------------- the link
class DriverLink:
    """What robot ``robot_id``'s driver has reported, decoded and checked, until the next step
    takes it. ``sensor``: the robot's sensor type (its unit, and the load circuit that turns a
    resistance into the voltage the robot's features are computed from)."""

    def __init__(self, wire: Wire, robot_id: int, sensor: SensorParams, keep_poses_s: float = 60.0):
        self.wire, self.id, self.sensor = wire, robot_id, sensor
        self.keep_poses_s = keep_poses_s
        self._poses: deque[tuple[float, np.ndarray]] = deque()
        self._readings: list[tuple[float, float]] = []  # (driver t, value in the sensor's unit), not yet taken
        self._wind: list[tuple[float, np.ndarray]] = []
        self._last_reading_t = -np.inf
        self._last_wind_t = -np.inf
        self.heard_at: float | None = None  # wall time of the last odometry
        self.malformed = 0  # undecodable, or not this robot's, or in a unit the sensor cannot take
        self.stale = 0  # odometry or readings older than what was already taken
        self.readings_in = 0
        self.problems: list[str] = []  # what was wrong with each refused payload, for the log

    @property
    def t(self) -> float | None:
        """The driver's clock as of its last pose estimate (None before the first)."""
        return self._poses[-1][0] if self._poses else None

    @property
    def pose(self) -> np.ndarray | None:
        return self._poses[-1][1].copy() if self._poses else None

    def take(self, key: str, payload: bytes, now: float) -> None:
        """One payload of the driver's (``now``: the wall clock, for the pose's staleness)."""
        try:
            msg = self.wire.decode(key, payload)
            if getattr(msg, "sender", None) != self.id or not isinstance(msg, (Odometry, GasReadings, WindReadings)):
                raise ProtocolError(key, getattr(msg, "sender", None), f"not a report of robot {self.id}'s driver")
            if isinstance(msg, GasReadings):
                values = self.to_sensor_unit(msg.unit, msg.values, key)
        except ProtocolError as exc:
            self.malformed += 1
            self.problems.append(str(exc))
            return
        if isinstance(msg, Odometry):
            if self._poses and msg.t_sim <= self._poses[-1][0]:
                self.stale += 1
                return
            self._poses.append((float(msg.t_sim), np.asarray(msg.pose, dtype=float).copy()))
            while len(self._poses) > 2 and self._poses[0][0] < msg.t_sim - self.keep_poses_s:
                self._poses.popleft()
            self.heard_at = now
        elif isinstance(msg, GasReadings):
            for t, v in zip(msg.sample_t_s, values):
                if t <= self._last_reading_t:
                    self.stale += 1
                    continue
                self._readings.append((float(t), float(v)))
                self._last_reading_t = float(t)
                self.readings_in += 1
        else:
            for t, w in zip(msg.sample_t_s, msg.wind_mps):
                if t <= self._last_wind_t:
                    self.stale += 1
                    continue
                self._wind.append((float(t), np.asarray(w, dtype=float)))
                self._last_wind_t = float(t)

    def to_sensor_unit(self, unit: str, values: np.ndarray, key: str = "") -> np.ndarray:
        """Measured values in the robot's sensor unit: V for an uncalibrated MOX sensor (a
        resistance Rs through the sensor type's divider, V = supply·R_L/(R_L + Rs)), ppm for a
        calibrated instrument. A unit the sensor cannot take is a ProtocolError."""
        values = np.asarray(values, dtype=float)
        p = self.sensor
        if p.calibrated:
            if unit != "ppm":
                raise ProtocolError(key, self.id, f"gas readings in {unit} for a calibrated sensor (ppm expected)")
            return values
        if unit == "V":
            return values
        if unit == "ohm":
            if np.any(values <= 0):
                raise ProtocolError(key, self.id, "a sensing resistance must be > 0 ohm")
            return p.supply_v * p.load_ohm / (p.load_ohm + values)
        raise ProtocolError(key, self.id, f"gas readings in {unit} for an uncalibrated MOX sensor (V or ohm expected)")

    def position_at(self, t: float) -> np.ndarray:
        """Where the robot believed it was at driver time ``t``: its pose estimates interpolated
        (the first or last one outside their span)."""
        ts = np.array([p[0] for p in self._poses])
        xy = np.array([p[1][:2] for p in self._poses])
        return np.array([np.interp(t, ts, xy[:, 0]), np.interp(t, ts, xy[:, 1])])

    def observation(self) -> Observation:
        """Everything reported since the last call, as the robot's observation at the driver's
        clock now: its latest pose, the readings (in time order, placed where the robot believed
        it was) and, where the driver has an anemometer, the wind reading nearest each reading's
        time (within a second; else NaN)."""
        assert self._poses, "no pose from the driver yet"
        readings, self._readings = self._readings, []
        wind, self._wind = self._wind, []
        t = np.array([r[0] for r in readings], dtype=float)
        values = np.array([r[1] for r in readings], dtype=float)
        positions = np.array([self.position_at(ti) for ti in t]).reshape(-1, 2)
        wind_mps = None
        if wind:
            wt = np.array([w[0] for w in wind])
            wv = np.array([w[1] for w in wind]).reshape(-1, 2)
            wind_mps = np.full((t.size, 2), np.nan)
            for i, ti in enumerate(t):
                j = int(np.argmin(np.abs(wt - ti)))
                if abs(wt[j] - ti) <= 1.0:
                    wind_mps[i] = wv[j]
        return Observation(
            t_s=float(self._poses[-1][0]),
            pose=self._poses[-1][1].copy(),
            sample_t_s=t,
            positions_m=positions,
            concentration_ppm=np.full(t.size, np.nan),
            wind_mps=wind_mps,
            values=values,
        )


# ------------------------------------------------------------------------ the machine
class DriverRobotMachine(RobotMachine):
    """``RobotMachine`` on a driver, without lockstep (see the module docstring). ``period_s``:
    the control period (driver-clock s between steps); ``max_time_s``: the mission's limit on
    the driver's clock."""

    def __init__(
        self,
        robot: Robot,
        wire: Wire,
        period_s: float,
        max_time_s: float,
        timeouts: NodeTimeouts = NodeTimeouts(),
        driver_timeouts: DriverTimeouts = DriverTimeouts(),
        links: ReceiverLinks | None = None,
        seed: int = 0,
        now: Callable[[], float] = time.monotonic,
        recovery_links: RecoveryLinks | None = None,
        walls: Walls | None = None,
    ):
        super().__init__(robot, wire, timeouts, links, seed, now, recovery_links, walls)
        self.lockstep = False
        self.period_s = float(period_s)
        self.max_time_s = float(max_time_s)
        self.driver_timeouts = driver_timeouts
        self.driver = DriverLink(wire, self.id, robot.sensor_params, driver_timeouts.keep_poses_s)
        self._phases[PEERS] = self._in_driver_peers
        self._phases[DRIVE] = self._in_drive
        self._next_step_t = -np.inf
        self._world_done = False
        self.faulted = False
        self.steps = 0

    @property
    def wake_at(self) -> float | None:
        if self.phase == DRIVE:
            heard = self.driver.heard_at
            return None if heard is None else heard + self.driver_timeouts.pose_stale_s
        return super().wake_at

    def _take(self, event: Event) -> None:
        if isinstance(event, DriverSample):
            before = self.driver.malformed
            self.driver.take(event.key, event.payload, self._now())
            if self.driver.malformed > before:
                self._log(logging.WARNING, "dropped a driver message: %s", self.driver.problems[-1])
                self.driver.problems.clear()
            return
        super()._take(event)
        if self._clock_raw is not None:  # the world's clock: a simulation's referee may end the mission
            raw, self._clock_raw = self._clock_raw, None
            try:
                self._world_done = self._world_done or self._decode_clock(raw).done
            except ProtocolError as exc:
                self.messages_malformed += 1
                self._log(logging.WARNING, "dropped a malformed clock: %s", exc)

    # ------------------------------------------------------------------------- phases
    def _in_driver_peers(self) -> bool:
        peers = set(self.team) - {self.id}
        pose = self.driver.pose
        if peers <= self._alive and pose is not None:
            self._log(
                logging.INFO,
                "ready: %d peers alive, driver pose (%.2f, %.2f) at t %.2f s; stepping on the driver's clock",
                len(peers),
                *pose[:2],
                self.driver.t,
            )
            self.phase = DRIVE
            return True
        if self._deadline - self._now() <= 0:
            waiting = [f"peers {sorted(peers - self._alive)}"] if not peers <= self._alive else []
            if self.driver.t is None:
                waiting.append(f"a pose from the driver on {self.keys.odom(self.id)}")
            raise WorldLost(f"{' and '.join(waiting)}: nothing within {self.timeouts.start_s:.0f} s")
        return False

    def _in_drive(self) -> bool:
        """Step when the driver's clock reached the next step's time; a stale pose is a fault."""
        now = self._now()
        if self._world_done:
            self._log(logging.INFO, "the world ended the mission at t %.1f s", self.t_sim)
            self._end()
            return True
        heard = self.driver.heard_at
        if heard is not None and now - heard > self.driver_timeouts.pose_stale_s:
            self._fault(now - heard)
            return True
        t = self.driver.t
        if t is None or t < self._next_step_t:
            return False
        self._step_on_driver(t)
        if self._over(t):
            self._end()
            return True
        # hand the step's actions out and take what queued meanwhile (odometry included) before
        # judging the pose's staleness again: a long step is the robot's pause, not the driver's
        return False

    def _over(self, t: float) -> bool:
        """The driver's clock is past the mission's limit, or this robot and every live peer declared."""
        if t >= self.max_time_s:
            self._log(logging.INFO, "the mission's time is up (t %.1f s)", t)
            return True
        if self.robot.phase != DECLARED:
            return False
        live = (self._alive & set(self.team)) - {self.id}
        states = self.robot.peer_states
        return all(p in states and states[p].status == "declared" for p in live)

    def _step_on_driver(self, t: float) -> None:
        """One step at the driver's time ``t`` on what has arrived, then the command to the driver."""
        obs = self.driver.observation()
        self._drain()
        inbox = self._inbox()
        self.tick += 1
        self.steps += 1
        self.t_sim = t
        self._next_step_t = t + self.period_s * (1.0 - 1e-6)
        iteration, phase, asked = self.robot.iteration, self.robot.phase, self.robot.recovery_requests
        out = self.robot.step(obs, inbox, alive=frozenset(self._alive) | {self.id}, lost=self._lost)
        self._share(out.outbox)
        self._relay(t)
        self._serve_queries()
        self._ask(out.requests, asked, t)
        self._drive(out.command)
        self._log_progress(iteration, phase, t)

    def _drive(self, command) -> None:
        msg = DriveCommand(self.id, self._next_seq(), self.t_sim, np.asarray(command, dtype=float))
        self._publish("drive", self.wire.encode(msg))

    def _fault(self, silent_s: float) -> None:
        """The driver's pose is stale: stop the body, leave the team, report."""
        self.faulted = True
        self._log(
            logging.ERROR,
            "no pose from the driver on %s for %.1f s (limit %.1f s): body stopped, leaving the team",
            self.keys.odom(self.id),
            silent_s,
            self.driver_timeouts.pose_stale_s,
        )
        self._drive(np.zeros(2))
        self._out.append(Leave())
        self._end()

    def _end(self) -> None:
        self._drive(np.zeros(2))
        self._start_report()

    def _finish(self) -> None:
        super()._finish()
        if self.driver.malformed or self.driver.stale:
            self._log(
                logging.INFO,
                "driver: %d readings in, %d stale messages ignored, %d malformed dropped",
                self.driver.readings_in,
                self.driver.stale,
                self.driver.malformed,
            )
        if self.faulted:
            self.exit_code = 3


__all__ = ["DRIVE", "DriverLink", "DriverRobotMachine", "DriverSample", "DriverTimeouts", "Leave"]
