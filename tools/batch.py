"""Batch runtime: the world and M robots in one process, lockstep, with the robots' messages routed
in memory through a link model — the same core the Zenoh swarm runs, without processes."""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from swarm import lockstep
from swarm.grids import BeliefGrid, PredictionTable
from swarm.linkloss import ReceiverLinks, receiver_rng
from swarm.recovery import History, RecoveryLinks, RecoveryRequest, recovery_rng
from swarm.robot import DECLARED, Robot
from swarm.sensor import SensorParams
from swarm.wire import BeliefMessage, LinkLossSpec, Message
from tools.mission import MissionConfig, build_robot, build_world, compose_record, mission_knowledge, mission_wire
from world.maps import MapSpec
from world.simulation import World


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

    Every message goes through the wire codec (encoded once, decoded for the receivers), so
    peers' beliefs are quantized exactly as on the network and ``bytes_sent`` counts the
    encoded bytes times the receivers, as a full mesh carries them (swarm.lockstep)."""
    t0 = time.perf_counter()
    mission = build_mission(config, cache_dir) if mission is None else mission
    world, robots = mission.world, mission.robots
    wire = mission_wire(config, mission.grid)
    n = len(robots)
    inboxes: list[list[Message]] = [[] for _ in robots]
    recovered: list[list[Message]] = [[] for _ in robots]  # replies, for the next step
    histories = [History() for _ in robots]
    bytes_sent = np.zeros(n, dtype=np.int64)
    mission.recovery_bytes = np.zeros(n, dtype=np.int64)
    mission.belief_bytes = np.zeros(n, dtype=np.int64)
    mission.recovery_replies = np.zeros(n, dtype=np.int64)
    dropped = 0
    mission.trajectories = [[world.poses[m].copy()] for m in range(n)]
    t_loop = time.perf_counter()
    for _ in range(lockstep.max_steps(config.max_time_s, config.control_period_s)):
        commands = np.zeros((n, 2))
        outboxes = []
        for m, robot in enumerate(robots):
            obs = lockstep.observation(world.sense(m), world.t_s)
            # the receiver's link model decides as the robot takes its messages — where and when
            # the swarm's robots decide
            inbox, lost = lockstep.deliver(inboxes[m], mission.link.receivers[m])
            dropped += len(lost)
            asked = robot.recovery_requests
            out = robot.step(obs, inbox + recovered[m], lost=lockstep.lost_shares(lost))
            inboxes[m], recovered[m] = [], []
            commands[m] = out.command
            outboxes.append((out.outbox, out.requests, asked))
        for m, (outbox, _, _) in enumerate(outboxes):
            for msg in outbox:
                payload = wire.encode(msg)
                bytes_sent[m] += lockstep.mesh_bytes(payload, n)
                if isinstance(msg, BeliefMessage):
                    mission.belief_bytes[m] += lockstep.mesh_bytes(payload, n)
                lockstep.record_share(histories[m], msg, payload)
                received = wire.decode(wire.key_for(msg), payload)
                for r in range(n):
                    if r != m:
                        inboxes[r].append(received)
        for m, (_, requests, asked) in enumerate(outboxes):
            recovered[m] = _recover(mission, m, requests, asked, histories, wire)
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


def _recover(
    mission: Mission, m: int, requests: list[RecoveryRequest], asked: int, histories: list[History], wire
) -> list[Message]:
    """Robot ``m``'s recovery requests of this tick, served from the peers' histories through the
    recovery links (swarm.lockstep, the rules the swarm's queries follow); the replies that came back."""
    t_sim = mission.world.t_s
    out = []
    plan = lockstep.recovery_plan(requests, mission.link.recovery[m], t_sim)
    for i, (req, reached, back) in enumerate(plan):
        request = lockstep.request_message(m, asked + i + 1, t_sim, req)
        mission.recovery_bytes[m] += len(wire.encode(request))
        reply = lockstep.serve(histories[req.peer], wire, req.peer, request) if reached else None
        if reply is None:
            continue
        mission.recovery_bytes[m] += len(reply)
        if back:
            mission.recovery_replies[m] += 1
            out.append(lockstep.recovered_message(wire, req, reply))
    return out


def result_record(mission: Mission, wall_s: float) -> dict:
    """The mission's result record (tools.mission.record), from the batch runtime's account."""
    reports = [
        replace(
            r.report(mission.world.t_s, int(b), 0),
            recovery_replies=int(mission.recovery_replies[m]) if mission.recovery_replies is not None else 0,
            recovery_bytes=int(mission.recovery_bytes[m]) if mission.recovery_bytes is not None else 0,
            belief_bytes=int(mission.belief_bytes[m]) if mission.belief_bytes is not None else 0,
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
