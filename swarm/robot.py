"""One robot: the parts every localization method shares, with the method it flies.

The robot owns its sensor (the MOX transfer function over the concentrations its drivers
report) and the sensor's health check, its peers' state messages, the traffic rule and the path
follower, the recovery of lost messages (swarm.recovery), its sequence numbers and its
end-of-mission report, and its bumper: a stall seen in its own odometry marks an obstacle its map
lacks (``Robot._bumper``). What it does with its readings and its peers' beliefs or batches — the
estimate, the decision, the goal, what it shares — is its method's (swarm/methods/, one module a
method). Pure: ``Robot.step`` takes an observation and the messages that arrived, and returns a
motion command and the messages to send; time is the simulated time the observation carries.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from swarm.grids import BeliefGrid, OccupancyGrid, PredictionTable
from swarm.methods import method_class
from swarm.methods.base import CREDIBLE_MASS, DECLARED, MOVING, WAITING, BeliefPoison, IterationRecord, Method, Want
from swarm.observation import Observation
from swarm.params import RobotParams
from swarm.planner import Manoeuvre, WaypointController, inflate, plan_among_robots, plan_path
from swarm.recovery import RecoveryRequest
from swarm.sensor import SensorParams, sensor_init, sensor_update
from swarm.wire import BELIEF_CODECS, DEFAULT_BELIEF_CODEC, Message, ReportMessage, StateMessage

__all__ = ["BeliefPoison", "DECLARED", "MOVING", "WAITING", "IterationRecord", "Observation", "Robot", "StepOutput"]

DEFAULT_RADIUS_M = 0.07  # a Khepera IV; the build passes the world's robot body (world.kinematics)
BUMP_STILL_M = 1e-4  # a control period's displacement below this is no motion (the bumper's stall)

log = logging.getLogger("gsl.robot")


@dataclass(frozen=True)
class StepOutput:
    command: np.ndarray  # (2,) linear m/s, angular rad/s
    outbox: list[Message]
    # peers' messages to fetch again (swarm.recovery); the runtime hands the replies to the next step
    requests: list[RecoveryRequest] = field(default_factory=list)


class Robot:
    """One member of the team, flying ``method`` (a name of the swarm.methods registry).
    ``team`` lists every robot id, this one included."""

    RECOVER_MAX = 8  # recovery requests per step at most

    def __init__(
        self,
        robot_id: int,
        team: tuple[int, ...],
        params: RobotParams,
        grid: BeliefGrid,
        occupancy: OccupancyGrid,
        table: PredictionTable,
        sensor: SensorParams,
        rng: np.random.Generator,
        *,
        method: str,
        belief_codec: str = DEFAULT_BELIEF_CODEC,
        radius_m: float = DEFAULT_RADIUS_M,
        poison: BeliefPoison | None = None,
        wind_rng: np.random.Generator | None = None,
    ):
        if robot_id not in team:
            raise ValueError(f"robot {robot_id} is not in its team {team}")
        if table.values.shape[1] != grid.n_candidates * table.n_models:
            raise ValueError(
                f"prediction table has {table.values.shape[1]} columns for {table.n_models} model(s), "
                f"belief grid {grid.n_candidates} candidates"
            )
        if belief_codec not in BELIEF_CODECS:
            raise ValueError(f"belief_codec must be one of {', '.join(BELIEF_CODECS)}, got {belief_codec!r}")
        self.id = robot_id
        self.team = tuple(sorted(team))
        self.params = params
        self.grid = grid
        self.occupancy = occupancy
        self.table = table
        self.sensor_params = sensor
        self.belief_codec = belief_codec
        self.radius_m = float(radius_m)
        self.poison = poison
        self.rng = rng
        self._sensor = sensor_init(sensor, rng)
        self.inflated = inflate(occupancy, self.radius_m + params.inflation_margin_m)
        self._controller = WaypointController()
        self._seq = 0
        self._alive: frozenset[int] | None = None  # None: every robot of the team is alive
        self._ever_alive: frozenset[int] = frozenset()  # every robot the runtime has said was alive
        self.peer_states: dict[int, StateMessage] = {}
        self._next_state_s = 0.0
        self._next_traffic_s = 0.0
        self.goal: np.ndarray | None = None  # where the robot is heading (or parked)
        self._path: np.ndarray | None = None
        self._path_index = 0
        self._holding = False  # the traffic rule says wait
        self._diverted = False  # following a retreat or detour path
        self.readings: list[tuple[float, float, float, float]] = []  # (t_s, x_m, y_m, value)
        self.messages_malformed = 0
        self.sensor_failed = False  # the health check found the sensor stuck
        # recovery: (peer, kind, iteration) -> (next ask time, asks so far, seen dropped)
        self._wants: dict[Want, tuple[float, int, bool]] = {}
        self._dropped: set[Want] = set()  # shares the link model dropped, not yet in
        self.recovery_requests = 0
        # the bumper (Robot._bumper): the last step's position and forward command, the stalled
        # steps in a row, the cells learned solid (None: none yet) and the obstacles learned
        self._last_xy: tuple[float, float] | None = None
        self._last_v = 0.0
        self._stalled = 0
        self._learned: np.ndarray | None = None
        self.bumps = 0
        self.method: Method = method_class(method)(self, wind_rng=wind_rng)

    # ------------------------------------------------- what the method keeps, as the runtimes read it
    @property
    def phase(self) -> str:
        return self.method.phase

    @property
    def iteration(self) -> int:
        return self.method.iteration

    @property
    def history(self) -> list[IterationRecord]:
        return self.method.history

    @property
    def declared_xy(self) -> np.ndarray | None:
        return self.method.declared_xy

    @property
    def final_entropy_nats(self) -> float:
        return self.method.final_entropy_nats

    @property
    def share_timeouts(self) -> int:
        return self.method.share_timeouts

    def estimate(self) -> tuple[np.ndarray, bool]:
        """(x, y) of the source estimate and whether it was declared (the method's)."""
        return self.method.estimate()

    def final_belief(self) -> np.ndarray:
        """The (N_e,) log belief the estimate comes from (the method's)."""
        return self.method.final_belief()

    def local_belief(self) -> np.ndarray:
        """The robot's own belief before fusion with its peers' (the method's)."""
        return self.method.local_belief()

    def credible_cells(self, mass: float = CREDIBLE_MASS) -> np.ndarray:
        """Candidate indices of the ``mass`` credible region of :meth:`final_belief`."""
        return self.method.credible_cells(mass)

    # ----------------------------------------------------------------- sensing
    def _sense(self, obs: Observation) -> None:
        """Run the sensor over the observation's samples (or take the drivers' measured readings
        as they are); each reading goes to the health check and then to the method, in time
        order; then the wind, where the runtime has it."""
        if len(obs.sample_t_s) == 0:
            return
        if obs.values is None:
            self._sensor, readings = sensor_update(
                self._sensor, obs.sample_t_s, obs.concentration_ppm, self.sensor_params, self.rng
            )
            taken = zip(readings.times_s, readings.values, readings.sample_index)
        else:  # measured by the drivers: each sample is a reading
            taken = zip(obs.sample_t_s, obs.values, range(len(obs.sample_t_s)))
        for t_s, value, index in taken:
            pos = obs.positions_m[index]
            self.readings.append((float(t_s), float(pos[0]), float(pos[1]), float(value)))
            k = self.params.stuck_readings
            if (
                k
                and not self.sensor_failed
                and not self.sensor_params.calibrated
                and len(self.readings) >= k
                and len({r[3] for r in self.readings[-k:]}) == 1
            ):
                self.sensor_failed = True
            self.method.take(float(t_s), pos, float(value))
        if obs.wind_mps is not None:
            self.method.sense_wind(obs.sample_t_s, obs.wind_mps, obs.positions_m)

    # --------------------------------------------------------------- messages
    def _receive(self, inbox: list[Message]) -> None:
        for msg in inbox:
            if msg.sender == self.id or msg.sender not in self.team:
                continue
            if isinstance(msg, StateMessage):
                prev_state = self.peer_states.get(msg.sender)
                if prev_state is None or msg.seq > prev_state.seq:
                    self.peer_states[msg.sender] = msg
            elif not self.method.receive(msg):
                self.messages_malformed += 1

    def next_seq(self) -> int:
        """The sequence number of the robot's next message (one counter for everything it sends)."""
        self._seq += 1
        return self._seq

    def state_message(self, obs: Observation) -> StateMessage:
        """The robot's state now: its pose, its goal and whether it declared."""
        goal = np.full(2, np.nan) if self.goal is None else self.goal.copy()
        status = "declared" if self.method.phase == DECLARED else "searching"
        return StateMessage(
            self.id, self.next_seq(), obs.t_s, self.method.iteration, np.asarray(obs.pose, float).copy(), goal, status
        )

    def periodic_state(self, obs: Observation) -> list[Message]:
        """The state message, once every ``state_period_s``."""
        if obs.t_s < self._next_state_s:
            return []
        self._next_state_s = obs.t_s + self.params.state_period_s
        return [self.state_message(obs)]

    def live_team(self) -> tuple[int, ...]:
        """The robots the team plans with: every robot, or the live ones when the runtime says."""
        if self._alive is None:
            return self.team
        return tuple(r for r in self.team if r in self._alive or r == self.id)

    # ---------------------------------------------------------------- recovery
    def _published(self, want: Want) -> bool:
        """Whether the peer's latest state says it has published the share ``want`` names: it is
        past that iteration, or it declared at it (a robot shares an iteration's belief or batch
        before it decides it). A peer still on its way to its goal has nothing to give yet, so the
        safety net does not ask it (issue 29: no request for what does not exist)."""
        peer, _, iteration = want
        st = self.peer_states.get(peer)
        return st is not None and (st.iteration > iteration or (st.iteration == iteration and st.status == "declared"))

    def _recovery(self, t_s: float) -> list[RecoveryRequest]:
        """This step's requests: a dropped share at once, then with back-off until it is in; what
        the method still waits for after recover_poll_s, every recover_poll_s, once the peer's
        state says the share exists (``_published``)."""
        if not self.params.recovery or self.method.phase == DECLARED:
            self._wants, self._dropped = {}, set()
            return []
        p = self.params
        self._dropped = {w for w in self._dropped if not self.method.has(w)}
        wants: dict[Want, tuple[float, int, bool]] = {}
        for want in sorted(self._dropped):
            prev = self._wants.get(want)
            # a drop restarts the back-off of a want the safety net was polling for
            wants[want] = prev if prev is not None and prev[2] else (t_s, 0, True)
        for want in self.method.waited_for():
            if not self.method.has(want):
                wants.setdefault(want, self._wants.get(want, (t_s + p.recover_poll_s, 0, False)))
        out: list[RecoveryRequest] = []
        for want, (next_s, asks, dropped) in wants.items():
            if t_s >= next_s and len(out) < self.RECOVER_MAX and (dropped or self._published(want)):
                out.append(RecoveryRequest(*want))
                wait = min(p.recover_retry_s * 2**asks, p.recover_retry_max_s) if dropped else p.recover_poll_s
                wants[want] = (t_s + wait, asks + 1, dropped)
        self._wants = wants
        self.recovery_requests += len(out)
        return out

    # ------------------------------------------------------------ motion and traffic
    def go_to(self, pose: np.ndarray, goal_xy) -> bool:
        """Plan a path from ``pose`` to ``goal_xy`` (the goal is set either way); False when
        there is none."""
        goal = np.asarray(goal_xy, dtype=float).reshape(2)
        path = plan_path(self.inflated, np.asarray(pose[:2], dtype=float), goal)
        self.goal = goal
        self._path = None if path is None else np.asarray(path, dtype=float)
        self._path_index = 0
        self._holding = self._diverted = False
        return path is not None

    def park(self, xy) -> None:
        """Stop where the robot is: ``xy`` is its goal until the method sets another."""
        self.goal = np.asarray(xy, dtype=float).reshape(2).copy()
        self._path = None
        self._holding = self._diverted = False

    def drop_path(self) -> None:
        """Forget the path (the goal stays, for the state messages)."""
        self._path = None

    def is_free(self, xy) -> bool:
        """Whether a robot fits at ``xy`` (the planner's inflated map)."""
        occ = self.inflated
        j, i = int(xy[1] // occ.cell_size_m), int(xy[0] // occ.cell_size_m)
        return 0 <= j < occ.solid.shape[0] and 0 <= i < occ.solid.shape[1] and not occ.solid[j, i]

    def traffic(self, obs: Observation) -> None:
        """Every traffic period: plan around robots within reach, with the planner's yield rule
        (the higher id gives way; a parked robot gives way to a travelling one), so two robots
        never wait on each other."""
        if self.goal is None or obs.t_s < self._next_traffic_s:
            return
        self._next_traffic_s = obs.t_s + self.params.traffic_period_s
        near = [
            st
            for r, st in sorted(self.peer_states.items())
            if st.status != "declared" and math.hypot(*(st.pose[:2] - obs.pose[:2])) < self.params.traffic_distance_m
        ]
        if not near:
            if self._holding or self._diverted:
                path = plan_path(self.inflated, obs.pose[:2], self.goal)
                self._path = None if path is None else np.asarray(path, dtype=float)
                self._path_index = 0
                self._holding = self._diverted = False
            return
        goals = np.array([st.goal_xy if np.all(np.isfinite(st.goal_xy)) else st.pose[:2] for st in near])
        plan = plan_among_robots(
            self.inflated,
            self.id,
            obs.pose[:2],
            self.goal,
            [st.sender for st in near],
            np.array([st.pose[:2] for st in near]),
            goals,
        )
        self._holding = plan.manoeuvre == Manoeuvre.WAIT
        self._diverted = plan.manoeuvre == Manoeuvre.RETREAT or self._holding
        if plan.path is not None:
            self._path = np.asarray(plan.path, dtype=float)
            self._path_index = 0

    def drive(self, obs: Observation) -> tuple[np.ndarray, bool]:
        """(command, arrived at the goal) following the current path."""
        if self._holding or self._path is None:
            return np.zeros(2), self._path is None and not self._holding
        v, w, self._path_index, done = self._controller.command(obs.pose, self._path, self._path_index)
        if done:
            self._path = None
            return np.zeros(2), not self._diverted
        return np.array([v, w]), False

    # ------------------------------------------------------------------ bumper
    def bump_reach_m(self) -> float:
        """How far a peer's last known pose may lie from a stall's contact point for the stall to
        be that robot's, not an obstacle's: two bodies (the peer's centre is within 2 r of the
        robot's when the world stops it) plus half the traffic distance, for the staleness of a
        state message (one every state_period_s; a lost one makes it older) and a side contact."""
        return 2 * self.radius_m + 0.5 * self.params.traffic_distance_m

    def _bumper(self, obs: Observation) -> None:
        """A bumper from odometry: the robot commanded a forward speed for ``bump_stall_steps``
        control periods in a row and its position did not move (the world stops a body that would
        touch a solid; only its heading turns). Unless a peer's last known pose is within
        :meth:`bump_reach_m` of the contact point — then it is a robot, and the traffic rule's —
        the robot marks the obstacle on its own map and replans (:meth:`_bump`)."""
        k = self.params.bump_stall_steps
        if not k:
            return
        x, y = float(obs.pose[0]), float(obs.pose[1])
        last = self._last_xy
        if last is not None and self._last_v > 0 and math.hypot(x - last[0], y - last[1]) < BUMP_STILL_M:
            self._stalled += 1
        else:
            self._stalled = 0
        if self._stalled >= k:
            self._stalled = 0
            self._bump(obs)

    def _bump(self, obs: Observation) -> None:
        """The robot is pushing against something at ``contact`` = pose + (radius + one cell) ×
        heading: a peer near it (nothing to learn), or an obstacle its map lacks. Then the cells
        whose centre lies within one cell of the contact point become solid on the robot's own map
        (kept for the rest of the mission; the map is the robot's copy, never its peers' or the
        knowledge's) and it replans to its goal; a goal in a learned obstacle, no path, or a stall
        that teaches nothing new (every such cell already solid) ends the trip: the robot stops
        and reports arrival, as after a failed plan (``drive``), and its method moves on."""
        occ = self.occupancy
        h = occ.cell_size_m
        x, y, heading = (float(v) for v in obs.pose[:3])
        reach = self.radius_m + h
        cx, cy = x + reach * math.cos(heading), y + reach * math.sin(heading)
        near = self.bump_reach_m()
        if any(math.hypot(st.pose[0] - cx, st.pose[1] - cy) < near for st in self.peer_states.values()):
            return
        ny, nx = occ.shape
        ci = min(max(int(cx // h), 0), nx - 1)
        cj = min(max(int(cy // h), 0), ny - 1)
        i0, i1 = max(ci - 2, 0), min(ci + 3, nx)
        j0, j1 = max(cj - 2, 0), min(cj + 3, ny)
        xc = (np.arange(i0, i1) + 0.5) * h
        yc = (np.arange(j0, j1) + 0.5) * h
        disk = np.zeros(occ.shape, dtype=bool)
        disk[j0:j1, i0:i1] = np.hypot(xc[None, :] - cx, yc[:, None] - cy) <= h * (1 + 1e-9)
        if 0 <= cx < nx * h and 0 <= cy < ny * h:
            disk[cj, ci] = True  # the contact point's own cell, whatever the disk's rounding
        new = disk & ~occ.solid
        if not new.any():
            log.info(
                "robot %d at t=%.1f s stalled at (%.2f, %.2f) m against what its map has: gives up its goal",
                self.id,
                obs.t_s,
                x,
                y,
            )
            self._give_up()
            return
        self.occupancy = OccupancyGrid(cell_size_m=h, solid=occ.solid | new)
        self._learned = new if self._learned is None else self._learned | new
        self.inflated = inflate(self.occupancy, self.radius_m + self.params.inflation_margin_m)
        self.bumps += 1
        log.info(
            "robot %d at t=%.1f s bumped into an obstacle its map lacks at (%.2f, %.2f) m, pose (%.2f, %.2f) m: "
            "%d cells learned (bump %d)",
            self.id,
            obs.t_s,
            cx,
            cy,
            x,
            y,
            int(new.sum()),
            self.bumps,
        )
        if self.goal is None:
            self._give_up()
            return
        gj = min(max(int(self.goal[1] // h), 0), ny - 1)
        gi = min(max(int(self.goal[0] // h), 0), nx - 1)
        if self._learned[gj, gi] or not self.go_to(obs.pose, self.goal):
            self._give_up()

    def _give_up(self) -> None:
        """No path to follow (the goal stays, for the state messages): ``drive`` stops the robot
        and reports arrival, as after a failed plan."""
        self._path = None
        self._holding = self._diverted = False

    def giving_way(self) -> bool:
        """Whether the robot follows a path the traffic rule gave it (or still has a path) while
        its method holds it at its goal."""
        return self._diverted or self._path is not None

    # ------------------------------------------------------------------ report
    def report(self, t_s: float, bytes_sent: int, messages_dropped: int) -> ReportMessage:
        """The robot's end-of-mission account; the runtime supplies its traffic counters."""
        xy, declared = self.estimate()
        return ReportMessage(
            self.id,
            self.next_seq(),
            t_s,
            self.iteration,
            declared,
            xy,
            float(self.final_entropy_nats),
            len(self.readings),
            int(bytes_sent),
            int(messages_dropped),
            int(self.messages_malformed),
            credible_cells=self.credible_cells(),
            recovery_requests=self.recovery_requests,
            share_timeouts=self.share_timeouts,
            model_fit=self.method.model_fit(),
            wind_fit=self.method.wind_fit(),
            bumps=self.bumps,
        )

    # -------------------------------------------------------------------- step
    def step(
        self,
        obs: Observation,
        inbox: list[Message],
        alive: frozenset[int] | None = None,
        lost: Sequence[Message] = (),
    ) -> StepOutput:
        """Advance the robot by one control period. ``alive``: the robots the runtime knows to be
        alive (the swarm's liveliness; None = all, as in the batch runtime). ``inbox``: the
        messages delivered since the last step, recovered ones (swarm.recovery) after them;
        ``lost``: the beliefs and batches the runtime's link model dropped instead."""
        for msg in lost:
            want = self.method.lost(msg)
            if want is not None:
                self._dropped.add(want)
        self._receive(inbox)
        self._sense(obs)
        rejoined: frozenset[int] = frozenset()
        if alive is not None:
            alive = frozenset(alive)
            if self._alive is not None:
                # back to life: alive now, not at the last step, alive at some step before. A peer the
                # runtime names for the first time (the world saw its token after the mission had
                # started) has been subscribed since its hello and missed nothing: no re-share
                rejoined = ((alive - self._alive) & self._ever_alive) - {self.id}
            self._alive = alive
            self._ever_alive |= alive
        self._bumper(obs)
        command, outbox = self.method.advance(obs, rejoined)
        if self.params.bump_stall_steps:
            self._last_xy = (float(obs.pose[0]), float(obs.pose[1]))
            self._last_v = float(command[0])
        return StepOutput(command, outbox, self._recovery(obs.t_s))
