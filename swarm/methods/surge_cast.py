"""Surge-cast plume tracking, the field's reactive baseline, flown by the same robots
(docs/baseline-surge-cast.md).

One robot follows the literature's state machine (casting: Lochmatter, Raemy, Matthey, Indra &
Martinoli, ICRA 2008; Lochmatter & Martinoli 2009; surge-cast as in MAPIR's
GasSourceLocalization package):

- **explore** — a random walk (MAPIR's ``setRandomGoal``: a free goal within ``explore_m`` of the
  robot, the square growing when the draws fall in walls) until the robot's detector
  (swarm/detection.py) calls a hit;
- **surge** — on a hit, straight upwind: the goal ``surge_m`` up the robot's own running wind
  estimate (its anemometer, swarm.anemometer), the nearest free point along the way when the
  line meets a wall (a line turned by 30° or 60° when the straight one is blocked at once and
  the turned one still gains ``min_surge_m`` upwind); every new hit near the goal extends the
  surge; in calm air (no direction) there is no surge;
- **cast** — no hit for ``lost_s``: the plume is lost, the robot casts crosswind about the point
  where it noticed, to one side then across to the other, each leg ``cast_growth`` times wider
  (Lochmatter's casting); a hit sends it back to surge; after ``n_casts`` legs the cast failed;
- **track end** — a failed cast after a surge, or a way upwind blocked while in gas, ends the
  track at its upwind tip (the mean of its last ``tip_hits`` hits). With ``recheck`` the robot
  goes back to the tip (state ``recruited``: recruited to its own tip) and tracks once more; when
  the second track ends within ``converge_m`` of the first, their midpoint is the robot's
  *candidate* and it **parks** on it. A failed cast without a hit of the robot's own (recruited to
  a peer's hit, or back at a tip that has no gas) sends it back to explore.

The team (the recruitment of Hayes, Martinoli & Goodman 2002): the base class shares every hit
and miss; an exploring robot is *recruited* to the most recent peer hit (goes there, then casts);
a peer parked on a candidate shows it in its state messages (a goal that has not moved for
``settle_s``, its pose on it); a robot without a hit of its own for ``explore_timeout_s``, or
without a candidate after ``join_s``, joins the team's best candidate; a parked robot whose
candidate the largest cluster of candidates outnumbers joins that cluster after ``switch_s``. The
team declares where the robots converge: once every live robot's goal is within ``converge_m`` of
the centroid of the goals and its pose within ``arrive_m`` of it for ``hold_s``, a parked robot
declares the centroid, and a robot that sees a peer's declaration declares the same point (a
declared robot's goal is its declaration).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from swarm.anemometer import Anemometer, WindEstimate, anemometer_rng
from swarm.fusion import credible_region
from swarm.methods.base import CREDIBLE_MASS, RobotParts
from swarm.methods.detecting import DetectingMethod, Hit
from swarm.observation import Observation

EXPLORE, RECRUITED, SURGE, CAST, PARK = "explore", "recruited", "surge", "cast", "park"
STATES = (EXPLORE, RECRUITED, SURGE, CAST, PARK)

_STEP_M = 0.025  # the ray march along a surge or cast line: half a map cell
_TURNS_RAD = (0.0, math.pi / 6, -math.pi / 6, math.pi / 3, -math.pi / 3)  # surge headings tried, in order
_STILL_M = 0.05  # a peer's goal that moved less than this has not moved
_RANDOM_DRAWS = 50  # random-walk goals drawn before the robot waits a step


@dataclass(frozen=True)
class Cluster:
    """The candidates within converge_m of robot ``of``'s: their centroid, whose they are (robot
    ids), and the evidence for ``of``'s: the fraction of the team's readings within converge_m
    of it that were hits."""

    of: int
    centroid: np.ndarray
    members: tuple[int, ...]
    evidence: float


@dataclass
class _PeerGoal:
    """Where a peer's goal has stood, and since when (simulated s)."""

    goal: np.ndarray
    since_s: float


class SurgeCast(DetectingMethod):
    """Surge-cast (module docstring). ``state`` is one of ``STATES``; ``transitions`` lists
    (t_s, state) of every change; ``candidate`` the robot's candidate (None before one)."""

    name = "surge-cast"
    label = "Surge-cast"
    short = "SC"
    needs_anemometer = True

    def __init__(self, robot: RobotParts, wind_rng: np.random.Generator | None = None):
        super().__init__(robot, wind_rng)
        p = self.params.surge
        # the anemometer's own stream (tools.mission.build passes it); a robot built without one
        # gets trial 0's, so it still runs reproducibly
        rng = wind_rng if wind_rng is not None else anemometer_rng(0, self.id)
        self._walk_rng = rng.spawn(1)[0]  # the random walk's child stream: the readings do not depend on it
        self.anemometer = Anemometer(p.anemometer, rng)
        # a mean slower than min_wind_mps has no direction the robot trusts (calm)
        self.wind = WindEstimate(p.wind_window_s, max(p.anemometer.threshold_mps, p.min_wind_mps))
        self._upwind_known: np.ndarray | None = None  # the last upwind direction the estimate had
        self.state = EXPLORE
        self.transitions: list[tuple[float, str]] = []
        self.candidate: np.ndarray | None = None
        self.candidate_own = False  # the robot's own tip (False: joined the team's)
        self._own_hit: Hit | None = None  # the robot's latest hit
        self._own_hit_new = False
        self._track_hits = 0  # own hits since the track began (the last explore or recruitment)
        self._track_tail: deque[np.ndarray] = deque(maxlen=p.tip_hits)  # the track's last hits
        self._no_hit_since_s: float | None = None
        self._peer_hit: Hit | None = None  # the latest peer hit that arrived
        self._peer_hits = 0
        self._recruited_at = 0  # _peer_hits when the robot was last recruited
        self._det_xy: list[np.ndarray] = []  # every detection, own and peers' (where, hit)
        self._det_hit: list[bool] = []
        self._det_arrays = (np.zeros((0, 2)), np.zeros(0, dtype=bool))
        self._cast_center = np.zeros(2)
        self._cast_cross = np.zeros(2)
        self._cast_k = 0
        self._leg_start_s = 0.0
        self._peer_goals: dict[int, _PeerGoal] = {}
        self._hold_since_s: float | None = None
        self._switch_since_s: float | None = None
        self._pose: np.ndarray | None = None  # the pose at the last step
        self._tentative: np.ndarray | None = None  # a track's tip waiting for the second track
        self._start_s: float | None = None

    # ----------------------------------------------------------------- sensing
    def sense_wind(self, t_s: np.ndarray, wind_mps: np.ndarray, positions_m: np.ndarray | None = None) -> None:
        readings = self.anemometer.read(t_s, wind_mps)
        if len(readings):
            self.wind.update(readings)
            up = self.wind.upwind
            if up is not None:
                self._upwind_known = up

    def on_detection(self, h: Hit) -> None:
        self._det_xy.append(h.xy)
        self._det_hit.append(h.hit)
        if not h.hit:
            return
        if h.robot == self.id:
            self._own_hit = h
            self._own_hit_new = True
            self._track_hits += 1
            self._track_tail.append(np.asarray(h.xy, dtype=float))
            self._no_hit_since_s = h.t_s
        else:
            self._peer_hit = h
            self._peer_hits += 1

    def upwind(self) -> np.ndarray | None:
        """The unit vector into the wind now (the running estimate); None in calm air."""
        return self.wind.upwind

    def _last_upwind(self, pose: np.ndarray) -> np.ndarray:
        """The last upwind direction the robot knew, else its heading: the axis a cast is
        crosswind of."""
        if self._upwind_known is not None:
            return self._upwind_known
        return np.array([math.cos(pose[2]), math.sin(pose[2])])

    # ---------------------------------------------------------------- thinking
    def think(self, obs: Observation, arrived: bool) -> None:
        t = float(obs.t_s)
        pose = np.asarray(obs.pose, dtype=float)
        self._pose = pose.copy()
        if self._start_s is None:
            self._start_s = self._no_hit_since_s = t
            self._enter(EXPLORE, t)
        self._track_peers()
        if not (self._team_declares(t, pose) or self._joins(t, pose)):
            {
                EXPLORE: self._explore,
                RECRUITED: self._recruited,
                SURGE: self._surge,
                CAST: self._cast,
                PARK: self._park,
            }[self.state](t, pose, arrived)
        self._own_hit_new = False

    def _joins(self, t: float, pose: np.ndarray) -> bool:
        """A robot without a candidate after join_s, or without a hit of its own for
        explore_timeout_s, joins the team's best candidate (when a peer is parked on one)."""
        p = self.params.surge
        assert self._start_s is not None and self._no_hit_since_s is not None
        if self.state == PARK:
            return False
        if t - self._start_s < p.join_s and t - self._no_hit_since_s < p.explore_timeout_s:
            return False
        best = self.best_candidate()
        if best is None:
            return False
        self._tentative = None
        self._settle(t, pose, best, own=False)
        return True

    def _enter(self, state: str, t: float) -> None:
        if state in (EXPLORE, RECRUITED):
            self._track_hits = 0  # a new track begins
            self._track_tail.clear()
        if state != PARK:
            self.candidate = None
            self.candidate_own = False
        self.state = state
        self.transitions.append((t, state))

    def _explore(self, t: float, pose: np.ndarray, arrived: bool) -> None:
        p = self.params.surge
        if self._own_hit_new and self._start_surge(t, pose):
            return
        if p.recruit and self._peer_hit is not None and self._peer_hits > self._recruited_at:
            self._recruited_at = self._peer_hits
            if self.go_to(pose, self._peer_hit.xy):
                self._enter(RECRUITED, t)
                return
        if arrived:
            self._random_goal(pose)

    def _recruited(self, t: float, pose: np.ndarray, arrived: bool) -> None:
        if self._own_hit_new and self._start_surge(t, pose):
            return
        if arrived:
            assert self.robot.goal is not None
            self._start_cast(t, pose, self.robot.goal.copy())

    def _surge(self, t: float, pose: np.ndarray, arrived: bool) -> None:
        p = self.params.surge
        assert self._own_hit is not None and self.robot.goal is not None
        if self._own_hit_new:
            near = arrived or math.hypot(*(self.robot.goal - pose[:2])) < p.surge_m / 2
            if near and not self._start_surge(t, pose) and arrived:
                self._start_cast(t, pose, pose[:2].copy())  # in gas but calm: search about here
        elif t - self._own_hit.t_s > p.lost_s:
            self._start_cast(t, pose, pose[:2].copy())

    def _cast(self, t: float, pose: np.ndarray, arrived: bool) -> None:
        if self._own_hit_new and self._start_surge(t, pose):
            return
        if (arrived or t - self._leg_start_s >= self.params.surge.leg_timeout_s) and not self._cast_leg(t, pose):
            self._cast_failed(t, pose)

    def _park(self, t: float, pose: np.ndarray, arrived: bool) -> None:
        """A parked robot stays on its candidate; it joins the team's best cluster of candidates
        when that is not its own: after switch_s when the best outnumbers its own, after
        stalemate_s when it only has more evidence (no cluster outnumbers the others)."""
        p = self.params.surge
        assert self.candidate is not None
        clusters = self.clusters(include_self=True)
        best = clusters[0]
        if self.id in best.members:
            self._switch_since_s = None
            return
        mine = next(c for c in clusters if c.of == self.id)
        wait_s = p.switch_s if len(best.members) > len(mine.members) else p.stalemate_s
        if self._switch_since_s is None:
            self._switch_since_s = t
        elif t - self._switch_since_s >= wait_s:
            self._switch_since_s = None
            self._settle(t, pose, best.centroid, own=False)

    # ------------------------------------------------------------- transitions
    def _start_surge(self, t: float, pose: np.ndarray) -> bool:
        """Surge upwind from here; a way upwind blocked while in gas ends the track. False in calm
        air (no direction to surge in): the robot goes on with what it was doing."""
        p = self.params.surge
        up = self.upwind()
        if up is None:
            return False
        for turn in _TURNS_RAD:
            c, s = math.cos(turn), math.sin(turn)
            heading = np.array([c * up[0] - s * up[1], s * up[0] + c * up[1]])
            goal, free_m = self.ray(pose[:2], heading, p.surge_m)
            # a turned line counts only for the way it makes upwind: sliding along a wall the
            # wind comes out of (an inlet) is not a way upwind
            if free_m * c >= p.min_surge_m and self.go_to(pose, goal):
                self._enter(SURGE, t)
                return True
        self._track_ended(t, pose)
        return True

    def _start_cast(self, t: float, pose: np.ndarray, center: np.ndarray) -> None:
        up = self._last_upwind(pose)
        self._cast_center = np.asarray(center, dtype=float)
        self._cast_cross = np.array([-up[1], up[0]])  # to the left of upwind first
        self._cast_k = 0
        self._enter(CAST, t)
        if not self._cast_leg(t, pose):
            self._cast_failed(t, pose)

    def _cast_leg(self, t: float, pose: np.ndarray) -> bool:
        """Plan the next cast leg; False when the n_casts legs are done (the cast failed)."""
        p = self.params.surge
        while self._cast_k < p.n_casts:
            k = self._cast_k
            self._cast_k += 1
            side = 1.0 if k % 2 == 0 else -1.0
            goal, free_m = self.ray(self._cast_center, side * self._cast_cross, p.cast_m * p.cast_growth**k)
            if free_m >= p.min_surge_m and self.go_to(pose, goal):
                self._leg_start_s = t
                return True
        return False

    def _cast_failed(self, t: float, pose: np.ndarray) -> None:
        """A cast after a surge ends the track at its tip; one without a hit of the robot's own
        (it was recruited to a peer's hit, or back to its own unconfirmed tip) sends it back to
        explore."""
        if self._track_hits > 0:
            self._track_ended(t, pose)
        else:
            self._tentative = None
            self._enter(EXPLORE, t)
            self._random_goal(pose)

    def _track_ended(self, t: float, pose: np.ndarray) -> None:
        """The track's tip is the robot's candidate once a second track from it ends within
        converge_m of it (``recheck``): the robot first goes back to the tip and tracks again."""
        p = self.params.surge
        tip = self.tip()
        prev = self._tentative
        if not p.recheck or (prev is not None and math.hypot(*(tip - prev)) <= p.converge_m):
            self._tentative = None
            self._settle(t, pose, tip if prev is None else (tip + prev) / 2, own=True)
            return
        self._tentative = tip
        self.go_to(pose, tip)
        self._enter(RECRUITED, t)  # recruited to its own tip

    def _settle(self, t: float, pose: np.ndarray, xy: np.ndarray, own: bool) -> None:
        self._enter(PARK, t)
        self.candidate = np.asarray(xy, dtype=float).copy()
        self.candidate_own = own
        self._switch_since_s = None
        self.go_to(pose, self.candidate)
        self.robot.goal = self.candidate.copy()  # parked on its candidate, wherever the planner stops it

    def _random_goal(self, pose: np.ndarray) -> None:
        """MAPIR's random exploration goal: uniform in the square of half-side explore_m about the
        robot, the square growing by explore_m / 2 every 5 draws that are not free."""
        p = self.params.surge
        half = p.explore_m
        for k in range(_RANDOM_DRAWS):
            if k and k % 5 == 0:
                half += p.explore_m / 2
            q = pose[:2] + self._walk_rng.uniform(-half, half, 2)
            if self.is_free(q) and self.go_to(pose, q):
                return

    # ---------------------------------------------------------------- geometry
    def ray(self, origin: np.ndarray, direction: np.ndarray, length_m: float) -> tuple[np.ndarray, float]:
        """The farthest free point of the segment origin → origin + length·direction before its
        first blocked point (the planner's inflated map), and its distance from the origin. A
        robot pushed into the inflation (the traffic rule) starts from its first free point."""
        o = np.asarray(origin, dtype=float)[:2]
        d = np.asarray(direction, dtype=float)
        steps = int(length_m / _STEP_M + 1e-9)
        last, free_m, entered = o, 0.0, self.is_free(o)
        for k in range(1, steps + 1):
            q = o + d * (k * _STEP_M)
            if self.is_free(q):
                entered = True
                last, free_m = q, k * _STEP_M
            elif entered:
                break
        return last, (free_m if entered else 0.0)

    def tip(self) -> np.ndarray:
        """The upwind tip of the track: where the robot last had gas, the mean of the track's
        last tip_hits hits (so one stray hit at the plume's ragged edge does not make the tip)."""
        if not self._track_tail:
            assert self._own_hit is not None
            return np.asarray(self._own_hit.xy, dtype=float).copy()
        return np.mean(np.array(self._track_tail), axis=0)

    # -------------------------------------------------------------------- team
    def _track_peers(self) -> None:
        """Since when each peer's goal has stood where it is (from its state messages)."""
        for r, st in self.robot.peer_states.items():
            if not np.all(np.isfinite(st.goal_xy)):
                self._peer_goals.pop(r, None)
                continue
            seen = self._peer_goals.get(r)
            if seen is None or math.hypot(*(seen.goal - st.goal_xy)) > _STILL_M:
                self._peer_goals[r] = _PeerGoal(np.asarray(st.goal_xy, dtype=float).copy(), float(st.t_sim))

    def settled_peers(self) -> dict[int, np.ndarray]:
        """{peer: its candidate} of the live peers parked on one: a goal that has not moved for
        settle_s with the peer on it (within converge_m)."""
        p = self.params.surge
        out = {}
        for r in self.live_team():
            st, seen = self.robot.peer_states.get(r), self._peer_goals.get(r)
            if r == self.id or st is None or seen is None or st.status == "declared":
                continue
            if st.t_sim - seen.since_s >= p.settle_s and math.hypot(*(st.pose[:2] - seen.goal)) <= p.converge_m:
                out[r] = seen.goal
        return out

    def clusters(self, include_self: bool = False) -> list[Cluster]:
        """The team's candidates (settled peers', and this robot's own when ``include_self`` and
        it has one), each with the candidates within converge_m of it, best first: the most
        candidates, then the most evidence (the fraction of hits among the team's shared
        readings within converge_m), then the lowest robot id."""
        points = dict(self.settled_peers())
        if include_self and self.candidate is not None:
            points[self.id] = self.candidate
        ids = sorted(points)
        if not ids:
            return []
        xy = np.array([points[r] for r in ids])
        r_m = self.params.surge.converge_m
        near = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1]) <= r_m
        det_xy, det_hit = self._detections()
        out = []
        for i, r in enumerate(ids):
            around = np.hypot(*(det_xy - xy[i]).T) <= r_m
            evidence = float(det_hit[around].mean()) if around.any() else 0.0
            members = tuple(q for q, m in zip(ids, near[i]) if m)
            out.append((-len(members), -evidence, i, Cluster(r, xy[near[i]].mean(axis=0), members, evidence)))
        return [c for *_, c in sorted(out, key=lambda e: e[:3])]

    def _detections(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) positions and (N,) hit flags of every detection so far (cached arrays)."""
        xy, hit = self._det_arrays
        if len(hit) != len(self._det_hit):
            xy = np.array(self._det_xy, dtype=float).reshape(-1, 2)
            hit = np.array(self._det_hit, dtype=bool)
            self._det_arrays = (xy, hit)
        return xy, hit

    def best_candidate(self, include_self: bool = False) -> np.ndarray | None:
        """The centroid of the team's best cluster of candidates (``clusters``); None without one."""
        clusters = self.clusters(include_self)
        return clusters[0].centroid if clusters else None

    def _team_declares(self, t: float, pose: np.ndarray) -> bool:
        """Declare a peer's declaration, or, parked, the centroid of the team's goals once every
        live robot's goal and pose have stayed within converge_m of it for hold_s."""
        p = self.params.surge
        peers = [r for r in self.live_team() if r != self.id]
        for r in peers:
            st = self.robot.peer_states.get(r)
            if st is not None and st.status == "declared" and np.all(np.isfinite(st.goal_xy)):
                self.declare(st.goal_xy)
                return True
        states = [self.robot.peer_states.get(r) for r in peers]
        if (
            self.state != PARK
            or self.robot.goal is None
            or any(st is None or not np.all(np.isfinite(st.goal_xy)) for st in states)
        ):
            self._hold_since_s = None
            return False
        goals = np.array([self.robot.goal] + [st.goal_xy for st in states if st is not None])
        poses = np.array([pose[:2]] + [st.pose[:2] for st in states if st is not None])
        centroid = goals.mean(axis=0)
        apart = np.hypot(*(goals - centroid).T).max() > p.converge_m
        if apart or np.hypot(*(poses - centroid).T).max() > p.arrive_m:
            self._hold_since_s = None
            return False
        if self._hold_since_s is None:
            self._hold_since_s = t
        if t - self._hold_since_s >= p.hold_s:
            self.declare(centroid)
            return True
        return False

    def declare(self, xy) -> None:
        super().declare(xy)
        self.robot.goal = np.asarray(self.declared_xy, dtype=float).copy()  # peers read the declaration here

    # ------------------------------------------------------------------ report
    def most_upwind_hit(self) -> np.ndarray | None:
        """The robot's own hit farthest along its upwind direction now (None before a hit)."""
        own = np.array([h.xy for h in self.detections if h.hit and h.robot == self.id]).reshape(-1, 2)
        if len(own) == 0:
            return None
        up = self._upwind_known
        if up is None:
            return own[-1].copy()
        return own[int(np.argmax(own @ up))].copy()

    def estimate(self) -> tuple[np.ndarray, bool]:
        """The declaration; before it the best current candidate: the robot's own, else the team's
        best (settled peers'), else its most upwind hit, else where it is — not declared."""
        if self.declared_xy is not None:
            return np.asarray(self.declared_xy, dtype=float), True
        for xy in (self.candidate, self.best_candidate(), self.most_upwind_hit()):
            if xy is not None:
                return np.asarray(xy, dtype=float), False
        if self._pose is not None:
            return self._pose[:2].copy(), False
        return self.grid.centers_m()[int(np.argmax(self.final_belief()))], False

    def credible_cells(self, mass: float = CREDIBLE_MASS) -> np.ndarray:
        """Surge-cast has no posterior: the belief cells within converge_m of the estimate stand
        for its region (the radius the team converged to), else the prior's credible region."""
        xy, _ = self.estimate()
        near = np.flatnonzero(np.hypot(*(self.grid.centers_m() - xy).T) <= self.params.surge.converge_m)
        return near if len(near) else credible_region(self.final_belief(), mass)
