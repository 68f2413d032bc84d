"""How a robot searches: the ``robot`` group of the mission config (``--set robot.<key>=…``).

The parameters of the parts every method shares (the stop rule, the time-outs, recovery, the
traffic rule, the sensor health check) are fields of ``RobotParams``; each built-in method's own
parameters are a group of their own — the component modules' (``EstimatorParams``, …) and the
baselines', defined here — so that every method, the robot and the mission config read them
from one module that imports no method, and one ``--set`` key names each: ``robot.estimator``,
``robot.response``, ``robot.allocation`` and ``robot.fusion`` (the paper's methods),
``robot.detection``, ``robot.surge`` and ``robot.infotaxis`` (the field's baselines). What the
mission owns elsewhere — the method (``--method``), the belief codec (``--codec``), the robot's
body (its radius: the world's kinematics) and the faults (``--faults``) — is not here; the build
hands it to the robot (docs/settings.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from swarm import fusion
from swarm.allocation import AllocationParams
from swarm.anemometer import AnemometerParams
from swarm.detection import DetectionParams
from swarm.estimator import EstimatorParams
from swarm.response import ResponseParams
from swarm.wind_weighting import WindWeightParams

STOP_RULES = ("entropy", "radius")


@dataclass(frozen=True)
class SurgeCastParams:
    """Surge-cast plume tracking (swarm/methods/surge_cast.py, docs/baseline-surge-cast.md).

    Wind: anemometer, the robot's instrument (swarm.anemometer); wind_window_s, the running wind
    estimate averages its readings of the last wind_window_s; min_wind_mps, a slower mean has no
    direction the robot trusts (calm: no surge).
    Surge: surge_m, the goal lies this far upwind (the nearest free point along the way when the
    line is blocked); min_surge_m, a way upwind shorter than this is blocked. Cast: lost_s, no
    hit for this long while surging = plume lost; cast_m, the first leg's crosswind half-width,
    each next leg crossing to the other side cast_growth times wider; n_casts, legs before the
    cast has failed; leg_timeout_s, a leg not done by then is over. Explore: explore_m, a random
    goal within explore_m of the robot (the square growing by explore_m / 2 every 5 draws that
    fall in a wall).
    Track end: tip_hits, the tip is the mean position of the track's last tip_hits hits;
    recheck, the tip becomes the candidate only once a second track started from it ends within
    converge_m of it (the candidate: the two tips' midpoint).
    Team: recruit, an exploring robot goes to the most recent peer hit; settle_s, a peer whose
    goal has not moved for settle_s, with the peer on it, is parked on a candidate;
    explore_timeout_s (no hit of its own this long) or join_s (no candidate this long): the robot
    joins the team's best candidate; switch_s, a parked robot whose candidate the largest cluster
    outnumbers joins it after switch_s; stalemate_s, when no cluster outnumbers its own, it joins
    the one with more evidence (the fraction of hits among the team's readings near it) after
    stalemate_s. Declaration: once every live robot's goal is within converge_m of the centroid
    of the goals and its pose within arrive_m of it (the traffic rule may hold a robot off a
    shared spot) for hold_s."""

    anemometer: AnemometerParams = AnemometerParams()
    wind_window_s: float = 2.0
    min_wind_mps: float = 0.05
    surge_m: float = 1.0
    min_surge_m: float = 0.15
    lost_s: float = 3.0
    cast_m: float = 0.5
    cast_growth: float = 1.5
    n_casts: int = 4
    leg_timeout_s: float = 30.0
    explore_m: float = 1.0
    tip_hits: int = 3
    recheck: bool = True
    recruit: bool = True
    settle_s: float = 10.0
    explore_timeout_s: float = 120.0
    join_s: float = 300.0
    switch_s: float = 30.0
    stalemate_s: float = 60.0
    converge_m: float = 0.5
    arrive_m: float = 1.0
    hold_s: float = 10.0

    def __post_init__(self):
        if not isinstance(self.anemometer, AnemometerParams):
            raise ValueError(f"SurgeCastParams.anemometer must be AnemometerParams, got {self.anemometer!r}")
        positive = ("wind_window_s", "surge_m", "lost_s", "cast_m", "leg_timeout_s", "explore_m", "converge_m")
        non_negative = ("min_wind_mps", "min_surge_m", "settle_s", "explore_timeout_s", "join_s", "switch_s")
        for name in positive + non_negative + ("stalemate_s", "arrive_m", "hold_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"SurgeCastParams.{name} must be a number, got {value!r}")
            if not (value > 0 if name in positive else value >= 0) or not math.isfinite(value):
                bound = "> 0" if name in positive else ">= 0"
                raise ValueError(f"SurgeCastParams.{name} must be finite and {bound}, got {value!r}")
        if self.min_surge_m >= self.surge_m:
            raise ValueError(f"SurgeCastParams.min_surge_m must be < surge_m, got {self.min_surge_m!r}")
        if self.arrive_m < self.converge_m:
            raise ValueError(f"SurgeCastParams.arrive_m must be >= converge_m, got {self.arrive_m!r}")
        if isinstance(self.cast_growth, bool) or not (1 <= self.cast_growth < math.inf):
            raise ValueError(f"SurgeCastParams.cast_growth must be >= 1, got {self.cast_growth!r}")
        for name in ("n_casts", "tip_hits"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"SurgeCastParams.{name} must be an integer >= 1, got {value!r}")
        for name in ("recruit", "recheck"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"SurgeCastParams.{name} must be true or false, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class InfotaxisParams:
    """Infotaxis (swarm/methods/infotaxis.py, docs/baseline-infotaxis.md).

    epsilon: the false-alarm / miss floor of the hit likelihood, p = ε + (1 − 2ε)(1 − e^(−c̄/c_θ));
    weight: each reading's log-likelihood is multiplied by it (readings 1 s apart are correlated;
    chosen on the dev seeds); step_m: the length of a move (8 directions, or stay); reach_m: the
    source counts as found by a move whose end lies this close to it (the −P·S term);
    separation_m: a move ending within this distance of a peer's pose or goal has its expected
    entropy decrease scaled by distance / separation_m; decide_period_s: a robot that has not
    reached its goal decides again after this long; stay_s: a robot that chose to stay senses
    there this long before its next decision; min_decisions: decisions before the robot may
    declare (the radius rule: RobotParams.stop_mass within stop_radius_m of the MAP).
    release_min_ppm_m2ps, release_max_ppm_m2ps, release_levels: the source's release rate Q is
    unknown to the robots (the plume model's table is for a unit release; the world's rate is a
    property of the leak): the belief is over (source cell, Q) with Q on release_levels
    log-spaced values in [min, max], uniform in log Q, and c̄ = Q × the unit-release table.
    release_levels 1 = a known unit release (Vergassola et al.'s known emission rate)."""

    release_min_ppm_m2ps: float = 1.0
    release_max_ppm_m2ps: float = 100.0
    release_levels: int = 9
    epsilon: float = 0.02
    weight: float = 0.05
    step_m: float = 0.6
    reach_m: float = 0.2
    separation_m: float = 1.0
    decide_period_s: float = 10.0
    stay_s: float = 2.0
    min_decisions: int = 10

    def __post_init__(self):
        inf = float("inf")
        if not 0 < self.epsilon < 0.5:
            raise ValueError(f"InfotaxisParams.epsilon must be in (0, 0.5), got {self.epsilon!r}")
        if not 0 < self.weight <= 1:
            raise ValueError(f"InfotaxisParams.weight must be in (0, 1], got {self.weight!r}")
        for name in ("step_m", "reach_m", "decide_period_s", "stay_s"):
            if not 0 < getattr(self, name) < inf:
                raise ValueError(f"InfotaxisParams.{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 <= self.separation_m < inf:
            raise ValueError(f"InfotaxisParams.separation_m must be >= 0, got {self.separation_m!r}")
        if not 0 < self.release_min_ppm_m2ps <= self.release_max_ppm_m2ps < inf:
            raise ValueError(
                "InfotaxisParams.release_min_ppm_m2ps must be > 0 and <= release_max_ppm_m2ps, got "
                f"{self.release_min_ppm_m2ps!r}, {self.release_max_ppm_m2ps!r}"
            )
        if isinstance(self.release_levels, bool) or not isinstance(self.release_levels, int) or self.release_levels < 1:
            raise ValueError(f"InfotaxisParams.release_levels must be an integer >= 1, got {self.release_levels!r}")
        if isinstance(self.min_decisions, bool) or not isinstance(self.min_decisions, int) or self.min_decisions < 0:
            raise ValueError(f"InfotaxisParams.min_decisions must be an integer >= 0, got {self.min_decisions!r}")


@dataclass(frozen=True)
class RobotParams:
    """How a robot searches (docs/robot-core.md; docs/architecture.md, defaults)."""

    # the paper's methods (swarm/methods/rank.py): the rank estimator, the sensor's lag inversion,
    # the region allocation and (belief sharing) the fusion of the team's beliefs
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    response: ResponseParams = field(default_factory=ResponseParams)
    allocation: AllocationParams = field(default_factory=AllocationParams)
    fusion: fusion.FusionParams = field(default_factory=lambda: fusion.FusionParams())
    # with an ensemble of plume models: the anemometer that weighs them by the wind they predict
    # (swarm/wind_weighting.py; off = gas readings alone)
    wind: WindWeightParams = field(default_factory=WindWeightParams)
    # the baselines (swarm/methods/): their detector, surge-cast and infotaxis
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
    # the upwind probe (docs/mismatch.md §10): when the team's belief first converges on a cell,
    # the robot nearest to the point probe_upwind_m upwind of it (along the nominal plume model's
    # wind there, which every robot holds) drives to that point for one more iteration instead of the team declaring; a
    # source there leaves that point clean, a source further upwind does not. The team declares
    # once it converges on a cell within stop_radius_m of one already probed. 0 turns it off
    probe_upwind_m: float = 0.0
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
    # delta beliefs (docs/protocol.md §4.1): a belief goes as what changed since a belief of this
    # robot's that every live peer acknowledged holding, when that is smaller than the whole one;
    # a peer without the reference drops it as lost and recovery serves the whole belief
    belief_delta: bool = False
    inflation_margin_m: float = 0.05
    state_period_s: float = 0.5
    traffic_period_s: float = 0.5
    traffic_distance_m: float = 1.0
    # sensor health: this many bit-identical readings in a row mean a stuck sensor (a live MOX
    # sensor's output noise never repeats exactly); the robot then shares the prior instead of a
    # belief built on it. 0 turns the check off; calibrated (noise-free) sensors are not checked
    stuck_readings: int = 20
    # the bumper (swarm.robot): a robot that commanded a forward speed for this many control
    # periods in a row without moving (odometry) has hit an obstacle its map lacks — unless a peer's
    # last known pose is near the contact point — marks it solid on its own map and replans.
    # 0 turns it off
    bump_stall_steps: int = 3

    def __post_init__(self):
        if self.stop_rule not in STOP_RULES:
            raise ValueError(f"stop_rule must be one of {', '.join(STOP_RULES)}, got {self.stop_rule!r}")
        if not (self.stop_radius_m > 0 and 0 < self.stop_mass <= 1):
            raise ValueError(
                f"stop_radius_m must be > 0 and stop_mass in (0, 1], got {self.stop_radius_m}, {self.stop_mass}"
            )
        if not self.min_leg_m >= 0:
            raise ValueError(f"min_leg_m must be >= 0, got {self.min_leg_m}")
        if not (math.isfinite(self.probe_upwind_m) and self.probe_upwind_m >= 0):
            raise ValueError(f"probe_upwind_m must be a finite number >= 0, got {self.probe_upwind_m}")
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
        steps = self.bump_stall_steps
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
            raise ValueError(f"bump_stall_steps must be an integer >= 0, got {self.bump_stall_steps!r}")
