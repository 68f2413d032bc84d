"""Infotaxis (Vergassola, Villermaux & Shraiman, Nature 445, 406–409, 2007), cooperative as in
Masson, Bailly Bechet & Vergassola (J. Phys. A 42, 434009, 2009): every robot keeps a belief over
the candidate source cells from the team's pooled detections and moves where the expected entropy
of that belief falls most (docs/baseline-infotaxis.md).

The likelihood of a hit at r for a source at r0 is the Poisson encounter model with the rate
proportional to the plume model's mean concentration c̄(r|r0), in units of the detection
threshold c_θ (ppm): p(r|r0) = ε + (1 − 2ε)(1 − exp(−c̄/c_θ)); a miss has 1 − p. c_θ is the
threshold the reading was judged by (θ, or the unit's own noise gate, on the type's curve); the
team's batches carry it, +c_θ for a hit and −c_θ for a miss. Each reading's log-likelihood is
tempered by a constant weight w (readings 1 s apart are correlated).

A move is one of 8 directions of ``step_m`` (free and reachable), or staying; its value is the
infotaxis functional

    ΔS(r') = −P_F(r')·S + (1 − P_F(r'))·Σ_{o ∈ hit, miss} P(o | r')·(S_o(r') − S),

P_F(r') the belief's mass within ``reach_m`` of r' (the source found), P(hit | r') = Σ b(r0) p(r'|r0),
S_o the entropy of the posterior after one tempered reading o at r'. A move ending within
``separation_m`` of a peer's pose or goal has its ΔS scaled by distance / separation_m. A robot
declares its belief's MAP by the paper's robots' radius rule, or when a peer has declared.
"""

from __future__ import annotations

import math

import numpy as np

from swarm import fusion
from swarm.methods.base import IterationRecord, RobotParts
from swarm.methods.detecting import DetectingMethod, Hit
from swarm.methods.rank import mass_within
from swarm.observation import Observation
from swarm.planner import segment_is_free
from swarm.wire import MeasurementsMessage, Message

_STAY = 0  # the first candidate move is staying where the robot is


def hit_probability(c_ppm: np.ndarray, c_theta_ppm, epsilon: float) -> np.ndarray:
    """p = ε + (1 − 2ε)(1 − exp(−c̄/c_θ)), elementwise: the chance of a hit where the plume model's
    mean concentration is ``c_ppm``; in [ε, 1 − ε]."""
    c = np.maximum(np.asarray(c_ppm, dtype=float), 0.0)
    return epsilon + (1.0 - 2.0 * epsilon) * -np.expm1(-c / c_theta_ppm)


def log_likelihood(c_ppm: np.ndarray, hits: np.ndarray, c_theta_ppm, epsilon: float) -> np.ndarray:
    """(K, N_e) log-likelihood of K detections (``hits`` (K,) bool) taken where the model predicts
    ``c_ppm`` (K, N_e) for each candidate, judged by the threshold ``c_theta_ppm`` (a scalar, or
    (K, 1) one per detection): log p for a hit, log(1 − p) for a miss; finite (≥ log ε)."""
    p = hit_probability(c_ppm, c_theta_ppm, epsilon)
    h = np.asarray(hits, dtype=bool).reshape(-1, 1)
    return np.where(h, np.log(p), np.log1p(-p))


def _rows_entropy(log_q: np.ndarray) -> np.ndarray:
    """Entropy (nats) of each row of unnormalized log beliefs (K, N)."""
    peak = log_q.max(axis=1, keepdims=True)
    lq = log_q - (peak + np.log(np.exp(log_q - peak).sum(axis=1, keepdims=True)))
    return -(np.exp(lq) * lq).sum(axis=1)


def expected_entropy_change(log_b: np.ndarray, p_hit: np.ndarray, found: np.ndarray, weight: float) -> np.ndarray:
    """The infotaxis functional ΔS (K,) of K moves: log_b (N,) the belief (normalized or not);
    p_hit (K, N) the hit probability at each move's end for each candidate; found (K, N) bool the
    candidates within reach of each move's end; weight the tempering of the one reading expected.

    ΔS = −P_F·S + (1 − P_F)·[P_hit·(S_hit − S) + P_miss·(S_miss − S)], with P_F = Σ_found b,
    P_hit = Σ b·p (the untempered predictive), S_o the entropy of b·p_o^w normalized."""
    lb = fusion.normalize_log(np.asarray(log_b, dtype=float))
    b = np.exp(lb)
    s = fusion.entropy_nats(lb)
    p = np.asarray(p_hit, dtype=float)
    p_found = (np.asarray(found, dtype=bool) * b).sum(axis=1)
    prob_hit = p @ b
    s_hit = _rows_entropy(lb + weight * np.log(p))
    s_miss = _rows_entropy(lb + weight * np.log1p(-p))
    info = prob_hit * (s_hit - s) + (1.0 - prob_hit) * (s_miss - s)
    return -p_found * s + (1.0 - p_found) * info


class Infotaxis(DetectingMethod):
    """Infotaxis on the team's pooled hits and misses (module docstring)."""

    name = "infotaxis"
    label = "Infotaxis"
    short = "IT"

    def __init__(self, robot: RobotParts, wind_rng: np.random.Generator | None = None):
        super().__init__(robot, wind_rng)
        self.ip = self.params.infotaxis
        self.c_theta_ppm = self.curve.threshold_ppm(self.params.detection.threshold)  # the nominal c_θ
        n = self.grid.n_candidates
        ip = self.ip
        if ip.release_levels == 1:
            self.releases = np.array([1.0])
        else:
            self.releases = np.geomspace(ip.release_min_ppm_m2ps, ip.release_max_ppm_m2ps, ip.release_levels)
        levels = len(self.releases)
        # the joint belief over (release level, source cell), uniform; log_belief is its marginal
        self.log_joint = np.full((levels, n), -math.log(n * levels))
        self.log_belief = np.full(n, -math.log(n))
        self.final_entropy_nats = math.log(n)
        self._centers = self.grid.centers_m()
        self._pending: list[tuple[Hit, float]] = []  # detections not yet in the belief, with their c_θ
        self._own_theta: list[float] = []  # the c_θ of each own detection not yet shared
        self.thresholds_ppm: list[float] = []  # the c_θ of each of self.detections
        self._contributors: set[int] = set()
        self.decisions = 0
        self._last_decision_s = -math.inf
        self._stay_until_s = -math.inf
        self.last_delta_s: np.ndarray | None = None  # the last decision's ΔS per candidate move

    # ---------------------------------------------------------------- detections
    def threshold_now_ppm(self) -> float:
        """The concentration the detector needs for a hit now: its drop must exceed θ and
        noise_k × the unit's own noise level (swarm/detection.py), a drop the type's curve turns
        into ppm whatever the unit's R0. Calibrated: c_θ itself."""
        d = self.params.detection
        drop = d.threshold if self.curve.calibrated else max(d.threshold, d.noise_k * self.detector.noise_level())
        return self.curve.threshold_ppm(drop)

    def take(self, t_s: float, pos: np.ndarray, value: float) -> None:
        # the base's, with the threshold in effect kept with each reading; a reading before the
        # detector may call a hit (min_readings) is no evidence either way and is left out
        hit, _ = self.detector.update(t_s, value)
        if self.detector.readings < self.params.detection.min_readings:
            return
        h = Hit(t_s, np.asarray(pos, dtype=float).copy(), self.id, bool(hit))
        c_theta = self.threshold_now_ppm()
        self.detections.append(h)
        self._own_new.append(h)
        self._own_theta.append(c_theta)
        self.observe(h, c_theta)

    def batch(self, t_s: float) -> list[Message]:
        """The base's batch, each value +c_θ for a hit and −c_θ for a miss (the threshold in ppm
        the reading was judged by; the base's decoding, hit = value > 0, still holds)."""
        theta, self._own_theta = self._own_theta, []
        out = super().batch(t_s)
        if not out:
            self._own_theta = theta
            return out
        msg = out[0]
        assert isinstance(msg, MeasurementsMessage) and msg.values.size == len(theta)
        signed = np.where(msg.values > 0.5, 1.0, -1.0) * np.asarray(theta, dtype=float)
        return [MeasurementsMessage(msg.sender, msg.seq, msg.t_sim, msg.iteration, msg.positions_m, signed)]

    def peer_detection(self, h: Hit, value: float) -> None:
        """A peer's reading, judged by the threshold its batch carries (|value|)."""
        self.observe(h, abs(value))

    # ---------------------------------------------------------------- belief
    def observe(self, h: Hit, c_theta_ppm: float) -> None:
        """A detection (own or a peer's) judged by the threshold ``c_theta_ppm``; it enters the
        belief at the next :meth:`absorb` (the next control step)."""
        self._pending.append((h, float(c_theta_ppm)))
        self.thresholds_ppm.append(float(c_theta_ppm))
        self.on_detection(h)

    def absorb(self) -> bool:
        """Fold the detections that arrived since the last call into the belief (one ``predict``
        for all of them); whether there were any."""
        if not self._pending:
            return False
        pts = np.array([h.xy for h, _ in self._pending]).reshape(-1, 2)
        hits = np.array([h.hit for h, _ in self._pending])
        theta = np.array([c for _, c in self._pending])[:, None]
        self._contributors.update(h.robot for h, _ in self._pending)
        self._pending = []
        c = self.table.predict(pts)
        ll = np.stack([log_likelihood(q * c, hits, theta, self.ip.epsilon).sum(axis=0) for q in self.releases])
        joint = self.log_joint + self.ip.weight * ll
        self.log_joint = fusion.normalize_log(joint.ravel()).reshape(joint.shape)
        self.log_belief = fusion.normalize_log(np.logaddexp.reduce(self.log_joint, axis=0))
        self.final_entropy_nats = fusion.entropy_nats(self.log_belief)
        return True

    def set_belief(self, log_b: np.ndarray) -> None:
        """Take ``log_b`` (N,) as the belief over cells, with the release levels uniform given a cell."""
        lb = fusion.normalize_log(np.asarray(log_b, dtype=float))
        self.log_joint = np.tile(lb, (len(self.releases), 1)) - math.log(len(self.releases))
        self.log_belief = lb
        self.final_entropy_nats = fusion.entropy_nats(lb)

    def final_belief(self) -> np.ndarray:
        return self.log_belief

    def converged(self) -> bool:
        """The radius rule: after min_decisions, stop_mass of the belief within stop_radius_m of its MAP."""
        if self.decisions < self.ip.min_decisions:
            return False
        return mass_within(self.log_belief, self.grid, self.params.stop_radius_m) >= self.params.stop_mass

    # --------------------------------------------------------------- decision
    def candidate_moves(self, xy: np.ndarray) -> np.ndarray:
        """(K, 2) ends of the moves from ``xy``: staying first, then each of the 8 directions whose
        straight segment of step_m lies in free cells of the planner's inflated map (exact,
        swarm.planner.segment_is_free). A robot pushed into the inflation by a wall or a peer is
        checked from where its segment leaves its own cell."""
        here = np.asarray(xy, dtype=float).reshape(2)
        occ = self.robot.inflated
        h = occ.cell_size_m
        out = [here]
        for k in range(8):
            u = np.array([math.cos(k * math.pi / 4), math.sin(k * math.pi / 4)])
            end = here + self.ip.step_m * u
            start = here if self.is_free(here) else here + min(1.5 * h, self.ip.step_m) * u
            if self.is_free(end) and segment_is_free(occ.solid, h, start, end):
                out.append(end)
        return np.array(out)

    def separation_factor(self, ends: np.ndarray) -> np.ndarray:
        """(K,) the discount of each move: min(1, d / separation_m), d the distance from its end to
        the nearest peer's pose or goal (from the peers' state messages)."""
        sep = self.ip.separation_m
        marks = []
        for r, st in sorted(self.robot.peer_states.items()):
            if r == self.id:
                continue
            marks.append(np.asarray(st.pose[:2], dtype=float))
            if np.all(np.isfinite(st.goal_xy)):
                marks.append(np.asarray(st.goal_xy, dtype=float))
        if sep <= 0 or not marks:
            return np.ones(len(ends))
        d = np.hypot(*(ends[:, None, :] - np.array(marks)[None, :, :]).transpose(2, 0, 1)).min(axis=1)
        return np.minimum(1.0, d / sep)

    def evaluate(self, ends: np.ndarray) -> np.ndarray:
        """ΔS (K,) of the moves ending at ``ends`` (K, 2), discounted near peers."""
        c = self.table.predict(ends)  # (K, N) for a unit release
        levels = len(self.releases)
        # over the joint (release level, cell), flattened level-major: its entropy is the one the
        # search lowers (Hutchinson et al. 2018: the source term, position and rate, together)
        p = hit_probability(c[:, None, :] * self.releases[None, :, None], self.threshold_now_ppm(), self.ip.epsilon)
        found = np.hypot(*(self._centers[None, :, :] - ends[:, None, :]).transpose(2, 0, 1)) <= self.ip.reach_m
        delta = expected_entropy_change(
            self.log_joint.ravel(), p.reshape(len(ends), -1), np.tile(found, (1, levels)), self.ip.weight
        )
        # only a decrease is discounted (a tempered update may, rarely, expect a small increase)
        return np.where(delta < 0, delta * self.separation_factor(ends), delta)

    def decide(self, obs: Observation) -> None:
        """Take the move of lowest ΔS whose path exists (ties: moving before staying, then the
        lower direction); stay when none has a path."""
        pose = np.asarray(obs.pose, dtype=float)
        ends = self.candidate_moves(pose[:2])
        delta = self.evaluate(ends)
        self.last_delta_s = delta
        self.decisions += 1
        self._last_decision_s = obs.t_s
        index = np.arange(len(ends))
        chosen = None
        for k in np.lexsort((index, index == _STAY, delta)):
            if k == _STAY:
                break
            if self.go_to(pose, ends[k]):
                chosen = ends[k]
                break
        if chosen is None:  # stay: sense here for stay_s, parked at the pose
            self.robot.park(pose[:2])
            self._stay_until_s = obs.t_s + self.ip.stay_s
        self._record(obs.t_s, None if chosen is None else np.asarray(chosen, dtype=float).copy())

    def _record(self, t_s: float, goal_xy: np.ndarray | None) -> None:
        self.history.append(
            IterationRecord(
                self.decisions,
                t_s,
                self.log_belief.copy(),
                self.final_entropy_nats,
                None,
                goal_xy,
                tuple(sorted(self._contributors)),
            )
        )

    def think(self, obs: Observation, arrived: bool) -> None:
        changed = self.absorb()
        peer_declared = any(st.status == "declared" for r, st in self.robot.peer_states.items() if r != self.id)
        if peer_declared or (changed and self.converged()):
            # the radius rule, or a peer's declaration: the team's search is over (Masson et al.:
            # the search ends when one searcher finds the source); declare this belief's MAP
            self.declare(self._centers[fusion.map_index(self.log_belief)])
            self._record(obs.t_s, None)
            return
        due = arrived and obs.t_s >= self._stay_until_s
        if due or obs.t_s - self._last_decision_s >= self.ip.decide_period_s:
            self.decide(obs)
