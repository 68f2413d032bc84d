"""The baselines' constants, kept apart from their robots so swarm.robot's RobotParams can hold
them without importing the robots (which import swarm.robot)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from swarm.anemometer import AnemometerParams


@dataclass(frozen=True)
class SurgeCastParams:
    """Surge-cast plume tracking (swarm/baselines/surgecast.py, docs/baseline-surge-cast.md).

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
    """Infotaxis (swarm/baselines/infotaxis.py, docs/baseline-infotaxis.md).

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
