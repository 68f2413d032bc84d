"""What a mission is made of, built from its config the same way in both runtimes: the trial's
seed streams, the world, the robots' prior knowledge (map, candidate cells, plume table), each
robot with its sensor and generator, and the mission's wire."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from swarm.baselines.registry import robot_class
from swarm.errors import ConfigError
from swarm.grids import BeliefGrid, OccupancyGrid, PredictionTable
from swarm.robot import SURGE_CAST, Robot
from swarm.sensor import load_sensor_params
from swarm.wire import Keys, Wire
from tools.mission.config import MissionConfig
from world.geometry import rasterize
from world.maps import MapSpec, resolve_map
from world.physics import world_params
from world.plume import PlumeParams
from world.plume_models import plume_model
from world.scenario import draw_source, draw_starts
from world.simulation import World
from world.wind import load_wind

PAPER_BASELINES_OHM = (100.0, 500.0, 1500.0)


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
    """The seed streams of a trial: trial draws, gas, link model, then one per robot — so the four
    configurations of a trial (method × sensors) share the source, the starts and the gas field."""
    return np.random.SeedSequence(config.seed).spawn(3 + config.robots)


def belief_grid(spec: MapSpec, cell_size_m: float) -> BeliefGrid:
    """Candidate cells of ``cell_size_m`` whose centre is in free space."""
    nx = round(spec.width_m / cell_size_m)
    ny = round(spec.height_m / cell_size_m)
    xs = (np.arange(nx) + 0.5) * cell_size_m
    ys = (np.arange(ny) + 0.5) * cell_size_m
    free = np.array([[spec.is_free(x, y) for x in xs] for y in ys])
    return BeliefGrid(cell_size_m=cell_size_m, free=free)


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
    robot_params = replace(
        config.robot, method=config.method, radius_m=knowledge.robot_radius_m, belief_codec=config.belief_codec
    )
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
    cls = robot_class(config.method)
    extra = {}
    if config.method == SURGE_CAST:
        from swarm.anemometer import anemometer_rng  # its own stream: the other draws stay as they are

        extra["wind_rng"] = anemometer_rng(config.seed, m)
    return cls(m, team, robot_params, knowledge.grid, knowledge.occupancy, knowledge.table, sensor, rng, **extra)


def trial_source(config: MissionConfig, spec: MapSpec) -> np.ndarray:
    """The trial's true source (the first draw of the trial stream, as build_world makes it); only
    fault injection, which plays an adversary that knows the truth, uses it on the robot side."""
    return draw_source(spec, np.random.default_rng(trial_streams(config)[0]))


def mission_wire(config: MissionConfig, grid: BeliefGrid, keys: Keys = Keys()) -> Wire:
    """The encoder/decoder every robot of the mission uses (both runtimes)."""
    return Wire(grid.free, grid.cell_size_m, config.belief_codec, keys=keys)
