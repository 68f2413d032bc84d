"""Batch runtime: the world and M robots in one process — the swarm's world and robot node machines
on the in-process bus (tools/bus.py) instead of Zenoh, so delivery, lockstep, recovery and the
record are the swarm's by construction, without processes."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from swarm import lockstep
from swarm.grids import BeliefGrid, PredictionTable
from swarm.linkloss import ReceiverLinks, receiver_rng
from swarm.node.machine import RobotMachine
from swarm.recovery import RecoveryLinks, recovery_rng
from swarm.robot import Robot
from swarm.sensor import SensorParams
from swarm.wire import LinkLossSpec, SharedDecodes
from tools.bus import Bus, RobotPort, SimClock, WorldPort, run_on_bus
from tools.mission import (
    MissionConfig,
    build_robot,
    build_world,
    compose_record,
    mission_knowledge,
    mission_walls,
    mission_wire,
)
from world.maps import MapSpec
from world.node.machine import WorldMachine
from world.simulation import World

_LOG = logging.getLogger("gsl.batch")
_LOG.setLevel(logging.WARNING)  # the machines' progress lines are the swarm's; a batch run prints none


class LinkModel:
    """The directed links between the robots: one ``ReceiverLinks`` per receiver, each with its own
    generator from the trial seed — the very objects the swarm's robots use on their receive path."""

    def __init__(self, n: int, spec: LinkLossSpec | float, seed: int):
        spec = spec if isinstance(spec, LinkLossSpec) else LinkLossSpec(default=float(spec))
        self.receivers = [ReceiverLinks(spec, r, receiver_rng(seed, r)) for r in range(n)]
        self.recovery = [RecoveryLinks(spec, r, recovery_rng(seed, r)) for r in range(n)]

    def delivers(self, sender: int, receiver: int, t_sim: float = 0.0) -> bool:
        return self.receivers[receiver].delivers(sender, t_sim)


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
    recovery_bytes: np.ndarray | None = None
    belief_bytes: np.ndarray | None = None
    recovery_replies: np.ndarray | None = None
    radio: list[tuple[int, ...]] = field(default_factory=list)  # per robot: RobotMachine.radio_counts


def build_mission(config: MissionConfig, cache_dir: str | Path | None = None) -> Mission:
    """Draw the trial from the seed and set up the world and the robots (tools.mission.build;
    the streams are laid out in ``trial_streams``)."""
    spec, world = build_world(config, cache_dir)
    knowledge = mission_knowledge(config, cache_dir)
    robots = [build_robot(config, m, knowledge) for m in range(config.robots)]
    return Mission(
        config,
        spec,
        world,
        robots,
        knowledge.grid,
        knowledge.table,
        world.source_xy.copy(),
        [r.sensor_params for r in robots],
        link=LinkModel(config.robots, config.link_spec(), config.seed),
    )


def run_mission(
    config: MissionConfig, cache_dir: str | Path | None = None, mission: Mission | None = None
) -> tuple[dict, Mission]:
    """Fly one mission to its declaration (or ``max_time_s``); returns the result record
    (docs/architecture.md, the result record) and the mission with its recordings.

    The world's and the robots' node machines — the swarm's — run over the in-process bus
    (tools/bus.py): every message goes through the wire codec (encoded once, decoded for the
    receivers), so peers' beliefs are quantized exactly as on the network and ``bytes_sent``
    counts the encoded bytes times the receivers, as a full mesh carries them (swarm.lockstep)."""
    t0 = time.perf_counter()
    mission = build_mission(config, cache_dir) if mission is None else mission
    wire = SharedDecodes(mission_wire(config, mission.grid))
    n = len(mission.robots)
    walls = mission_walls(config, mission.spec)
    clock = SimClock()
    bus = Bus()
    world = WorldMachine(
        mission.world,
        wire,
        n,
        config.control_period_s,
        lockstep.max_steps(config.max_time_s, config.control_period_s),
        log=_LOG.getChild("world"),
        clock=clock,
    )
    machines = [
        RobotMachine(
            robot,
            wire,
            links=mission.link.receivers[m],
            seed=config.seed,
            now=clock,
            recovery_links=mission.link.recovery[m],
            walls=walls,
        )
        for m, robot in enumerate(mission.robots)
    ]
    world_port = WorldPort(world, bus)
    robot_ports = [RobotPort(machine, bus, _LOG.getChild(f"robot{m}")) for m, machine in enumerate(machines)]
    t_loop = time.perf_counter()
    run_on_bus(world_port, robot_ports, clock)
    t_end = time.perf_counter()
    assert world.outcome is not None
    poses = world.outcome.result.trajectories  # (ticks + 1, M, 3)
    mission.trajectories = [[p.copy() for p in poses[:, m]] for m in range(n)]
    mission.bytes_sent = np.array([m.bytes_sent for m in machines], dtype=np.int64)
    mission.recovery_bytes = np.array([m.recovery_bytes for m in machines], dtype=np.int64)
    mission.belief_bytes = np.array([m.belief_bytes for m in machines], dtype=np.int64)
    mission.recovery_replies = np.array([m.recovery_replies for m in machines], dtype=np.int64)
    mission.messages_dropped = sum(m.messages_dropped for m in machines)
    mission.radio = [m.radio_counts() for m in machines]
    record = result_record(mission, time.perf_counter() - t0)
    record["loop_wall_s"] = round(t_end - t_loop, 3)
    return record, mission


def result_record(mission: Mission, wall_s: float) -> dict:
    """The mission's result record (tools.mission.record), from the batch runtime's account."""
    reports = [
        replace(
            r.report(mission.world.t_s, int(b), 0),
            recovery_replies=int(mission.recovery_replies[m]) if mission.recovery_replies is not None else 0,
            recovery_bytes=int(mission.recovery_bytes[m]) if mission.recovery_bytes is not None else 0,
            belief_bytes=int(mission.belief_bytes[m]) if mission.belief_bytes is not None else 0,
            radio=mission.radio[m] if mission.radio else (),
        )
        for m, (r, b) in enumerate(zip(mission.robots, mission.bytes_sent))
    ]
    return compose_record(
        mission.config,
        mission.source_xy,
        reports,
        mission.world.path_length_m,
        mission.world.t_s,
        mission.messages_dropped,
        wall_s,
        runtime="batch",
    )
