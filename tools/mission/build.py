"""What a mission is made of, built from its config the same way in both runtimes: the trial's
seed streams, the world, the robots' model description (by default copies of the truth's values)
and the prior knowledge built from it (knowledge/build.py: map, candidate cells, plume table),
each robot with its sensor and generator, and the mission's wire. This module sees both the
truth and the robots' model; neither sees the other."""

from __future__ import annotations

from dataclasses import fields, replace
from pathlib import Path

import numpy as np

from knowledge.build import Knowledge, ModelDescription, build_knowledge
from knowledge.mixing import TurbulentMixing
from knowledge.plume import PlumeParams
from swarm.anemometer import anemometer_rng
from swarm.errors import ConfigError
from swarm.grids import BeliefGrid
from swarm.methods import method_class
from swarm.radio import Walls
from swarm.robot import BeliefPoison, Robot
from swarm.sensor import load_sensor_params
from swarm.wire import Keys, Wire
from tools.mission.config import MissionConfig
from world.filaments import FilamentParams
from world.flow import WindField
from world.geometry import rasterize
from world.maps import MapError, MapSpec, resolve_map
from world.physics import InflowVariation, world_params
from world.scenario import draw_source, draw_starts
from world.simulation import World, WorldParams
from world.wind import WindParams, load_wind

PAPER_BASELINES_OHM = (100.0, 500.0, 1500.0)


def trial_streams(config: MissionConfig) -> list[np.random.SeedSequence]:
    """The seed streams of a trial: trial draws, gas, link model, then one per robot — so the four
    configurations of a trial (method × sensors) share the source, the starts and the gas field."""
    return np.random.SeedSequence(config.seed).spawn(3 + config.robots)


def truth_wind(config: MissionConfig, cache_dir: str | Path | None = None) -> tuple[MapSpec, WindField]:
    """The truth's map and mean wind: the map's own (solved or imported), or the LBM run with the
    mission's ``truth.eddy_viscosity_m2ps`` where that departs from the solver's default."""
    spec = resolve_map(config.map)
    params = WindParams(eddy_viscosity_m2ps=config.truth.eddy_viscosity_m2ps)
    return spec, load_wind(spec, params, cache_dir=cache_dir)


def truth_params(config: MissionConfig, spec: MapSpec) -> WorldParams:
    """The world's physics for the truth's map, with the mission's time-varying inflow (if any)."""
    params = world_params(spec)
    t = config.truth
    inflow = InflowVariation(
        speed_amplitude=t.inflow_speed_amplitude,
        speed_period_s=t.inflow_speed_period_s,
        swing_deg=t.inflow_swing_deg,
        swing_period_s=t.inflow_swing_period_s,
    )
    # off, the world keeps its map's own params (InflowVariation(), bit for bit today's world)
    return replace(params, inflow=inflow) if inflow.active else params


def build_world(config: MissionConfig, cache_dir: str | Path | None = None) -> tuple[MapSpec, World]:
    """The trial's world: source and starts drawn from the trial stream, gas from its own; the
    truth's map and wind (``truth_wind``) and physics (``truth_params``)."""
    spec, wind = truth_wind(config, cache_dir)
    params = truth_params(config, spec)
    streams = trial_streams(config)
    trial_rng, gas_rng = np.random.default_rng(streams[0]), np.random.default_rng(streams[1])
    source = draw_source(spec, trial_rng)
    starts = draw_starts(spec, config.robots, trial_rng, params.robot)
    return spec, World(spec, wind, source, starts, gas_rng, params)


def assumed_mixing(gas: FilamentParams) -> TurbulentMixing:
    """The truth's filament mixing as the model's own parameters: each field of TurbulentMixing
    copied from the FilamentParams field of the same name."""
    return TurbulentMixing(**{f.name: getattr(gas, f.name) for f in fields(TurbulentMixing)})


def model_description(config: MissionConfig) -> ModelDescription:
    """The environment the robots of this mission assume: the map they believe (``model_map``, by
    default the truth's ``map``), and copies of the truth's filament mixing and robot radius
    (``world_params`` of the truth's map; the robots know their own bodies) — by default the
    knowledge matches the world without being built from it."""
    try:
        spec = resolve_map(config.believed_map)
    except MapError as exc:
        if not config.model_map:
            raise
        raise ConfigError("<mission>", "model_map", f"{config.model_map!r}: {exc}") from None
    truth = world_params(resolve_map(config.map))
    return ModelDescription(
        spec=spec,
        mixing=assumed_mixing(truth.gas),
        plume=PlumeParams(),
        plume_model=config.plume,
        belief_cell_m=config.belief_cell_m,
        robot_radius_m=truth.robot.radius_m,
        wind_prior=config.model,
    )


def mission_knowledge(config: MissionConfig, cache_dir: str | Path | None = None) -> Knowledge:
    """The map, belief grid and plume table the robots of this mission use (knowledge.build, from
    the mission's model description)."""
    return build_knowledge(model_description(config), cache_dir)


def mission_walls(config: MissionConfig, spec: MapSpec | None = None) -> Walls:
    """The solid cells of the truth's map (``spec``, or the mission's ``map``) that a radio of
    limited range crosses (swarm.radio): the simulated radio goes through the real walls, whatever
    map the robots believe."""
    spec = resolve_map(config.map) if spec is None else spec
    return Walls(rasterize(spec).solid, spec.cell_size_m)


def build_robot(config: MissionConfig, m: int, knowledge: Knowledge) -> Robot:
    """Robot ``m`` of the team: its sensor (paper baselines 100 / 500 / 1500 Ω in turn) and its
    own seeded generator."""
    if not 0 <= m < config.robots:
        raise ConfigError("<mission>", "robot id", f"must be in [0, {config.robots - 1}], got {m}")
    team = tuple(range(config.robots))
    baseline = PAPER_BASELINES_OHM[m % len(PAPER_BASELINES_OHM)]
    sensor = load_sensor_params(config.sensor_file, baseline_ohm=baseline)
    if config.sensors == "calibrated":
        sensor = replace(sensor, calibrated=True)
    fault = config.fault_map().get(m)
    poison = None
    if fault in ("stuck", "reversed"):
        sensor = replace(sensor, fault=fault)
    elif fault == "poison":
        # an adversary that knows the truth: the source drawn on the truth's map, not the robots' model
        poison = BeliefPoison(tuple(float(v) for v in trial_source(config, resolve_map(config.map))))
    rng = np.random.default_rng(trial_streams(config)[3 + m])
    # a robot with an anemometer draws its noise from the anemometer's own stream, so adding one
    # to a method changes no other draw
    carries = method_class(config.method).needs_anemometer or config.robot.wind.on
    wind_rng = anemometer_rng(config.seed, m) if carries else None
    return Robot(
        m,
        team,
        config.robot,
        knowledge.grid,
        knowledge.occupancy,
        knowledge.table,
        sensor,
        rng,
        method=config.method,
        belief_codec=config.belief_codec,
        radius_m=knowledge.robot_radius_m,
        poison=poison,
        wind_rng=wind_rng,
    )


def trial_source(config: MissionConfig, spec: MapSpec) -> np.ndarray:
    """The trial's true source (the first draw of the trial stream, as build_world makes it); only
    fault injection, which plays an adversary that knows the truth, uses it on the robot side."""
    return draw_source(spec, np.random.default_rng(trial_streams(config)[0]))


def mission_wire(config: MissionConfig, grid: BeliefGrid, keys: Keys = Keys()) -> Wire:
    """The encoder/decoder every robot of the mission uses (both runtimes)."""
    return Wire(grid.free, grid.cell_size_m, config.belief_codec, keys=keys)
