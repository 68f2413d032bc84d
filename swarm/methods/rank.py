"""The paper's iteration, shared by its two methods: readings become ranks of the rank-based
estimator (swarm/estimator.py), each robot shares, waits for its peers, decides on the team's
evidence, allocates the active belief into one region per robot and drives to its region's
belief-weighted centroid (docs/robot-core.md).

``RankSearch`` is that iteration; what its two methods do differently is theirs
(belief_sharing.py: the robots share local beliefs and fuse them by product of experts;
measurement_aggregation.py: they share their readings and rank them as one set).
"""

from __future__ import annotations

import math
from abc import abstractmethod
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from swarm import fusion
from swarm.allocation import allocate
from swarm.estimator import EnsembleEstimator, RankEstimator
from swarm.grids import BeliefGrid
from swarm.methods.base import CREDIBLE_MASS, DECLARED, MOVING, WAITING, IterationRecord, Method, RobotParts, Want
from swarm.observation import Observation
from swarm.planner import far_goal, region_goal
from swarm.response import ResponseInverter, ResponseParams, SensorType
from swarm.wind_weighting import WindWeighting, region_sigma_m
from swarm.wire import (
    BeliefMessage,
    Message,
    apply_delta,
    encode_delta,
    encode_log_belief,
    make_delta,
    roundtrip_log_belief,
)


class RankSearch(Method):
    """The paper's share–wait–decide–move iteration over a rank estimator; a method built on it
    says how it shares (``shares``), what it takes from a peer (``receive``) and what the team's
    belief of an iteration is (``fused``)."""

    KEEP_SHARES = 4  # a peer's beliefs kept by iteration
    KEEP_REFERENCES = 8  # delta beliefs: a robot's shares kept as references, its own and each peer's

    def __init__(self, robot: RobotParts, wind_rng: np.random.Generator | None = None):
        super().__init__(robot, wind_rng)
        self.grid = robot.grid
        sensor = robot.sensor_params
        table = robot.table
        self.estimator = (
            RankEstimator(robot.grid.n_candidates, self.params.estimator)
            if table.n_models == 1
            else EnsembleEstimator(robot.grid.n_candidates, np.array(table.model_log_prior), self.params.estimator)
        )
        # with an anemometer: the wind fit, and an ensemble's models weighed by the wind they predict
        self.wind_weighting: WindWeighting | None = None
        if self.params.wind.on and table.model_wind_mps is not None:
            if wind_rng is None:
                raise ValueError("RobotParams.wind.on: the robot's anemometer needs its generator (wind_rng)")
            self.wind_weighting = WindWeighting(table, self.params.wind, wind_rng)
        # the inversion knows the sensor's type and board, never its unit's R0 (swarm/response.py)
        self._response = ResponseInverter(
            self.params.response if not sensor.calibrated else ResponseParams(mode="none"),
            SensorType(sensor.tau_rise_s, sensor.tau_decay_s, sensor.load_ohm, sensor.supply_v),
        )
        self.phase = WAITING
        self._phase_start_s = 0.0
        self._started = False
        self._latest: dict[int, BeliefMessage] = {}
        self._shares: dict[int, dict[int, BeliefMessage]] = {}  # per peer, its last beliefs by iteration
        self._own_share: BeliefMessage | None = None
        self._init_delta()
        self._held_readings: list[tuple[np.ndarray, float]] = []  # readings taken while waiting, held back
        self._probed: list[np.ndarray] = []  # the cells the team converged on and sent an upwind probe from

    def _init_delta(self) -> None:
        """Delta beliefs (``belief_delta``, docs/protocol.md §4.1): the references held, what the
        peers acknowledged, and an account of the deltas sent and missed."""
        self._refs: dict[int, dict[int, np.ndarray]] = {}  # per peer, its beliefs held as references
        self._own_refs: dict[int, np.ndarray] = {}  # this robot's shares as every peer rebuilt them
        self._acked: dict[int, int] = {}  # per peer, the latest share of this robot it holds
        self._ack_from: dict[int, int] = {}  # per peer, the iteration of the belief that said so
        self._last_sent: BeliefMessage | None = None  # as published (exact belief, delta if one)
        self.delta_log: list[tuple[int, int, float]] = []  # (iteration, reference, KL) of each delta sent
        self.delta_misses = 0  # deltas received whose reference this robot lacked (dropped as lost)
        self.shares_sent = 0  # beliefs shared (whole or delta; a re-share to a rejoined peer not counted)

    # ----------------------------------------------------------------- sensing
    def take(self, t_s: float, pos: np.ndarray, value: float) -> None:
        """A reading of the paper's robots: its rank feature, pooled (or held while waiting)."""
        value = self._response.feature(t_s, value)
        if self.phase != MOVING and not self.params.sense_while_waiting:
            return  # a robot waiting at its goal re-samples one point of the plume model
        if self.holds_while_waiting() and self.phase == WAITING:
            self._held_readings.append((pos, value))
        else:
            self.add_reading(pos, value)

    def sense_wind(self, t_s: np.ndarray, wind_mps: np.ndarray, positions_m: np.ndarray | None = None) -> None:
        """The anemometer's readings weigh the ensemble's models (when the robot carries one)."""
        w = self.wind_weighting
        if w is None or positions_m is None:
            return
        if not w.update(t_s, wind_mps, positions_m):
            return
        if isinstance(self.estimator, EnsembleEstimator):
            self.estimator.set_model_evidence(w.log_likelihood)
        self.estimator.set_evidence_weight(w.evidence_weight())

    def wind_fit(self) -> float | None:
        return None if self.wind_weighting is None else self.wind_weighting.fit()

    def holds_while_waiting(self) -> bool:
        """Whether readings taken while waiting wait for the next iteration."""
        return False

    def add_reading(self, pos: np.ndarray, value: float) -> None:
        """A reading of the robot's own into its estimator."""
        self.estimator.add(float(value), self.robot.table.predict(pos[None])[0], stream=self.robot.id)

    # --------------------------------------------------------------- messages
    def receive(self, msg: Message) -> bool:
        if isinstance(msg, BeliefMessage):
            if msg.log_belief.shape != (self.grid.n_candidates,):
                return False
            prev = self._latest.get(msg.sender)
            if prev is None or msg.iteration >= prev.iteration:
                self._latest[msg.sender] = msg
            kept = self._shares.setdefault(msg.sender, {})
            kept[msg.iteration] = msg
            for old in sorted(kept)[: -self.KEEP_SHARES]:
                del kept[old]
        return True

    def resolve(
        self, delivered: Sequence[Message], recovered: Sequence[Message] = ()
    ) -> tuple[list[Message], list[Message], list[Message]]:
        """With delta beliefs: every delivered delta rebuilt from the reference this robot holds,
        each whole belief and rebuilt delta kept as a reference (the first copy of an iteration
        stays: every holder's is the same), and the peers' acknowledgments taken from their newest
        beliefs. A recovered belief (a recovery reply, after the delivered ones) is a whole belief
        that may differ from the copy its peers rebuilt from the delta: it is fused, and its
        acknowledgments taken, but it is never a reference."""
        if not self.params.belief_delta:
            return super().resolve(delivered, recovered)
        out: list[Message] = []
        lost: list[Message] = []
        bad: list[Message] = []
        for msg in delivered:
            if isinstance(msg, BeliefMessage):
                if msg.delta is not None:
                    ref = self._refs.get(msg.sender, {}).get(msg.ref)
                    if ref is None:
                        self.delta_misses += 1
                        lost.append(msg)
                        continue
                    try:
                        msg = replace(msg, log_belief=apply_delta(ref, msg.delta), delta=None)
                    except ValueError:
                        bad.append(msg)
                        continue
                if msg.log_belief.shape == (self.grid.n_candidates,):
                    self._keep(self._refs.setdefault(msg.sender, {}), msg.iteration, msg.log_belief)
            out.append(msg)
        for msg in [*out, *recovered]:
            self._take_acks(msg)
        return [*out, *recovered], lost, bad

    def _take_acks(self, msg: Message) -> None:
        """A peer's acknowledgment of this robot's shares, from its newest belief heard (a
        recovered one carries what the peer held when it shared it, as the lost original did)."""
        if not isinstance(msg, BeliefMessage) or msg.iteration < self._ack_from.get(msg.sender, -1):
            return
        self._ack_from[msg.sender] = msg.iteration
        mine = [it for r, it in msg.acks if r == self.robot.id]
        if mine:
            self._acked[msg.sender] = mine[0]
        else:
            self._acked.pop(msg.sender, None)

    def _keep(self, refs: dict[int, np.ndarray], iteration: int, log_b: np.ndarray) -> None:
        refs.setdefault(iteration, log_b)
        for old in sorted(refs)[: -self.KEEP_REFERENCES]:
            del refs[old]

    def lost(self, msg: Message) -> Want | None:
        if isinstance(msg, BeliefMessage):
            return (msg.sender, "belief", msg.iteration)
        return None

    def has(self, want: Want) -> bool:
        peer, kind, iteration = want
        return kind == "belief" and iteration in self._shares.get(peer, {})

    def waited_for(self) -> Sequence[Want]:
        """What a waiting robot lacks to decide this iteration: each peer's belief of it. A peer
        still on its way has nothing to give yet: the safety-net poll."""
        if self.phase != WAITING:
            return []
        return [(r, "belief", self.iteration) for r in self._peers_to_wait_for()]

    def shares(self, t_s: float) -> list[Message]:
        """What the robot shares besides its belief when it reaches its goal (before the belief)."""
        return []

    def _share(self, t_s: float, pose: np.ndarray) -> list[Message]:
        robot = self.robot
        out = self.shares(t_s)
        log_b = self.estimator.log_belief() if not robot.sensor_failed else self.estimator.log_prior()
        if robot.poison is not None:
            near = np.hypot(*(self.grid.centers_m() - np.asarray(robot.poison.xy)).T) <= robot.poison.radius_m
            if not near.all():
                log_b = np.where(near, -np.inf, log_b)
        # peers get the wire's decoding of log_b; the robot fuses exactly that version of its own
        # (quantizing the quantized belief again is not the identity for every codec)
        belief = BeliefMessage(
            robot.id,
            robot.next_seq(),
            t_s,
            self.iteration,
            np.asarray(pose, dtype=float).copy(),
            np.asarray(log_b, dtype=float).copy(),
        )
        shared = roundtrip_log_belief(log_b, robot.belief_codec)
        self.shares_sent += 1
        if self.params.belief_delta:
            belief = replace(belief, acks=tuple((p, max(refs)) for p, refs in sorted(self._refs.items()) if refs))
            belief, shared = self._as_delta(belief, shared)
            self._keep(self._own_refs, self.iteration, shared)
            self._last_sent = belief
        self._own_share = replace(belief, log_belief=shared, ref=-1, delta=None)
        out.append(belief)
        return out

    def _as_delta(self, belief: BeliefMessage, whole: np.ndarray) -> tuple[BeliefMessage, np.ndarray]:
        """(the message, the belief every peer will hold of it): a delta against the latest share
        of this robot's that every live peer acknowledged holding, when its data is smaller than
        the whole belief's; else the belief whole (``whole``: as peers decode it)."""
        peers = [r for r in self.robot.live_team() if r != self.robot.id]
        if not peers or any(p not in self._acked for p in peers):
            return belief, whole
        ref_iteration = min(self._acked[p] for p in peers)
        ref = self._own_refs.get(ref_iteration)
        if ref is None or ref_iteration >= belief.iteration:
            return belief, whole
        made = make_delta(belief.log_belief, ref)
        if made is None:
            return belief, whole
        delta, rebuilt = made
        free = self.grid.free
        full = np.full(free.size, -np.inf)
        full[free.reshape(-1)] = belief.log_belief
        whole_bytes = len(encode_log_belief(full, self.robot.belief_codec, free.shape)["data"])
        if len(encode_delta(delta, free)["data"]) >= whole_bytes:
            return belief, whole
        self.delta_log.append((belief.iteration, ref_iteration, delta.kl))
        return replace(belief, ref=ref_iteration, delta=delta), rebuilt

    # ---------------------------------------------------------------- planning
    def _peers_to_wait_for(self) -> list[int]:
        return [r for r in self.robot.live_team() if r != self.robot.id and not self._declared_before(r)]

    def _ready_to_decide(self, t_s: float) -> bool:
        """Every peer's belief of this iteration is in — with recovery, the belief *of* this
        iteration, as the rest of the team fuses it (a newer one does not do); without recovery
        (the paper) any belief at least as new. A peer that declared at an earlier iteration
        shares no more: it is not waited for."""
        have = all(
            self.has((r, "belief", self.iteration))
            or (not self.params.recovery and r in self._latest and self._latest[r].iteration >= self.iteration)
            for r in self._peers_to_wait_for()
        )
        if not have and t_s - self._phase_start_s >= self.params.share_timeout_s:
            self.share_timeouts += 1
            return True
        return have

    def _declared_before(self, peer: int) -> bool:
        """Whether ``peer``'s state says it declared at an iteration before this robot's."""
        st = self.robot.peer_states.get(peer)
        return self.params.recovery and st is not None and st.status == "declared" and st.iteration < self.iteration

    @abstractmethod
    def fused(self, shares: dict[int, BeliefMessage], used: tuple[int, ...]) -> np.ndarray:
        """The team's (N_e,) log belief of this iteration, from every robot's share of it."""

    def _decide(self, t_s: float) -> None:
        robot = self.robot
        own = self._own_share
        assert own is not None  # the robot shared before it waits on the team
        shares = {robot.id: own}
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
        fused = self.fused(shares, used)
        entropy = fusion.entropy_nats(fused)
        self.final_entropy_nats = entropy
        last = self.iteration + 1 >= self.params.max_iterations
        converged = self.iteration >= self.params.min_iterations and self._converged(fused, entropy)
        probe = self._upwind_probe(fused) if converged and not last else None
        if probe is not None:
            converged = False  # one more iteration first: the probe may clear the cell or not
        if converged or last:
            self.declared_xy = self.grid.centers_m()[fusion.map_index(fused)]
            self.history.append(IterationRecord(self.iteration, t_s, fused, entropy, None, None, used))
            self.phase = DECLARED
            return
        # every robot allocates over the same (live) team list and the poses the robots shared, so
        # the allocation is the same whichever robot computes it; a dead robot's last belief is
        # still fused (its readings stay valid) but it gets no region
        team = robot.live_team()
        poses = np.array([shares[r].pose[:2] if r in shares else own.pose[:2] for r in team])
        alloc = allocate(fusion.probabilities(fused), self.grid, poses, self.params.allocation)
        me = team.index(robot.id)
        belief = fusion.probabilities(fused)
        goal = np.asarray(region_goal(belief, alloc.labels, me, self.grid), dtype=float)
        if self._stalled(entropy) and math.hypot(*(goal - own.pose[:2])) < self.params.min_leg_m:
            far = far_goal(belief, alloc.labels, me, self.grid, own.pose[:2], self.params.min_leg_m)
            goal = goal if far is None else np.asarray(far, dtype=float)
        if probe is not None and int(np.argmin(np.sum((poses - probe) ** 2, axis=1))) == me:
            goal = probe  # the robot nearest to the probe point goes there (ties: the lowest index)
        self.history.append(IterationRecord(self.iteration, t_s, fused, entropy, alloc, goal, used))
        robot.go_to(own.pose, goal)
        self.iteration += 1
        self.phase = MOVING
        self._phase_start_s = t_s
        for pos, value in self._held_readings:
            self.add_reading(pos, value)
        self._held_readings = []

    def _stalled(self, entropy: float) -> bool:
        """Whether the last iteration taught the team too little (its fused entropy fell by less
        than ``stall_nats``): then a goal a few cells away would only re-sample the same spot."""
        if self.params.min_leg_m <= 0 or not self.history:
            return False
        return self.history[-1].entropy_nats - entropy < self.params.stall_nats

    def _upwind_probe(self, fused: np.ndarray) -> np.ndarray | None:
        """The candidate centre nearest to the point ``probe_upwind_m`` upwind of the fused
        belief's most probable cell, along the nominal plume model's wind there (every robot holds
        the same, so the team agrees on it), when no probe was sent within ``stop_radius_m`` of that
        cell yet; None otherwise (the probe off, no model wind, or calm air there). A source in
        that cell leaves the upwind point clean; gas there says the source lies further upwind."""
        table = self.robot.table
        wind = table.model_wind_mps
        if self.params.probe_upwind_m <= 0 or wind is None:
            return None
        centers = self.grid.centers_m()
        best = centers[fusion.map_index(fused)]
        if any(math.hypot(*(best - p)) <= self.params.stop_radius_m for p in self._probed):
            return None
        self._probed.append(best)
        u = wind[0, table.rows_at(best[None])[0]].astype(np.float64)
        speed = math.hypot(*u)
        if speed < 1e-6:
            return None
        target = best - self.params.probe_upwind_m * u / speed
        return centers[int(np.argmin(np.sum((centers - target) ** 2, axis=1)))].astype(np.float64)

    def _converged(self, fused: np.ndarray, entropy: float) -> bool:
        """Whether the fused belief is certain enough to declare (``stop_rule``)."""
        if self.params.stop_rule == "entropy":
            return entropy < self.params.entropy_threshold_nats
        return mass_within(fused, self.grid, self.params.stop_radius_m) >= self.params.stop_mass

    # -------------------------------------------------------------------- step
    def advance(self, obs: Observation, rejoined: frozenset[int]) -> tuple[np.ndarray, list[Message]]:
        robot = self.robot
        outbox: list[Message] = []
        if rejoined and self._own_share is not None:
            # a peer (re)joined: it lost what we shared, so share our latest belief again
            own = self._own_share
            if self._last_sent is not None:  # delta beliefs: the share as published, so refs agree
                outbox.append(replace(self._last_sent, seq=robot.next_seq(), t_sim=obs.t_s))
            else:
                outbox.append(
                    BeliefMessage(robot.id, robot.next_seq(), obs.t_s, own.iteration, own.pose, own.log_belief)
                )
        if not self._started:
            # iteration 0: share the prior and the start pose so the team can allocate
            self._started = True
            self._phase_start_s = obs.t_s
            outbox += self._share(obs.t_s, obs.pose)
        outbox += robot.periodic_state(obs)
        stop = np.zeros(2)
        if self.phase == DECLARED:
            return stop, outbox
        if self.phase == WAITING:
            if self._ready_to_decide(obs.t_s):
                self._decide(obs.t_s)
                if self.phase == DECLARED:
                    outbox.append(robot.state_message(obs))
            if self.phase != MOVING:
                # parked at the goal, but still giving way to a robot that needs to pass
                robot.traffic(obs)
                command, _ = robot.drive(obs) if robot.giving_way() else (stop, True)
                return command, outbox
        # MOVING
        robot.traffic(obs)
        command, arrived = robot.drive(obs)
        if arrived or obs.t_s - self._phase_start_s >= self.params.goal_timeout_s:
            outbox += self._share(obs.t_s, obs.pose)
            self.phase = WAITING
            self._phase_start_s = obs.t_s
            robot.park(obs.pose[:2])  # parked here until the team decides
            command = stop
        return command, outbox

    # ---------------------------------------------------------------- estimate
    def final_belief(self) -> np.ndarray:
        """The last fused belief, or the local one before any fusion."""
        return self.history[-1].fused_log_belief if self.history else self.estimator.log_belief()

    def local_belief(self) -> np.ndarray:
        return self.estimator.log_belief()

    def model_fit(self) -> float | None:
        """The rank correlation of the readings with the best candidate's predictions."""
        return self.estimator.model_fit()

    def region_belief(self) -> np.ndarray:
        """The belief the credible region is drawn from: the final belief, spread by the source's
        displacement the robot's wind error implies when ``robot.wind.region_m`` is set
        (swarm.wind_weighting.region_sigma_m; docs/mismatch.md §8)."""
        w = self.wind_weighting
        error = None if w is None else w.model_error(self.params.wind.region_net)
        sigma = region_sigma_m(self.params.wind.region_m, error)
        return fusion.spread_belief(self.final_belief(), self.grid, sigma)

    def credible_cells(self, mass: float = CREDIBLE_MASS) -> np.ndarray:
        """Candidate indices of the ``mass`` credible region of :meth:`region_belief`."""
        return fusion.credible_region(self.region_belief(), mass)


def mass_within(log_b: np.ndarray, grid: BeliefGrid, radius_m: float) -> float:
    """The probability that the source lies within ``radius_m`` of the belief's MAP cell centre."""
    centers = grid.centers_m()
    p = fusion.probabilities(log_b)
    near = np.hypot(*(centers - centers[fusion.map_index(log_b)]).T) <= radius_m + 1e-9
    return float(p[near].sum())
