"""The messages: plain frozen dataclasses that the core produces and consumes (docs/protocol.md
§3), the senders that are not robots, and the closed sets of strings some fields take."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarm.wire.linkspec import LinkLossSpec

WORLD_SENDER = -1  # the world (simulator or the robots' drivers)
TOOL_SENDER = -2  # tools: link-loss injector, recorder, launcher
STATUSES = ("searching", "declared")
CLOCK_MODES = ("lockstep", "realtime")
RECOVER_KINDS = ("belief", "meas")  # what a recovery request may ask for again
GAS_UNITS = ("V", "ohm", "ppm")  # a driver's gas reading: volts, ohms (the sensing resistance), ppm (calibrated)


@dataclass(frozen=True, eq=False)
class BeliefDelta:
    """A delta belief's content: ``offset`` c (nats), ``step0`` s0 and ``levels`` q (int64, one per
    candidate cell, 0 where the reference is −inf). ``kl`` is the sender's KL(original ‖ rebuilt)
    in nats (not on the wire: NaN after decoding)."""

    offset: float
    step0: float
    levels: np.ndarray
    kl: float = float("nan")


@dataclass(frozen=True, eq=False)
class BeliefMessage:
    """A robot's local belief after iteration ``iteration`` (log probabilities over the N_e
    candidates, −inf allowed), with the pose it had when it shared it."""

    sender: int
    seq: int
    t_sim: float
    iteration: int
    pose: np.ndarray
    log_belief: np.ndarray
    # delta beliefs (docs/protocol.md §4.1; all absent from a sender without them): ``ref`` the
    # iteration of the sender's own earlier belief this one is a delta against (−1: sent whole),
    # ``delta`` its content (a delta decoded off the wire has an empty ``log_belief`` until its
    # receiver rebuilds it from its copy of the reference), ``acks`` (peer, iteration) of the latest
    # belief of each peer the sender holds as a reference, ascending by peer
    ref: int = -1
    delta: BeliefDelta | None = None
    acks: tuple[tuple[int, int], ...] = ()


@dataclass(frozen=True, eq=False)
class MeasurementsMessage:
    """Raw sensor readings with their positions (Measurement Aggregation baseline only).

    positions_m: (K, 2); values: (K,) in the sensor's own units (V, or ppm when calibrated).
    """

    sender: int
    seq: int
    t_sim: float
    iteration: int
    positions_m: np.ndarray
    values: np.ndarray


@dataclass(frozen=True, eq=False)
class StateMessage:
    """A robot's pose, current goal (NaN when it has none), iteration and status
    ("searching" / "declared"), published a few times a second for traffic and monitoring."""

    sender: int
    seq: int
    t_sim: float
    iteration: int
    pose: np.ndarray
    goal_xy: np.ndarray
    status: str


@dataclass(frozen=True, eq=False)
class CommandMessage:
    """A robot's motion command for world tick ``tick`` (linear m/s, angular rad/s), its status,
    and the sequence numbers of the robot-to-robot messages it published during that tick (the
    world forwards them in the next clock so receivers know what to wait for in lockstep).
    ``tick = -1`` is the robot's hello: it is subscribed and has seen its peers."""

    sender: int
    seq: int
    t_sim: float
    tick: int
    command: np.ndarray
    status: str
    sent: tuple[int, ...] = ()


@dataclass(frozen=True, eq=False)
class ClockMessage:
    """World tick ``tick`` has begun at ``t_sim``. ``expect`` maps each robot to the sequence
    numbers it published during the previous tick; ``done`` ends the mission."""

    sender: int
    seq: int
    t_sim: float
    tick: int
    mode: str = "lockstep"
    expect: dict[int, tuple[int, ...]] = field(default_factory=dict)
    done: bool = False
    alive: tuple[int, ...] = ()  # the robots the world knows to be alive (liveliness)
    # lockstep: each live robot's sensor reading for this tick, pushed with the clock so robots
    # need not query for it (optional; a robot not listed queries gsl/world/sense/<id>)
    readings: dict[int, SenseReply] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class SenseRequest:
    """A robot asks the world for its pose and samples at tick ``tick``."""

    sender: int
    seq: int
    t_sim: float
    tick: int


@dataclass(frozen=True, eq=False)
class SenseReply:
    """The world's answer: the robot's pose at ``t_sim`` and the true concentration at every
    world step since its previous query (sample_t_s (K,), positions_m (K, 2),
    concentration_ppm (K,)), with the world's wind there (wind_mps (K, 2) m/s).

    wind_mps is always a (K, 2) array once built: None (the default) becomes all NaN, "no
    anemometer reading" (an older sender's message, or a world without wind), which the wire
    sends by leaving the optional ``wind`` field out."""

    sender: int
    seq: int
    t_sim: float
    tick: int
    robot_id: int
    pose: np.ndarray
    sample_t_s: np.ndarray
    positions_m: np.ndarray
    concentration_ppm: np.ndarray
    wind_mps: np.ndarray | None = None

    def __post_init__(self):
        if self.wind_mps is None:
            k = np.asarray(self.sample_t_s).size
            object.__setattr__(self, "wind_mps", np.full((k, 2), np.nan))


@dataclass(frozen=True, eq=False)
class ReportMessage:
    """A robot's account at the end of a mission: its estimate (the declared cell, or its fused
    belief's MAP when it never declared), iterations, readings and traffic counters."""

    sender: int
    seq: int
    t_sim: float
    iteration: int
    declared: bool
    estimate_xy: np.ndarray
    final_entropy: float
    measurements: int
    bytes_sent: int
    messages_dropped: int
    messages_malformed: int
    messages_late: int = 0
    latency_ms: tuple[float, ...] = ()  # belief receive − sender stamp: (p50, p99, max), swarm only
    # the candidate cells (indices into the belief grid's candidates) of the 90 % credible region
    # of the belief the estimate came from
    credible_cells: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    # recovery (docs/protocol.md §5.1): requests sent, replies received, bytes of both
    belief_bytes: int = 0  # the part of bytes_sent that was beliefs
    recovery_requests: int = 0
    recovery_replies: int = 0
    recovery_bytes: int = 0
    share_timeouts: int = 0  # iterations decided after share_timeout_s without every peer's belief
    # how well the robot's best (cell, plume model) explains its readings: the Spearman rank
    # correlation of its readings with that candidate's predictions, in [-1, 1]; None for a method
    # without a plume model's likelihood (docs/mismatch.md)
    model_fit: float | None = None
    # how well the wind of the robot's most likely plume model explains its anemometer's readings,
    # 1 − Σ|v − u|² / Σ|v|² clipped to [-1, 1]; None without an anemometer that weighs the models
    # (swarm/wind_weighting.py)
    wind_fit: float | None = None
    bumps: int = 0  # obstacles its map lacked that the robot bumped into and learned (swarm.robot)
    # the link-loss specifications this robot applied, with the simulated time it took each
    linkloss_applied: tuple[tuple[float, LinkLossSpec], ...] = ()
    # a radio of limited range (swarm.radio): (peer messages unheard, relays sent, duplicate shares
    # dropped, bytes on the air); () when the robot had no such radio
    radio: tuple[int, ...] = ()


@dataclass(frozen=True, eq=False)
class WorldResult:
    """The world's account of a finished mission: ticks run, true source, path length and
    collision steps per robot, and every robot's pose after each tick (T + 1, M, 3)."""

    sender: int
    seq: int
    t_sim: float
    ticks: int
    source_xy: np.ndarray
    path_m: np.ndarray
    collisions: np.ndarray
    trajectories: np.ndarray


@dataclass(frozen=True, eq=False)
class RecoverRequest:
    """A robot asks robot ``peer`` (the one its key, ``gsl/recover/<peer>``, names) for that
    robot's ``kind`` message ("belief" or "meas") of iteration ``iteration`` again."""

    sender: int
    seq: int
    t_sim: float
    peer: int
    kind: str
    iteration: int


@dataclass(frozen=True, eq=False)
class RelayMessage:
    """A peer's share passed on by robot ``sender`` over a radio of limited range (swarm.radio):
    ``payload`` is the bytes robot ``origin`` published on its ``kind`` key ("belief" or "meas"),
    verbatim, ``hops`` how many robots it has crossed (1: the relayer heard the origin itself)."""

    sender: int
    seq: int
    t_sim: float
    origin: int
    kind: str
    hops: int
    payload: bytes


@dataclass(frozen=True, eq=False)
class LinkLossMessage:
    """The link-loss tool's specification, published on (and served from) gsl/ctl/linkloss."""

    sender: int
    seq: int
    t_sim: float
    spec: LinkLossSpec


# ------------------------------------------------------------------ the driver layer (§8)
@dataclass(frozen=True, eq=False)
class DriveCommand:
    """Robot ``sender`` tells its driver to drive at ``command`` (linear m/s, angular rad/s)
    until the next command; ``t_sim`` is the robot's time. A driver that hears none for its
    command timeout stops the body (docs/protocol.md §8)."""

    sender: int
    seq: int
    t_sim: float
    command: np.ndarray


@dataclass(frozen=True, eq=False)
class Odometry:
    """The driver's pose estimate of robot ``sender`` (x, y m, θ rad in the map frame) at its
    clock's ``t_sim``, with its covariance (3 × 3, m², m·rad, rad²)."""

    sender: int
    seq: int
    t_sim: float
    pose: np.ndarray
    covariance: np.ndarray


@dataclass(frozen=True, eq=False)
class GasReadings:
    """Gas readings of robot ``sender``'s sensor, measured: each reading's time on the driver's
    clock (sample_t_s (K,)) and value (values (K,)) in ``unit`` (GAS_UNITS)."""

    sender: int
    seq: int
    t_sim: float
    unit: str
    sample_t_s: np.ndarray
    values: np.ndarray


@dataclass(frozen=True, eq=False)
class WindReadings:
    """Anemometer readings of robot ``sender``: each reading's time on the driver's clock
    (sample_t_s (K,)) and the measured air velocity (wind_mps (K, 2), m/s, map frame)."""

    sender: int
    seq: int
    t_sim: float
    sample_t_s: np.ndarray
    wind_mps: np.ndarray


@dataclass(frozen=True, eq=False)
class BodyTruth:
    """A simulated driver's account of its body for the world: the true pose at ``t_sim``, the
    path driven so far and the control periods spent against an obstacle. A real driver sends none."""

    sender: int
    seq: int
    t_sim: float
    pose: np.ndarray
    path_m: float
    collisions: int


@dataclass(frozen=True, eq=False)
class GasQuery:
    """A simulated driver asks the world for the true gas at its body's positions (positions_m (K, 2))."""

    sender: int
    seq: int
    t_sim: float
    positions_m: np.ndarray


@dataclass(frozen=True, eq=False)
class GasAnswer:
    """The world's answer, at its time ``t_sim``: the true concentration (K,) ppm and the wind
    (K, 2) m/s at each asked position of robot ``robot_id``'s body."""

    sender: int
    seq: int
    t_sim: float
    robot_id: int
    concentration_ppm: np.ndarray
    wind_mps: np.ndarray


Message = BeliefMessage | MeasurementsMessage | StateMessage
"""What robots send each other (routed by both runtimes)."""
