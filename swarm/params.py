"""How a robot searches: the ``robot`` group of the mission config (``--set robot.<key>=…``).

The parameters of the parts every method shares (the stop rule, the time-outs, recovery, the
traffic rule, the sensor health check) are fields of ``RobotParams``; each method's own
parameters are a group of their own, defined by the method's module (or the component it is
built from) and held here so that one ``--set`` key names each: ``robot.estimator``,
``robot.response``, ``robot.allocation`` and ``robot.fusion`` (the paper's methods),
``robot.detection``, ``robot.surge`` and ``robot.infotaxis`` (the field's baselines). What the
mission owns elsewhere — the method (``--method``), the belief codec (``--codec``), the robot's
body (its radius: the world's kinematics) and the faults (``--faults``) — is not here; the build
hands it to the robot (docs/settings.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from swarm import fusion
from swarm.allocation import AllocationParams
from swarm.detection import DetectionParams
from swarm.estimator import EstimatorParams
from swarm.methods.infotaxis import InfotaxisParams
from swarm.methods.surge_cast import SurgeCastParams
from swarm.response import ResponseParams

STOP_RULES = ("entropy", "radius")


@dataclass(frozen=True)
class RobotParams:
    """How a robot searches (docs/robot-core.md; docs/architecture.md, defaults)."""

    # the paper's methods (swarm/methods/rank.py): the rank estimator, the sensor's lag inversion,
    # the region allocation and (belief sharing) the fusion of the team's beliefs
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    response: ResponseParams = field(default_factory=ResponseParams)
    allocation: AllocationParams = field(default_factory=AllocationParams)
    fusion: fusion.FusionParams = field(default_factory=lambda: fusion.FusionParams())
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
    inflation_margin_m: float = 0.05
    state_period_s: float = 0.5
    traffic_period_s: float = 0.5
    traffic_distance_m: float = 1.0
    # sensor health: this many bit-identical readings in a row mean a stuck sensor (a live MOX
    # sensor's output noise never repeats exactly); the robot then shares the prior instead of a
    # belief built on it. 0 turns the check off; calibrated (noise-free) sensors are not checked
    stuck_readings: int = 20

    def __post_init__(self):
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
