"""Batch runtime: the world and M robots in one process, lockstep, with the robots' messages routed
in memory through a link model — the same core the Zenoh swarm runs, without processes."""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from swarm.errors import ConfigError
from swarm.linkloss import ReceiverLinks, parse_burst, parse_links, parse_partitions, receiver_rng
from swarm.grids import BeliefGrid, OccupancyGrid, PredictionTable
from swarm.protocol import BELIEF_CODECS, DEFAULT_BELIEF_CODEC, Keys, LinkLossSpec, Message, ReportMessage, Wire
from swarm.robot import DECLARED, METHODS, Observation, Robot, RobotParams
from swarm.sensor import SensorParams, load_sensor_params
from world.geometry import rasterize
from world.maps import MapSpec, resolve_map
from world.physics import world_params
from world.plume import PlumeParams
from world.plume_models import DEFAULT_PLUME_MODEL, PLUME_MODELS, plume_model
from world.scenario import draw_source, draw_starts
from world.simulation import World
from world.wind import load_wind

SENSOR_SETTINGS = ("uncalibrated", "calibrated")
FAULT_KINDS = ("stuck", "reversed", "poison")
PAPER_BASELINES_OHM = (100.0, 500.0, 1500.0)
DEFAULT_SENSOR_FILE = Path(__file__).resolve().parents[1] / "configs" / "sensors" / "tgs2620.toml"


@dataclass(frozen=True)
class MissionConfig:
    """One mission: map, team, method, sensors, seed and the runtime's settings."""

    map: str = "wind_tunnel"
    robots: int = 3
    method: str = "belief-sharing"
    sensors: str = "uncalibrated"
    seed: int = 0
    control_period_s: float = 0.2
    max_time_s: float = 900.0
    belief_cell_m: float = 0.2
    plume: str = DEFAULT_PLUME_MODEL  # the estimator's plume model (world.plume_models registry)
    link_loss: float = 0.0
    link_links: str = ""          # per-link losses, "0->2=0.5,*->1=0.2"
    link_partition: str = ""      # robots cut off for a while, "1@60-120" (simulated seconds)
    link_burst: str = ""          # Gilbert–Elliott bursts, "p_enter,p_leave[,loss_bad]"
    belief_codec: str = DEFAULT_BELIEF_CODEC
    faults: str = ""              # faulty robots, "1:stuck", "0:reversed,3:poison" (reliability)
    sensor_file: str = str(DEFAULT_SENSOR_FILE)
    robot: RobotParams = field(default_factory=RobotParams)

    def __post_init__(self):
        def bad(key, problem):
            return ConfigError("<mission>", key, problem)

        if self.method not in METHODS:
            raise bad("method", f"must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.sensors not in SENSOR_SETTINGS:
            raise bad("sensors", f"must be one of {', '.join(SENSOR_SETTINGS)}, got {self.sensors!r}")
        if self.plume not in PLUME_MODELS:
            raise bad("plume", f"must be one of {', '.join(PLUME_MODELS)}, got {self.plume!r}")
        if self.robots < 1:
            raise bad("robots", f"must be >= 1, got {self.robots}")
        if self.belief_codec not in BELIEF_CODECS:
            raise bad("belief_codec", f"must be one of {', '.join(BELIEF_CODECS)}, got {self.belief_codec!r}")
        if not 0.0 <= self.link_loss <= 1.0:
            raise bad("link_loss", f"must be in [0, 1], got {self.link_loss}")
        for key, parse in (("link_links", parse_links), ("link_partition", parse_partitions),
                           ("link_burst", parse_burst)):
            try:
                parse(getattr(self, key))
            except ValueError as exc:
                raise bad(key, str(exc)) from None
        if not self.control_period_s > 0 or not self.max_time_s > 0:
            raise bad("control_period_s", "control_period_s and max_time_s must be positive")
        try:
            faults = self.fault_map()
        except ValueError as exc:
            raise bad("faults", str(exc)) from None
        if any(not 0 <= r < self.robots for r in faults):
            raise bad("faults", f"robot ids must be in [0, {self.robots - 1}], got {sorted(faults)}")

    def fault_map(self) -> dict[int, str]:
        """{robot id: fault} from ``faults``; faults are stuck, reversed (sensor) and poison (belief)."""
        out = {}
        for item in filter(None, (t.strip() for t in self.faults.split(","))):
            rid, _, kind = item.partition(":")
            if not rid.isdigit() or kind not in FAULT_KINDS:
                raise ValueError(f"fault {item!r} must look like 1:stuck (kinds: {', '.join(FAULT_KINDS)})")
            out[int(rid)] = kind
        return out

    def link_spec(self) -> LinkLossSpec:
        """The loss every receiver applies (swarm.linkloss)."""
        return LinkLossSpec(self.link_loss, parse_links(self.link_links), parse_partitions(self.link_partition), parse_burst(self.link_burst))


class LinkModel:
    """The directed links between the robots: one ``ReceiverLinks`` per receiver, each with its own
    generator from the trial seed — the very objects the swarm's robots use on their receive path."""

    def __init__(self, n: int, spec: LinkLossSpec | float, seed: int):
        spec = spec if isinstance(spec, LinkLossSpec) else LinkLossSpec(default=float(spec))
        self.receivers = [ReceiverLinks(spec, r, receiver_rng(seed, r)) for r in range(n)]

    def delivers(self, sender: int, receiver: int, t_sim: float = 0.0) -> bool:
        return self.receivers[receiver].delivers(sender, t_sim)


def belief_grid(spec: MapSpec, cell_size_m: float) -> BeliefGrid:
    """Candidate cells of ``cell_size_m`` whose centre is in free space."""
    nx = round(spec.width_m / cell_size_m)
    ny = round(spec.height_m / cell_size_m)
    xs = (np.arange(nx) + 0.5) * cell_size_m
    ys = (np.arange(ny) + 0.5) * cell_size_m
    free = np.array([[spec.is_free(x, y) for x in xs] for y in ys])
    return BeliefGrid(cell_size_m=cell_size_m, free=free)


@dataclass
class Mission:
    """Everything a batch mission is made of, and what it recorded."""

    config: MissionConfig
    spec: MapSpec
    world: World
    robots: list[Robot]
    grid: BeliefGrid
    table: PredictionTable
    source_xy: np.ndarray
    sensors: list[SensorParams]
    trajectories: list[list[np.ndarray]] = field(default_factory=list)
    link: LinkModel | None = None
    bytes_sent: np.ndarray | None = None
    messages_dropped: int = 0


@dataclass(frozen=True, eq=False)
class Knowledge:
    """What every robot knows before it starts: the map it plans on, the candidate cells and the
    plume model's prediction table (built from the map, never from the world's ground truth)."""

    spec: MapSpec
    grid: BeliefGrid
    occupancy: OccupancyGrid
    table: PredictionTable
    robot_radius_m: float


def trial_streams(config: MissionConfig) -> list[np.random.SeedSequence]:
    """The seed streams of a trial: trial draws, gas, link model, then one per robot."""
    return np.random.SeedSequence(config.seed).spawn(3 + config.robots)


def build_world(config: MissionConfig, cache_dir: str | Path | None = None) -> tuple[MapSpec, World]:
    """The trial's world: source and starts drawn from the trial stream, gas from its own."""
    spec = resolve_map(config.map)
    wind = load_wind(spec, cache_dir=cache_dir)
    params = world_params(spec)
    streams = trial_streams(config)
    trial_rng, gas_rng = np.random.default_rng(streams[0]), np.random.default_rng(streams[1])
    source = draw_source(spec, trial_rng)
    starts = draw_starts(spec, config.robots, trial_rng, params.robot)
    return spec, World(spec, wind, source, starts, gas_rng, params)


def build_knowledge(config: MissionConfig, cache_dir: str | Path | None = None) -> Knowledge:
    """The map, belief grid and plume table the robots of this mission use."""
    spec = resolve_map(config.map)
    wind = load_wind(spec, cache_dir=cache_dir)
    params = world_params(spec)
    grid = belief_grid(spec, config.belief_cell_m)
    plume = PlumeParams()
    values = plume_model(config.plume).table(spec, wind, grid.centers_m(), cache_dir=cache_dir)
    coarse_shape = (round(spec.height_m / plume.cell_size_m), round(spec.width_m / plume.cell_size_m))
    table = PredictionTable(cell_size_m=plume.cell_size_m, shape=coarse_shape, values=values)
    occupancy = OccupancyGrid(cell_size_m=spec.cell_size_m, solid=rasterize(spec).solid)
    return Knowledge(spec, grid, occupancy, table, params.robot.radius_m)


def build_robot(config: MissionConfig, m: int, knowledge: Knowledge) -> Robot:
    """Robot ``m`` of the team: its sensor (paper baselines 100 / 500 / 1500 Ω in turn) and its
    own seeded generator."""
    if not 0 <= m < config.robots:
        raise ConfigError("<mission>", "robot id", f"must be in [0, {config.robots - 1}], got {m}")
    team = tuple(range(config.robots))
    robot_params = replace(config.robot, method=config.method, radius_m=knowledge.robot_radius_m,
                           belief_codec=config.belief_codec)
    baseline = PAPER_BASELINES_OHM[m % len(PAPER_BASELINES_OHM)]
    sensor = load_sensor_params(config.sensor_file, baseline_ohm=baseline)
    if config.sensors == "calibrated":
        sensor = replace(sensor, calibrated=True)
    fault = config.fault_map().get(m)
    if fault in ("stuck", "reversed"):
        sensor = replace(sensor, fault=fault)
    elif fault == "poison":
        robot_params = replace(robot_params, poison_xy=tuple(float(v) for v in trial_source(config, knowledge.spec)))
    rng = np.random.default_rng(trial_streams(config)[3 + m])
    return Robot(m, team, robot_params, knowledge.grid, knowledge.occupancy, knowledge.table, sensor, rng)


def trial_source(config: MissionConfig, spec: MapSpec) -> np.ndarray:
    """The trial's true source (the first draw of the trial stream, as build_world makes it); only
    fault injection, which plays an adversary that knows the truth, uses it on the robot side."""
    return draw_source(spec, np.random.default_rng(trial_streams(config)[0]))


def mission_wire(config: MissionConfig, grid: BeliefGrid, keys: Keys = Keys()) -> Wire:
    """The encoder/decoder every robot of the mission uses (both runtimes)."""
    return Wire(grid.free, grid.cell_size_m, config.belief_codec, keys=keys)


def build_mission(config: MissionConfig, cache_dir: str | Path | None = None) -> Mission:
    """Draw the trial from the seed and set up the world and the robots.

    Streams from ``SeedSequence(seed)``: the trial draws (source, starts), the gas, the link
    model, then one per robot — so the four configurations of a trial (method × sensors) share
    the source, the starts and the gas field.
    """
    spec, world = build_world(config, cache_dir)
    knowledge = build_knowledge(config, cache_dir)
    robots = [build_robot(config, m, knowledge) for m in range(config.robots)]
    return Mission(config, spec, world, robots, knowledge.grid, knowledge.table, world.source_xy.copy(),
                   [r.sensor_params for r in robots], link=LinkModel(config.robots, config.link_spec(), config.seed))


def run_mission(config: MissionConfig, cache_dir: str | Path | None = None,
                mission: Mission | None = None) -> tuple[dict, Mission]:
    """Fly one mission to its declaration (or ``max_time_s``); returns the result record
    (DESIGN §8) and the mission with its recordings.

    Every message goes through the wire codec (encoded once, decoded for the receivers), so
    peers' beliefs are quantized exactly as on the network and ``bytes_sent`` counts the
    encoded bytes times the receivers, as a full mesh carries them."""
    t0 = time.perf_counter()
    mission = build_mission(config, cache_dir) if mission is None else mission
    world, robots = mission.world, mission.robots
    wire = mission_wire(config, mission.grid)
    n = len(robots)
    inboxes: list[list[Message]] = [[] for _ in robots]
    bytes_sent = np.zeros(n, dtype=np.int64)
    dropped = 0
    mission.trajectories = [[world.poses[m].copy()] for m in range(n)]
    steps = math.ceil(config.max_time_s / config.control_period_s)
    t_loop = time.perf_counter()
    for _ in range(steps):
        commands = np.zeros((n, 2))
        outboxes = []
        for m, robot in enumerate(robots):
            s = world.sense(m)
            obs = Observation(t_s=world.t_s, pose=s.pose, sample_t_s=s.sample_t_s,
                              positions_m=s.positions_m, concentration_ppm=s.concentration_ppm)
            # the receiver's link model decides as the robot takes its messages, in (sender, seq)
            # order — where and when the swarm's robots decide
            inbox = [msg for msg in inboxes[m] if mission.link.delivers(msg.sender, m, msg.t_sim)]
            dropped += len(inboxes[m]) - len(inbox)
            out = robot.step(obs, inbox)
            inboxes[m] = []
            commands[m] = out.command
            outboxes.append(out.outbox)
        for m, outbox in enumerate(outboxes):
            for msg in outbox:
                key = wire.key_for(msg)
                payload = wire.encode(msg)
                bytes_sent[m] += len(payload) * (n - 1)
                received = wire.decode(key, payload)
                for r in range(n):
                    if r != m:
                        inboxes[r].append(received)
        if all(r.phase == DECLARED for r in robots):
            break
        world.step(commands, config.control_period_s)
        for m in range(n):
            mission.trajectories[m].append(world.poses[m].copy())
    mission.bytes_sent = bytes_sent
    mission.messages_dropped = dropped
    record = result_record(mission, time.perf_counter() - t0)
    record["loop_wall_s"] = round(time.perf_counter() - t_loop, 3)
    return record, mission


def result_record(mission: Mission, wall_s: float) -> dict:
    """The result record of DESIGN §8 (names are a contract: add fields, never rename)."""
    reports = [r.report(mission.world.t_s, int(b), 0) for r, b in zip(mission.robots, mission.bytes_sent)]
    return compose_record(mission.config, mission.source_xy, reports, mission.world.path_length_m,
                          mission.world.t_s, mission.messages_dropped, wall_s, runtime="batch")


def compose_record(cfg: MissionConfig, source_xy, reports: list[ReportMessage], path_m, t_sim_s: float,
                   messages_dropped: int, wall_s: float, runtime: str) -> dict:
    """The result record from the robots' reports and the world's account; shared by the batch
    and the swarm runtime, so with the same inputs the two records are the same."""
    reports = sorted(reports, key=lambda r: r.sender)
    lead = next((r for r in reports if r.declared), reports[0])
    declared = np.asarray(lead.estimate_xy, dtype=float)
    error = float(np.hypot(*(declared - np.asarray(source_xy, dtype=float))))
    per_robot = [int(r.bytes_sent) for r in reports]
    return {
        "map": cfg.map,
        "seed": cfg.seed,
        "method": cfg.method,
        "sensors": cfg.sensors,
        "robots": cfg.robots,
        "true_source_xy_m": [round(float(v), 4) for v in source_xy],
        "declared_xy_m": [round(float(v), 4) for v in declared],
        "error_m": round(error, 4),
        "success": bool(error <= 0.5),
        "declared": bool(lead.declared),
        "team_path_m": round(float(np.sum(path_m)), 3),
        "iterations": int(max(r.iteration for r in reports)),
        "t_sim_s": round(float(t_sim_s), 3),
        "wall_s": round(wall_s, 3),
        "final_entropy": round(float(lead.final_entropy), 4),
        "bytes_sent": {"per_robot": per_robot, "total": int(sum(per_robot))},
        "messages_dropped": int(messages_dropped),
        "messages_malformed": int(sum(r.messages_malformed for r in reports)),
        "measurements": [int(r.measurements) for r in reports],
        "link_loss": cfg.link_loss,
        "link_links": cfg.link_links,
        "link_partition": cfg.link_partition,
        "link_burst": cfg.link_burst,
        "belief_codec": cfg.belief_codec,
        "plume": cfg.plume,
        "faults": cfg.faults,
        "runtime": runtime,
        "config": {"control_period_s": cfg.control_period_s, "max_time_s": cfg.max_time_s,
                   "belief_cell_m": cfg.belief_cell_m, "robot": _plain(asdict(cfg.robot))},
    }


def _plain(value):
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value
