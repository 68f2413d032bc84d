"""The swarm's roles: ``swarm-world``, ``swarm-robot --id N``, ``swarm-router`` (one role per
process, each can run on its own host; ``swarm-up`` in tools/launcher.py starts them all on one).

Every role takes the same mission flags (tools.mission) or the mission file ``swarm-up`` writes,
so that each process derives the same trial from the seed, and the standard Zenoh flags
(``--mode --listen --connect --zenoh-config``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from swarm.errors import ConfigError, GslError
from swarm.linkloss import ReceiverLinks, receiver_rng
from swarm.transport import (
    add_zenoh_arguments,
    exit_on_sigterm,
    open_session,
    run_router,
    settings_from_args,
    setup_logging,
)
from swarm.wire import Keys, SharedDecodes, Wire
from tools.cli import ArgumentParser
from tools.mission import (
    add_role_arguments,
    build_robot,
    build_world,
    compose_record,
    mission_from_args,
    mission_knowledge,
    mission_walls,
    mission_wire,
)


# ------------------------------------------------------------------------------- role flags
def child_argv(mission_file: Path, args: argparse.Namespace) -> list[str]:
    """What every child of ``swarm-up`` is handed: the mission file it wrote and the run flags."""
    argv = ["--mission", str(mission_file), "--log-level", args.log_level]
    if args.prefix:
        argv += ["--prefix", args.prefix]
    if args.cache_dir:
        argv += ["--cache-dir", args.cache_dir]
    return argv


def bad_input(prog: str, exc: Exception) -> int:
    print(f"{prog}: {exc}", file=sys.stderr)
    return 2


# ------------------------------------------------------------------------------------- world
@dataclass(frozen=True)
class _WorldRun:
    """What a world run needs, once its flags and mission have been checked."""

    config: Any
    settings: Any
    spec: Any
    world: Any
    max_steps: int
    mission: Any
    resume: Any


def build_world_parser() -> ArgumentParser:
    from world.node import WorldTimeouts

    parser = ArgumentParser(prog="swarm-world", description=world_main.__doc__)
    add_role_arguments(parser)
    add_zenoh_arguments(parser)
    parser.add_argument(
        "--realtime",
        type=float,
        default=None,
        metavar="FACTOR",
        help="step on the wall clock, FACTOR × real time (default: lockstep)",
    )
    parser.add_argument(
        "--drivers",
        action="store_true",
        help="the bodies are simulated drivers' (swarm-driver --sim): serve only the gas at a position and "
        "record the bodies they report; needs --realtime",
    )
    parser.add_argument("--result", default=None, help="write the result record (JSON) here")
    parser.add_argument("--trajectory", default=None, help="write every robot's pose per tick (npz) here")
    parser.add_argument(
        "--start-timeout-s",
        type=float,
        default=WorldTimeouts.start_s,
        help="how long to wait for every robot to say hello (s)",
    )
    parser.add_argument(
        "--checkpoint",
        default=None,
        metavar="FILE",
        help="lockstep: write the world's state here at the start of every tick (atomically)",
    )
    parser.add_argument(
        "--resume",
        default=None,
        metavar="FILE",
        help="lockstep: go on with the mission of this checkpoint (no hello phase); a missing, "
        "corrupt or other mission's checkpoint exits 2",
    )
    parser.add_argument("--log-name", default="world", help=argparse.SUPPRESS)
    return parser


def _prepare_world(args: argparse.Namespace) -> _WorldRun:
    """Check the flags, build the mission's world (and read the checkpoint to resume from);
    raises GslError on bad input."""
    from swarm import lockstep
    from world.node import checkpoint_mission, read_checkpoint

    if args.realtime is not None and not args.realtime > 0:
        raise ConfigError("--realtime", "FACTOR", f"must be > 0, got {args.realtime}")
    if args.drivers and args.realtime is None:
        raise ConfigError("--drivers", "realtime", "a world of drivers runs on the wall clock: give --realtime FACTOR")
    if args.realtime is not None and (args.checkpoint or args.resume):
        raise ConfigError(
            "--checkpoint" if args.checkpoint else "--resume",
            "realtime",
            "checkpoints are for lockstep runs; drop --realtime",
        )
    config = mission_from_args(args)
    settings = settings_from_args(args)
    settings.config()  # a bad Zenoh file fails here with exit code 2
    spec, world = build_world(config, args.cache_dir)
    max_steps = lockstep.max_steps(config.max_time_s, config.control_period_s)
    mission = checkpoint_mission(
        spec.name, spec.content_hash(), config.seed, config.robots, config.control_period_s, max_steps
    )
    resume = read_checkpoint(args.resume, mission, world) if args.resume else None
    return _WorldRun(config, settings, spec, world, max_steps, mission, resume)


def _run_world_node(args: argparse.Namespace, run: _WorldRun, log):
    """Serve the mission over Zenoh until it ends; the node's outcome."""
    from world.node import WorldNode, WorldTimeouts

    config = run.config
    wire = Wire(None, keys=Keys(args.prefix))  # the world never handles beliefs
    with open_session(run.settings, what="swarm-world") as session:
        node = WorldNode(
            run.world,
            wire,
            session,
            config.robots,
            config.control_period_s,
            run.max_steps,
            args.realtime,
            replace(WorldTimeouts(), start_s=args.start_timeout_s),
            log,
            checkpoint=args.checkpoint or None,
            mission=run.mission,
            resume=run.resume,
            drivers=args.drivers,
        )
        return node.run()


def _world_record(args: argparse.Namespace, config, outcome, t_start: float, log) -> None:
    """Compose the result record from the robots' reports, log it, write it (and the trajectory)."""
    reports = list(outcome.reports.values())
    dropped = sum(r.messages_dropped for r in reports)
    record = compose_record(
        config,
        outcome.result.source_xy,
        reports,
        outcome.result.path_m,
        outcome.result.t_sim,
        dropped,
        time.perf_counter() - t_start,
        runtime="swarm",
    )
    record["loop_wall_s"] = round(outcome.wall_s, 3)
    record["robots_reported"] = sorted(outcome.reports)
    record["belief_latency_ms"] = {str(r.sender): list(r.latency_ms) for r in reports}  # p50, p99, max
    record["messages_late"] = sum(r.messages_late for r in reports)
    record["messages_malformed"] += outcome.malformed
    log.info(
        "declared (%.2f, %.2f) m, true source (%.2f, %.2f) m: error %.2f m (%s) after %d iterations, "
        "t_sim %.1f s, %.1f s wall",
        *record["declared_xy_m"],
        *record["true_source_xy_m"],
        record["error_m"],
        "success" if record["success"] else "failure",
        record["iterations"],
        record["t_sim_s"],
        outcome.wall_s,
    )
    if args.result:
        Path(args.result).write_text(json.dumps(record) + "\n")
    if args.trajectory:
        np.savez_compressed(args.trajectory, poses=outcome.result.trajectories)


def world_main(argv: list[str] | None = None) -> int:
    """swarm-world: the simulator; serves sensor queries, takes commands, is the clock."""
    args = build_world_parser().parse_args(argv)
    log = setup_logging(args.log_name, args.log_level)
    t_start = time.perf_counter()
    try:
        run = _prepare_world(args)
    except GslError as exc:
        return bad_input("swarm-world", exc)
    exit_on_sigterm()
    config = run.config
    log.info(
        "map %s, %d robots, %s, %s sensors, seed %d; source hidden at (%.2f, %.2f) m",
        run.spec.name,
        config.robots,
        config.method,
        config.sensors,
        config.seed,
        *run.world.source_xy,
    )
    outcome = _run_world_node(args, run, log)
    missing = sorted(set(range(config.robots)) - set(outcome.reports))
    if missing:
        log.error("no report from robots %s: the record covers the others", missing)
    if not outcome.reports:
        log.error("no robot reported; no result record")
        return 1
    _world_record(args, config, outcome, t_start, log)
    return 0


# ------------------------------------------------------------------------------------- robot
def build_robot_parser() -> ArgumentParser:
    from swarm.node import NodeTimeouts

    parser = ArgumentParser(prog="swarm-robot", description=robot_main.__doc__)
    parser.add_argument(
        "--id", required=True, help="this robot's id, 0 … robots−1; or A-B: robots A to B in this one process"
    )
    add_role_arguments(parser)
    add_zenoh_arguments(parser)
    parser.add_argument(
        "--start-timeout-s",
        type=float,
        default=NodeTimeouts.start_s,
        help="how long to wait for the peers and the world to appear (s)",
    )
    parser.add_argument(
        "--driver",
        action="store_true",
        help="the body is a driver's (swarm-driver, a ROS 2 bridge, a real robot's): step on its clock, "
        "without lockstep, on its pose estimate and measured readings (docs/hardware.md)",
    )
    parser.add_argument(
        "--pose-stale-s",
        type=float,
        default=None,
        help="with --driver: no pose from the driver this long (wall s) is a fault; the robot stops its body "
        "and leaves the team (default 2)",
    )
    parser.add_argument("--log-name", default=None, help=argparse.SUPPRESS)
    return parser


def measured_wind(config):
    """The mission as a robot on a driver flies it: its driver's anemometer readings are measured
    (the driver's instrument has the noise), so the robot's own instrument model keeps its
    readout period and threshold but adds no noise again (``AnemometerParams.without_noise``)."""
    r = config.robot
    robot = replace(
        r,
        surge=replace(r.surge, anemometer=r.surge.anemometer.without_noise()),
        wind=replace(r.wind, anemometer=r.wind.anemometer.without_noise()),
    )
    return replace(config, robot=robot)


def robot_ids(text: str, team: int) -> list[int]:
    """``--id``: one robot ``"3"``, or several in one process ``"0-15"``; ConfigError when outside the team."""
    try:
        first, _, last = text.partition("-")
        ids = list(range(int(first), int(last or first) + 1))
    except ValueError:
        raise ConfigError("--id", "id", f"must be a robot id or a range A-B, got {text!r}") from None
    if not ids or not all(0 <= i < team for i in ids):
        raise ConfigError("--id", "id", f"must be in [0, {team - 1}] for a team of {team}, got {text!r}")
    return ids


def robot_main(argv: list[str] | None = None) -> int:
    """swarm-robot: one robot (sensor, estimator, fusion, allocation, planner) as its own process,
    or several robots in one process (``--id A-B``) on one Zenoh session."""
    args = build_robot_parser().parse_args(argv)
    log = setup_logging(f"robot{args.id}" if args.log_name is None else args.log_name, args.log_level)
    try:
        config = mission_from_args(args)
        ids = robot_ids(args.id, config.robots)
        if args.driver and len(ids) > 1:
            raise ConfigError("--id", "id", "one robot per process on a driver (--driver): give one id")
        settings = settings_from_args(args)
        settings.config()  # a bad Zenoh file fails here with exit code 2
        if args.pose_stale_s is not None and not (args.driver and args.pose_stale_s > 0):
            raise ConfigError("--pose-stale-s", "S", "needs --driver and a positive number of seconds")
        knowledge = mission_knowledge(config, args.cache_dir)
        if args.driver:
            config = measured_wind(config)
        robots = [build_robot(config, i, knowledge) for i in ids]
    except GslError as exc:
        return bad_input("swarm-robot", exc)
    exit_on_sigterm()
    wire = mission_wire(config, knowledge.grid, Keys(args.prefix))
    for robot in robots:
        log.info(
            "robot %d of %d on %s: %s, sensor R0 = %.0f Ω%s, %d candidate cells",
            robot.id,
            config.robots,
            knowledge.spec.name,
            config.method,
            robot.sensor_params.baseline_ohm,
            " (calibrated)" if robot.sensor_params.calibrated else "",
            knowledge.grid.n_candidates,
        )
    with open_session(settings, what=f"swarm-robot {args.id}") as session:
        return _run_robots(args, config, robots, wire, session, log)


def _run_robots(args, config, robots, wire, session, log) -> int:
    """The robots' nodes on the session: one node, or a ``RobotHost`` of several."""
    import threading

    from swarm.node import NodeTimeouts, RobotHost, RobotMachine, RobotNode

    spec = config.link_spec()
    timeouts = replace(NodeTimeouts(), start_s=args.start_timeout_s)
    walls = mission_walls(config)
    cv = threading.Condition() if len(robots) > 1 else None
    if cv is not None:  # the host hands every robot the same bytes: decoded once for all of them
        wire = SharedDecodes(wire)
    nodes = []
    for robot in robots:
        links = None if spec.lossless else ReceiverLinks(spec, robot.id, receiver_rng(config.seed, robot.id))
        if args.driver:
            from swarm.node.driver import DriverRobotMachine, DriverTimeouts

            driver_timeouts = DriverTimeouts()
            if args.pose_stale_s is not None:
                driver_timeouts = replace(driver_timeouts, pose_stale_s=args.pose_stale_s)
            machine: RobotMachine = DriverRobotMachine(
                robot,
                wire,
                config.control_period_s,
                config.max_time_s,
                timeouts,
                driver_timeouts,
                links=links,
                seed=config.seed,
                walls=walls,
            )
        else:
            machine = RobotMachine(robot, wire, timeouts, links, seed=config.seed, walls=walls)
        node_log = log if cv is None else log.getChild(str(robot.id))
        nodes.append(RobotNode(robot, wire, session, timeouts, links=links, log=node_log, machine=machine, cv=cv))
    if cv is None:
        return nodes[0].run()
    return RobotHost(nodes, cv).run()


# ------------------------------------------------------------------------------------ router
def build_router_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="swarm-router", description=router_main.__doc__)
    add_zenoh_arguments(parser, default_mode="router")
    parser.add_argument("--log-level", default="INFO", help="log level on stderr (DEBUG, INFO, WARNING, ERROR)")
    parser.add_argument("--log-name", default="router", help=argparse.SUPPRESS)
    return parser


def router_main(argv: list[str] | None = None) -> int:
    """swarm-router: a Zenoh router in Python for the client + router topology."""
    args = build_router_parser().parse_args(argv)
    log = setup_logging(args.log_name, args.log_level)
    try:
        settings = settings_from_args(args)
        settings.config()  # a bad Zenoh file fails here with exit code 2
    except GslError as exc:
        return bad_input("swarm-router", exc)
    exit_on_sigterm()
    return run_router(settings, log)


def main(argv: list[str] | None = None) -> int:
    """``python -m tools.swarm_cli ROLE ...`` for the launcher's children."""
    argv = sys.argv[1:] if argv is None else argv

    def record_main(rest):
        from tools.record_node import record_main as run

        return run(rest)

    roles = {"world": world_main, "robot": robot_main, "router": router_main, "record": record_main}
    if not argv or argv[0] not in roles:
        print(f"usage: python -m tools.swarm_cli {{{','.join(roles)}}} ...", file=sys.stderr)
        return 2
    return roles[argv[0]](argv[1:])


if __name__ == "__main__":
    sys.exit(main())
