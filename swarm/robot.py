"""One robot: sensor, estimator, fusion, allocation and planner composed with the paper's
iteration logic (docs/robot-core.md). Pure: ``Robot.step`` takes an observation and the messages that
arrived, and returns a motion command and the messages to send; time is the simulated time the
observation carries.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from swarm import fusion
from swarm.allocation import Allocation, AllocationParams, allocate
from swarm.baselines.params import InfotaxisParams, SurgeCastParams
from swarm.detection import DetectionParams
from swarm.estimator import EstimatorParams, RankEstimator
from swarm.grids import BeliefGrid, OccupancyGrid, PredictionTable
from swarm.planner import (
    Manoeuvre,
    WaypointController,
    far_goal,
    inflate,
    plan_among_robots,
    plan_path,
    region_goal,
)
from swarm.recovery import RecoveryRequest
from swarm.response import ResponseInverter, ResponseParams, SensorType
from swarm.sensor import SensorParams, sensor_init, sensor_update
from swarm.wire import (
    BELIEF_CODECS,
    DEFAULT_BELIEF_CODEC,
    BeliefMessage,
    MeasurementsMessage,
    Message,
    ReportMessage,
    StateMessage,
    roundtrip_log_belief,
)

BELIEF_SHARING = "belief-sharing"
MEASUREMENT_AGGREGATION = "measurement-aggregation"
SURGE_CAST = "surge-cast"
INFOTAXIS = "infotaxis"
PAPER_METHODS = (BELIEF_SHARING, MEASUREMENT_AGGREGATION)  # the paper's experiment
BASELINES = (SURGE_CAST, INFOTAXIS)  # the field's baselines (swarm/baselines/, docs/baselines.md)
METHODS = PAPER_METHODS + BASELINES
STOP_RULES = ("entropy", "radius")

MOVING, WAITING, DECLARED = "moving", "waiting", "declared"
CREDIBLE_MASS = 0.9  # the credible region the report carries (docs/architecture.md, the result record)


@dataclass(frozen=True)
class RobotParams:
    """How a robot searches (docs/robot-core.md; docs/architecture.md, defaults)."""

    method: str = BELIEF_SHARING
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    response: ResponseParams = field(default_factory=ResponseParams)
    allocation: AllocationParams = field(default_factory=AllocationParams)
    fusion: fusion.FusionParams = field(default_factory=lambda: fusion.FusionParams())
    # the baselines (swarm/baselines/): their detector, surge-cast and infotaxis
    detection: DetectionParams = field(default_factory=DetectionParams)
    surge: SurgeCastParams = field(default_factory=SurgeCastParams)
    infotaxis: InfotaxisParams = field(default_factory=InfotaxisParams)
    # when the team declares: "entropy" (the paper) once the fused belief's entropy is below
    # entropy_threshold_nats; "radius" once at least stop_mass of it lies within stop_radius_m of
    # its most probable cell. Either only after min_iterations; max_iterations ends a mission too
    stop_rule: str = "radius"
    entropy_threshold_nats: float = 1.0
    stop_radius_m: float = 0.5
    stop_mass: float = 0.9
    min_iterations: int = 5
    # a bound only: the radius rule or the time budget ends a mission (30–50 with the entropy rule)
    max_iterations: int = 200
    sense_while_waiting: bool = True
    # when an iteration taught the team less than stall_nats of entropy and the robot's centroid
    # goal is closer than min_leg_m, it goes to the most probable cell of its region at least that
    # far away (swarm.planner.far_goal): a stalled team senses along new paths instead of parking
    # on the same few cells. min_leg_m 0 = the paper
    min_leg_m: float = 1.0
    stall_nats: float = 0.05
    # a robot gives up on reaching its goal after goal_timeout_s and shares where it is; a waiting
    # robot stops waiting for its peers after share_timeout_s, longer than any peer's legitimate
    # trip, so without losses the team always decides on the same beliefs
    goal_timeout_s: float = 60.0
    share_timeout_s: float = 90.0
    # recovery of lost messages (swarm.recovery): a belief (or, Measurement Aggregation, a
    # measurement batch) the runtime's link model dropped is asked for at the next step, then
    # again after recover_retry_s, doubling up to recover_retry_max_s, until it is in; a robot
    # that has waited recover_poll_s for a peer's belief asks for it every recover_poll_s (the
    # safety net for a loss nobody saw); it decides on each peer's belief of its own iteration.
    # False = the paper's protocol: a lost belief costs share_timeout_s
    recovery: bool = True
    recover_retry_s: float = 0.2
    recover_retry_max_s: float = 1.0
    recover_poll_s: float = 10.0
    radius_m: float = 0.07
    inflation_margin_m: float = 0.05
    state_period_s: float = 0.5
    traffic_period_s: float = 0.5
    traffic_distance_m: float = 1.0
    # the wire encoding of shared beliefs; the robot fuses its own belief as peers decode it
    belief_codec: str = DEFAULT_BELIEF_CODEC
    # fault injection (reliability experiments): share a belief that is zero within
    # poison_radius_m of poison_xy — an adversary that knows the true source
    poison_xy: tuple[float, float] | None = None
    poison_radius_m: float = 0.5
    # sensor health: this many bit-identical readings in a row mean a stuck sensor (a live MOX
    # sensor's output noise never repeats exactly); the robot then shares the prior instead of a
    # belief built on it. 0 turns the check off; calibrated (noise-free) sensors are not checked
    stuck_readings: int = 20

    def __post_init__(self):
        if self.belief_codec not in BELIEF_CODECS:
            raise ValueError(f"belief_codec must be one of {', '.join(BELIEF_CODECS)}, got {self.belief_codec!r}")
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.stop_rule not in STOP_RULES:
            raise ValueError(f"stop_rule must be one of {', '.join(STOP_RULES)}, got {self.stop_rule!r}")
        if not (self.stop_radius_m > 0 and 0 < self.stop_mass <= 1):
            raise ValueError(
                f"stop_radius_m must be > 0 and stop_mass in (0, 1], got {self.stop_radius_m}, {self.stop_mass}"
            )
        if not self.min_leg_m >= 0:
            raise ValueError(f"min_leg_m must be >= 0, got {self.min_leg_m}")
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {self.max_iterations}")
        if not (0 < self.recover_retry_s <= self.recover_retry_max_s and self.recover_poll_s > 0):
            raise ValueError(
                "recovery times must satisfy 0 < recover_retry_s <= recover_retry_max_s, recover_poll_s > 0"
            )
        if self.share_timeout_s <= self.goal_timeout_s:
            raise ValueError(
                "share_timeout_s must exceed goal_timeout_s, or a waiting robot gives up on a peer "
                "that is still legitimately on its way"
            )
        if not 0 <= self.min_iterations <= self.max_iterations:
            raise ValueError(f"min_iterations must be in [0, max_iterations], got {self.min_iterations}")


@dataclass(frozen=True)
class Observation:
    """What the robot's drivers report since the previous step: the simulated time, the pose
    now, and the true concentration the sensor was exposed to at each world step
    (sample_t_s (K,), positions_m (K, 2), concentration_ppm (K,)) and the wind there."""

    t_s: float
    pose: np.ndarray
    sample_t_s: np.ndarray
    positions_m: np.ndarray
    concentration_ppm: np.ndarray
    # the world's wind at each sample (K, 2) m/s, for a robot that carries an anemometer
    # (swarm.anemometer adds its noise); None when the runtime has none
    wind_mps: np.ndarray | None = None


@dataclass(frozen=True)
class StepOutput:
    command: np.ndarray  # (2,) linear m/s, angular rad/s
    outbox: list[Message]
    # peers' messages to fetch again (swarm.recovery); the runtime hands the replies to the next step
    requests: list[RecoveryRequest] = field(default_factory=list)


@dataclass
class IterationRecord:
    """What one iteration decided, kept for figures and analysis."""

    iteration: int
    t_s: float
    fused_log_belief: np.ndarray
    entropy_nats: float
    allocation: Allocation | None
    goal_xy: np.ndarray | None
    peers_used: tuple[int, ...]


class Robot:
    """One member of the team. ``team`` lists every robot id, this one included."""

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
    ):
        if robot_id not in team:
            raise ValueError(f"robot {robot_id} is not in its team {team}")
        if table.values.shape[1] != grid.n_candidates:
            raise ValueError(
                f"prediction table has {table.values.shape[1]} candidates, belief grid {grid.n_candidates}"
            )
        self.id = robot_id
        self.team = tuple(sorted(team))
        self.params = params
        self.grid = grid
        self.occupancy = occupancy
        self.table = table
        self.sensor_params = sensor
        self._rng = rng
        self._sensor = sensor_init(sensor, rng)
        self.estimator = RankEstimator(grid.n_candidates, params.estimator)
        # the inversion knows the sensor's type and board, never its unit's R0 (swarm/response.py)
        self._response = ResponseInverter(
            params.response if not sensor.calibrated else ResponseParams(mode="none"),
            SensorType(sensor.tau_rise_s, sensor.tau_decay_s, sensor.load_ohm, sensor.supply_v),
        )
        self._inflated = inflate(occupancy, params.radius_m + params.inflation_margin_m)
        self._controller = WaypointController()
        self.phase = WAITING
        self.iteration = 0
        self._phase_start_s = 0.0
        self._seq = 0
        self._latest: dict[int, BeliefMessage] = {}
        self._shares: dict[int, dict[int, BeliefMessage]] = {}  # per peer, its last beliefs by iteration
        self._alive: frozenset[int] | None = None  # None: every robot of the team is alive
        self._own_share: BeliefMessage | None = None
        self._path: np.ndarray | None = None
        self._path_index = 0
        self._held_readings: list[tuple[np.ndarray, float]] = []  # MA: readings taken while waiting
        self._unshared: list[tuple[np.ndarray, float]] = []  # MA: own readings not yet sent
        self._started = False
        self._peer_states: dict[int, StateMessage] = {}
        self._next_state_s = 0.0
        self._next_traffic_s = 0.0
        self._goal: np.ndarray | None = None  # where the robot is heading (or parked)
        self._holding = False  # the traffic rule says wait
        self._diverted = False  # following a retreat or detour path
        self.readings: list[tuple[float, float, float, float]] = []  # (t_s, x_m, y_m, value)
        self.history: list[IterationRecord] = []
        self.declared_xy: np.ndarray | None = None
        self.final_entropy_nats: float = math.log(grid.n_candidates)
        self.messages_malformed = 0
        self.rejected: tuple[int, ...] = ()  # experts the last robust fusion left out
        self._distrusted: set[int] = set()  # every expert robust fusion ever left out
        self.sensor_failed = False  # the health check found the sensor stuck
        self.share_timeouts = 0  # iterations decided after share_timeout_s without every peer's belief
        self._meas_have: dict[int, set[int]] = {}  # MA: iterations of each peer's batches taken
        # recovery: (peer, kind, iteration) -> (next ask time, asks so far, seen dropped)
        self._wants: dict[tuple[int, str, int], tuple[float, int, bool]] = {}
        self._dropped: set[tuple[int, str, int]] = set()  # shares the link model dropped, not yet in
        self.recovery_requests = 0

    # ----------------------------------------------------------------- sensing
    def _sense(self, obs: Observation) -> None:
        self._sense_readings(obs, self._take)

    def _sense_readings(self, obs: Observation, take) -> None:
        """Run the sensor over the observation's samples; each reading goes to the health check
        and then to ``take(t_s, position, value)``, in time order."""
        if len(obs.sample_t_s) == 0:
            return
        self._sensor, readings = sensor_update(
            self._sensor, obs.sample_t_s, obs.concentration_ppm, self.sensor_params, self._rng
        )
        for t_s, value, index in zip(readings.times_s, readings.values, readings.sample_index):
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
            take(float(t_s), pos, float(value))

    def _take(self, t_s: float, pos: np.ndarray, value: float) -> None:
        """A reading of the paper's robots: its rank feature, pooled (or held while waiting)."""
        value = self._response.feature(t_s, value)
        if self.phase != MOVING and not self.params.sense_while_waiting:
            return  # a robot waiting at its goal re-samples one point of the plume model
        if self.params.method == MEASUREMENT_AGGREGATION and self.phase == WAITING:
            self._held_readings.append((pos, value))
        else:
            self._add_reading(pos, value)

    def _add_reading(self, pos: np.ndarray, value: float) -> None:
        self.estimator.add(float(value), self.table.predict(pos[None])[0], stream=self.id)
        if self.params.method == MEASUREMENT_AGGREGATION:
            self._unshared.append((np.asarray(pos, dtype=float), float(value)))

    # --------------------------------------------------------------- messages
    def _receive(self, inbox: list[Message]) -> None:
        for msg in inbox:
            if msg.sender == self.id or msg.sender not in self.team:
                continue
            if isinstance(msg, BeliefMessage):
                if msg.log_belief.shape != (self.grid.n_candidates,):
                    self.messages_malformed += 1
                    continue
                prev = self._latest.get(msg.sender)
                if prev is None or msg.iteration >= prev.iteration:
                    self._latest[msg.sender] = msg
                kept = self._shares.setdefault(msg.sender, {})
                kept[msg.iteration] = msg
                for old in sorted(kept)[: -self.KEEP_SHARES]:
                    del kept[old]
            elif isinstance(msg, StateMessage):
                prev_state = self._peer_states.get(msg.sender)
                if prev_state is None or msg.seq > prev_state.seq:
                    self._peer_states[msg.sender] = msg
            elif isinstance(msg, MeasurementsMessage) and self.params.method == MEASUREMENT_AGGREGATION:
                have = self._meas_have.setdefault(msg.sender, set())
                if msg.iteration in have:
                    continue  # a recovered copy of a batch already pooled
                have.add(msg.iteration)
                preds = self.table.predict(msg.positions_m)
                for z, p in zip(msg.values, preds):
                    self.estimator.add(float(z), p, stream=msg.sender)

    def _share(self, t_s: float, pose: np.ndarray) -> list[Message]:
        out: list[Message] = []
        if self.params.method == MEASUREMENT_AGGREGATION and self._unshared:
            pos = np.array([p for p, _ in self._unshared])
            vals = np.array([v for _, v in self._unshared])
            out.append(MeasurementsMessage(self.id, self._next_seq(), t_s, self.iteration, pos, vals))
            self._unshared = []
        log_b = self.estimator.log_belief() if not self.sensor_failed else self.estimator.log_prior()
        if self.params.poison_xy is not None:
            near = (
                np.hypot(*(self.grid.centers_m() - np.asarray(self.params.poison_xy)).T) <= self.params.poison_radius_m
            )
            if not near.all():
                log_b = np.where(near, -np.inf, log_b)
        # peers get the wire's decoding of log_b; the robot fuses exactly that version of its own
        # (quantizing the quantized belief again is not the identity for every codec)
        belief = BeliefMessage(
            self.id,
            self._next_seq(),
            t_s,
            self.iteration,
            np.asarray(pose, dtype=float).copy(),
            np.asarray(log_b, dtype=float).copy(),
        )
        self._own_share = replace(belief, log_belief=roundtrip_log_belief(log_b, self.params.belief_codec))
        out.append(belief)
        return out

    def _next_seq(self) -> int:
        self._seq += 1
        return self._seq

    # ---------------------------------------------------------------- planning
    def live_team(self) -> tuple[int, ...]:
        """The robots the team plans with: every robot, or the live ones when the runtime says."""
        if self._alive is None:
            return self.team
        return tuple(r for r in self.team if r in self._alive or r == self.id)

    def _ready_to_decide(self, t_s: float) -> bool:
        """Every peer's belief of this iteration is in — with recovery, the belief *of* this
        iteration, as the rest of the team fuses it (a newer one does not do); without recovery
        (the paper) any belief at least as new. A peer that declared at an earlier iteration
        shares no more: it is not waited for."""
        peers = [r for r in self.live_team() if r != self.id and not self._declared_before(r)]
        have = all(
            self._have((r, "belief", self.iteration))
            or (not self.params.recovery and r in self._latest and self._latest[r].iteration >= self.iteration)
            for r in peers
        )
        if not have and t_s - self._phase_start_s >= self.params.share_timeout_s:
            self.share_timeouts += 1
            return True
        return have

    def _declared_before(self, peer: int) -> bool:
        """Whether ``peer``'s state says it declared at an iteration before this robot's."""
        st = self._peer_states.get(peer)
        return self.params.recovery and st is not None and st.status == "declared" and st.iteration < self.iteration

    def _decide(self, t_s: float) -> None:
        own = self._own_share
        assert own is not None  # the robot shared before it waits on the team
        shares = {self.id: own}
        for r, msg in self._latest.items():
            # the peer's belief of this very iteration, as every robot fuses it, even when a newer
            # one arrived while this robot waited for a late peer (then the team would disagree)
            shares[r] = self._shares.get(r, {}).get(self.iteration, msg)
        used = tuple(sorted(shares))
        team_iteration = max(msg.iteration for msg in shares.values())
        if not self.history and team_iteration > self.iteration:
            # a robot that restarted mid-mission joins the team's iteration; its own history is
            # lost, so its belief restarts from the prior and the peers' beliefs carry the team
            self.iteration = team_iteration
        if self.params.method == BELIEF_SHARING:
            distrusted = [k for k, r in enumerate(used) if r in self._distrusted] if self.params.fusion.sticky else ()
            fused, kept = fusion.fuse_with([shares[r].log_belief for r in used], self.params.fusion, distrusted)
            self.rejected = tuple(r for k, r in enumerate(used) if k not in kept)
            self._distrusted.update(self.rejected)
        else:
            # the pooled set now holds every robot's readings up to its share of this iteration
            # (readings taken while waiting are held back), so every robot gets the same belief
            fused = fusion.normalize_log(self.estimator.log_belief())
        entropy = fusion.entropy_nats(fused)
        self.final_entropy_nats = entropy
        last = self.iteration + 1 >= self.params.max_iterations
        converged = self.iteration >= self.params.min_iterations and self._converged(fused, entropy)
        if converged or last:
            self.declared_xy = self.grid.centers_m()[fusion.map_index(fused)]
            self.history.append(IterationRecord(self.iteration, t_s, fused, entropy, None, None, used))
            self.phase = DECLARED
            return
        # every robot allocates over the same (live) team list and the poses the robots shared, so
        # the allocation is the same whichever robot computes it; a dead robot's last belief is
        # still fused (its readings stay valid) but it gets no region
        team = self.live_team()
        poses = np.array([shares[r].pose[:2] if r in shares else own.pose[:2] for r in team])
        alloc = allocate(fusion.probabilities(fused), self.grid, poses, self.params.allocation)
        me = team.index(self.id)
        belief = fusion.probabilities(fused)
        goal = np.asarray(region_goal(belief, alloc.labels, me, self.grid), dtype=float)
        if self._stalled(entropy) and math.hypot(*(goal - own.pose[:2])) < self.params.min_leg_m:
            far = far_goal(belief, alloc.labels, me, self.grid, own.pose[:2], self.params.min_leg_m)
            goal = goal if far is None else np.asarray(far, dtype=float)
        self.history.append(IterationRecord(self.iteration, t_s, fused, entropy, alloc, goal, used))
        self._goal = goal
        path = plan_path(self._inflated, own.pose[:2], goal)
        self._path = None if path is None else np.asarray(path, dtype=float)
        self._path_index = 0
        self._holding = self._diverted = False
        self.iteration += 1
        self.phase = MOVING
        self._phase_start_s = t_s
        for pos, value in self._held_readings:
            self._add_reading(pos, value)
        self._held_readings = []

    def _stalled(self, entropy: float) -> bool:
        """Whether the last iteration taught the team too little (its fused entropy fell by less
        than ``stall_nats``): then a goal a few cells away would only re-sample the same spot."""
        if self.params.min_leg_m <= 0 or not self.history:
            return False
        return self.history[-1].entropy_nats - entropy < self.params.stall_nats

    def _converged(self, fused: np.ndarray, entropy: float) -> bool:
        """Whether the fused belief is certain enough to declare (``stop_rule``)."""
        if self.params.stop_rule == "entropy":
            return entropy < self.params.entropy_threshold_nats
        return mass_within(fused, self.grid, self.params.stop_radius_m) >= self.params.stop_mass

    # ----------------------------------------------------------------- traffic
    def _state(self, obs: Observation) -> StateMessage:
        goal = np.full(2, np.nan) if self._goal is None else self._goal.copy()
        status = "declared" if self.phase == DECLARED else "searching"
        return StateMessage(
            self.id, self._next_seq(), obs.t_s, self.iteration, np.asarray(obs.pose, float).copy(), goal, status
        )

    # ---------------------------------------------------------------- recovery
    RECOVER_MAX = 8  # requests per step at most
    KEEP_SHARES = 4  # a peer's beliefs kept by iteration

    def _have(self, want: tuple[int, str, int]) -> bool:
        peer, kind, iteration = want
        if kind == "meas":
            return iteration in self._meas_have.get(peer, set())
        return iteration in self._shares.get(peer, {})

    def _note_lost(self, lost: list[Message]) -> None:
        """The shares the runtime's link model dropped on their way to this robot."""
        for msg in lost:
            if isinstance(msg, BeliefMessage):
                self._dropped.add((msg.sender, "belief", msg.iteration))
            elif isinstance(msg, MeasurementsMessage) and self.params.method == MEASUREMENT_AGGREGATION:
                self._dropped.add((msg.sender, "meas", msg.iteration))

    def _waited_for(self) -> list[tuple[int, str, int]]:
        """What a waiting robot lacks to decide this iteration: each peer's belief of it. A peer
        still on its way has nothing to give yet: the safety-net poll."""
        if self.phase != WAITING:
            return []
        peers = [r for r in self.live_team() if r != self.id and not self._declared_before(r)]
        wants = [(r, "belief", self.iteration) for r in peers]
        return [w for w in wants if not self._have(w)]

    def _recovery(self, t_s: float) -> list[RecoveryRequest]:
        """This step's requests: a dropped share at once, then with back-off until it is in; what
        a waiting robot still lacks after recover_poll_s, every recover_poll_s."""
        if not self.params.recovery or self.phase == DECLARED:
            self._wants, self._dropped = {}, set()
            return []
        p = self.params
        self._dropped = {w for w in self._dropped if not self._have(w)}
        wants: dict[tuple[int, str, int], tuple[float, int, bool]] = {}
        for want in sorted(self._dropped):
            prev = self._wants.get(want)
            # a drop restarts the back-off of a want the safety net was polling for
            wants[want] = prev if prev is not None and prev[2] else (t_s, 0, True)
        for want in self._waited_for():
            wants.setdefault(want, self._wants.get(want, (t_s + p.recover_poll_s, 0, False)))
        out: list[RecoveryRequest] = []
        for want, (next_s, asks, dropped) in wants.items():
            if t_s >= next_s and len(out) < self.RECOVER_MAX:
                out.append(RecoveryRequest(*want))
                wait = min(p.recover_retry_s * 2**asks, p.recover_retry_max_s) if dropped else p.recover_poll_s
                wants[want] = (t_s + wait, asks + 1, dropped)
        self._wants = wants
        self.recovery_requests += len(out)
        return out

    def _traffic(self, obs: Observation) -> None:
        """Every traffic period: plan around robots within reach, with the planner's yield rule
        (the higher id gives way; a parked robot gives way to a travelling one), so two robots
        never wait on each other."""
        if self._goal is None or obs.t_s < self._next_traffic_s:
            return
        self._next_traffic_s = obs.t_s + self.params.traffic_period_s
        near = [
            st
            for r, st in sorted(self._peer_states.items())
            if st.status != "declared" and math.hypot(*(st.pose[:2] - obs.pose[:2])) < self.params.traffic_distance_m
        ]
        if not near:
            if self._holding or self._diverted:
                path = plan_path(self._inflated, obs.pose[:2], self._goal)
                self._path = None if path is None else np.asarray(path, dtype=float)
                self._path_index = 0
                self._holding = self._diverted = False
            return
        goals = np.array([st.goal_xy if np.all(np.isfinite(st.goal_xy)) else st.pose[:2] for st in near])
        plan = plan_among_robots(
            self._inflated,
            self.id,
            obs.pose[:2],
            self._goal,
            [st.sender for st in near],
            np.array([st.pose[:2] for st in near]),
            goals,
        )
        self._holding = plan.manoeuvre == Manoeuvre.WAIT
        self._diverted = plan.manoeuvre == Manoeuvre.RETREAT or self._holding
        if plan.path is not None:
            self._path = np.asarray(plan.path, dtype=float)
            self._path_index = 0

    def _drive(self, obs: Observation) -> tuple[np.ndarray, bool]:
        """(command, arrived at the goal) following the current path."""
        if self._holding or self._path is None:
            return np.zeros(2), self._path is None and not self._holding
        v, w, self._path_index, done = self._controller.command(obs.pose, self._path, self._path_index)
        if done:
            self._path = None
            return np.zeros(2), not self._diverted
        return np.array([v, w]), False

    # ------------------------------------------------------------------ report
    def estimate(self) -> tuple[np.ndarray, bool]:
        """(x, y) of the source estimate and whether it was declared: the declared cell, or the
        MAP of the last fused belief (the local belief before any fusion)."""
        if self.declared_xy is not None:
            return np.asarray(self.declared_xy, dtype=float), True
        return self.grid.centers_m()[int(np.argmax(self.final_belief()))], False

    def final_belief(self) -> np.ndarray:
        """The (N_e,) log belief the estimate comes from: the last fused belief, or the local one
        before any fusion."""
        return self.history[-1].fused_log_belief if self.history else self.estimator.log_belief()

    def credible_cells(self, mass: float = CREDIBLE_MASS) -> np.ndarray:
        """Candidate indices of the ``mass`` credible region of :meth:`final_belief`."""
        return fusion.credible_region(self.final_belief(), mass)

    def report(self, t_s: float, bytes_sent: int, messages_dropped: int) -> ReportMessage:
        """The robot's end-of-mission account; the runtime supplies its traffic counters."""
        xy, declared = self.estimate()
        return ReportMessage(
            self.id,
            self._next_seq(),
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
        self._note_lost(list(lost))
        out = self._advance(obs, inbox, alive)
        return replace(out, requests=self._recovery(obs.t_s))

    def _advance(self, obs: Observation, inbox: list[Message], alive: frozenset[int] | None) -> StepOutput:
        self._receive(inbox)
        self._sense(obs)
        outbox: list[Message] = []
        if alive is not None:
            alive = frozenset(alive)
            if self._alive is not None and self._own_share is not None and (alive - self._alive) - {self.id}:
                # a peer (re)joined: it lost what we shared, so share our latest belief again
                own = self._own_share
                outbox.append(
                    BeliefMessage(self.id, self._next_seq(), obs.t_s, own.iteration, own.pose, own.log_belief)
                )
            self._alive = alive
        if not self._started:
            # iteration 0: share the prior and the start pose so the team can allocate
            self._started = True
            self._phase_start_s = obs.t_s
            outbox += self._share(obs.t_s, obs.pose)
        if obs.t_s >= self._next_state_s:
            self._next_state_s = obs.t_s + self.params.state_period_s
            outbox.append(self._state(obs))
        stop = np.zeros(2)
        if self.phase == DECLARED:
            return StepOutput(stop, outbox)
        if self.phase == WAITING:
            if self._ready_to_decide(obs.t_s):
                self._decide(obs.t_s)
                if self.phase == DECLARED:
                    outbox.append(self._state(obs))
            if self.phase != MOVING:
                # parked at the goal, but still giving way to a robot that needs to pass
                self._traffic(obs)
                command, _ = self._drive(obs) if self._diverted or self._path is not None else (stop, True)
                return StepOutput(command, outbox)
        # MOVING
        self._traffic(obs)
        command, arrived = self._drive(obs)
        if arrived or obs.t_s - self._phase_start_s >= self.params.goal_timeout_s:
            outbox += self._share(obs.t_s, obs.pose)
            self.phase = WAITING
            self._phase_start_s = obs.t_s
            self._goal = np.asarray(obs.pose[:2], dtype=float).copy()  # parked here until the team decides
            self._path = None
            self._holding = self._diverted = False
            command = stop
        return StepOutput(command, outbox)


def mass_within(log_b: np.ndarray, grid: BeliefGrid, radius_m: float) -> float:
    """The probability that the source lies within ``radius_m`` of the belief's MAP cell centre."""
    centers = grid.centers_m()
    p = fusion.probabilities(log_b)
    near = np.hypot(*(centers - centers[fusion.map_index(log_b)]).T) <= radius_m + 1e-9
    return float(p[near].sum())
