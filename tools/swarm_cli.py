"""The swarm's entry points: ``swarm-world``, ``swarm-robot --id N``, ``swarm-router`` (one role per
process, each can run on its own host) and ``swarm-up`` (the one-host launcher).

Every role takes the same mission flags, so that each process derives the same trial from the
seed, and the standard Zenoh flags (``--mode --listen --connect --zenoh-config``).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from dataclasses import replace
from pathlib import Path

import numpy as np

from swarm.errors import ConfigError
from swarm.protocol import BELIEF_CODECS, DEFAULT_BELIEF_CODEC, Keys, Wire
from swarm.linkloss import ReceiverLinks, receiver_rng
from swarm.robot import METHODS
from swarm.sensor import load_sensor_params
from swarm.transport import (add_zenoh_arguments, exit_on_sigterm, free_tcp_ports, open_session, run_router,
                             settings_from_args, setup_logging)
from tools.batch import (SENSOR_SETTINGS, MissionConfig, build_knowledge, build_robot, build_world, compose_record,
                         mission_wire)
from world.ddpm import DDPMCheckpointError
from world.maps import MapError, builtin_map_names

TOPOLOGIES = ("peer", "router")


# ------------------------------------------------------------------------------- mission flags
def add_mission_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("mission (every process of a run must get the same values)")
    g.add_argument("--map", default=MissionConfig.map,
                   help=f"built-in map ({', '.join(builtin_map_names())}) or a .toml path")
    g.add_argument("--robots", type=int, default=3, help="team size M")
    g.add_argument("--method", choices=METHODS, default=MissionConfig.method)
    g.add_argument("--sensors", choices=SENSOR_SETTINGS, default=MissionConfig.sensors)
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--plume", default=MissionConfig.plume, help="the estimator's plume model: exact or ddpm")
    g.add_argument("--max-time-s", type=float, default=MissionConfig.max_time_s)
    g.add_argument("--codec", choices=BELIEF_CODECS, default=DEFAULT_BELIEF_CODEC, help="belief encoding on the wire")
    g.add_argument("--link-loss", type=float, default=0.0, help="loss probability of every directed link")
    g.add_argument("--links", default="", help="per-link loss, e.g. '0->2=0.5,*->1=0.2'")
    g.add_argument("--partition", default="", help="robots cut off for a while, e.g. '1@60-120' (simulated s)")
    g.add_argument("--burst", default="", help="Gilbert–Elliott bursts: 'p_enter,p_leave[,loss_bad]'")
    g.add_argument("--faults", default="", help="faulty robots for reliability runs, e.g. '1:stuck' or '0:poison'")
    g.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any mission key, e.g. robot.entropy_threshold_nats=0.5 (repeatable)")
    g.add_argument("--prefix", default="", help="run prefix of every key (<prefix>/gsl/...)")
    g.add_argument("--cache-dir", default=None, help="wind/plume cache (default $GSL_SWARM_CACHE or ~/.cache/gsl-swarm)")
    g.add_argument("--log-level", default="INFO")


def mission_from_args(args: argparse.Namespace) -> MissionConfig:
    from tools.bench import apply_overrides, parse_set

    config = MissionConfig(map=args.map, robots=args.robots, method=args.method, sensors=args.sensors,
                           seed=args.seed, plume=args.plume, max_time_s=args.max_time_s, belief_codec=args.codec,
                           link_loss=args.link_loss, link_links=args.links, link_partition=args.partition,
                           link_burst=args.burst, faults=args.faults)
    return apply_overrides(config, parse_set(args.set)) if args.set else config


def mission_argv(args: argparse.Namespace) -> list[str]:
    """The mission flags to hand to a child process."""
    argv = ["--map", args.map, "--robots", str(args.robots), "--method", args.method, "--sensors", args.sensors,
            "--seed", str(args.seed), "--plume", args.plume, "--max-time-s", repr(args.max_time_s), "--codec", args.codec,
            "--log-level", args.log_level, "--link-loss", repr(args.link_loss)]
    for flag, value in (("--links", args.links), ("--partition", args.partition), ("--burst", args.burst),
                        ("--faults", args.faults)):
        if value:
            argv += [flag, value]
    if args.prefix:
        argv += ["--prefix", args.prefix]
    if args.cache_dir:
        argv += ["--cache-dir", args.cache_dir]
    for item in args.set:
        argv += ["--set", item]
    return argv


def _bad_input(prog: str, exc: Exception) -> int:
    print(f"{prog}: {exc}", file=sys.stderr)
    return 2


# ------------------------------------------------------------------------------------- world
def world_main(argv: list[str] | None = None) -> int:
    """swarm-world: the simulator; serves sensor queries, takes commands, is the clock."""
    from world.world_node import (CheckpointError, WorldNode, WorldTimeouts, checkpoint_mission, max_steps_for,
                                  read_checkpoint)

    parser = argparse.ArgumentParser(prog="swarm-world", description=world_main.__doc__)
    add_mission_arguments(parser)
    add_zenoh_arguments(parser)
    parser.add_argument("--realtime", type=float, default=None, metavar="FACTOR",
                        help="step on the wall clock, FACTOR × real time (default: lockstep)")
    parser.add_argument("--result", default=None, help="write the result record (JSON) here")
    parser.add_argument("--trajectory", default=None, help="write every robot's pose per tick (npz) here")
    parser.add_argument("--start-timeout-s", type=float, default=WorldTimeouts.start_s)
    parser.add_argument("--checkpoint", default=None, metavar="FILE",
                        help="lockstep: write the world's state here at the start of every tick (atomically)")
    parser.add_argument("--resume", default=None, metavar="FILE",
                        help="lockstep: go on with the mission of this checkpoint (no hello phase); a missing, "
                             "corrupt or other mission's checkpoint exits 2")
    parser.add_argument("--log-name", default="world", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    log = setup_logging(args.log_name, args.log_level)
    t_start = time.perf_counter()
    resume = None
    try:
        if args.realtime is not None and not args.realtime > 0:
            raise ConfigError("--realtime", "FACTOR", f"must be > 0, got {args.realtime}")
        if args.realtime is not None and (args.checkpoint or args.resume):
            raise ConfigError("--checkpoint" if args.checkpoint else "--resume", "realtime",
                              "checkpoints are for lockstep runs; drop --realtime")
        config = mission_from_args(args)
        settings = settings_from_args(args)
        settings.config()          # a bad Zenoh file fails here with exit code 2
        spec, world = build_world(config, args.cache_dir)
        max_steps = max_steps_for(config.max_time_s, config.control_period_s)
        mission = checkpoint_mission(spec.name, spec.content_hash(), config.seed, config.robots,
                                     config.control_period_s, max_steps)
        if args.resume:
            resume = read_checkpoint(args.resume, mission, world)
    except (ConfigError, MapError, CheckpointError) as exc:
        return _bad_input("swarm-world", exc)
    exit_on_sigterm()
    log.info("map %s, %d robots, %s, %s sensors, seed %d; source hidden at (%.2f, %.2f) m", spec.name,
             config.robots, config.method, config.sensors, config.seed, *world.source_xy)
    wire = Wire(None, keys=Keys(args.prefix))     # the world never handles beliefs
    with open_session(settings, what="swarm-world") as session:
        node = WorldNode(world, wire, session, config.robots, config.control_period_s, max_steps, args.realtime,
                         replace(WorldTimeouts(), start_s=args.start_timeout_s), log,
                         checkpoint=args.checkpoint or None, mission=mission, resume=resume)
        outcome = node.run()
    missing = sorted(set(range(config.robots)) - set(outcome.reports))
    if missing:
        log.error("no report from robots %s: the record covers the others", missing)
    if not outcome.reports:
        log.error("no robot reported; no result record")
        return 1
    reports = list(outcome.reports.values())
    dropped = sum(r.messages_dropped for r in reports)
    record = compose_record(config, outcome.result.source_xy, reports, outcome.result.path_m, outcome.result.t_sim,
                            dropped, time.perf_counter() - t_start, runtime="swarm")
    record["loop_wall_s"] = round(outcome.wall_s, 3)
    record["robots_reported"] = sorted(outcome.reports)
    record["belief_latency_ms"] = {str(r.sender): list(r.latency_ms) for r in reports}   # p50, p99, max
    record["messages_late"] = sum(r.messages_late for r in reports)
    record["messages_malformed"] += outcome.malformed
    log.info("declared (%.2f, %.2f) m, true source (%.2f, %.2f) m: error %.2f m (%s) after %d iterations, "
             "t_sim %.1f s, %.1f s wall", *record["declared_xy_m"], *record["true_source_xy_m"], record["error_m"],
             "success" if record["success"] else "failure", record["iterations"], record["t_sim_s"], outcome.wall_s)
    if args.result:
        Path(args.result).write_text(json.dumps(record) + "\n")
    if args.trajectory:
        np.savez_compressed(args.trajectory, poses=outcome.result.trajectories)
    return 0


# ------------------------------------------------------------------------------------- robot
def robot_main(argv: list[str] | None = None) -> int:
    """swarm-robot: one robot (sensor, estimator, fusion, allocation, planner) as its own process."""
    from swarm.robot_node import NodeTimeouts, RobotNode

    parser = argparse.ArgumentParser(prog="swarm-robot", description=robot_main.__doc__)
    parser.add_argument("--id", type=int, required=True, help="this robot's id, 0 … robots−1")
    add_mission_arguments(parser)
    add_zenoh_arguments(parser)
    parser.add_argument("--start-timeout-s", type=float, default=NodeTimeouts.start_s)
    parser.add_argument("--log-name", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    log = setup_logging(f"robot{args.id}" if args.log_name is None else args.log_name, args.log_level)
    try:
        config = mission_from_args(args)
        if not 0 <= args.id < config.robots:
            raise ConfigError("--id", "id", f"must be in [0, {config.robots - 1}] for a team of {config.robots}")
        settings = settings_from_args(args)
        settings.config()          # a bad Zenoh file fails here with exit code 2
        knowledge = build_knowledge(config, args.cache_dir)
        robot = build_robot(config, args.id, knowledge)
    except (ConfigError, MapError, DDPMCheckpointError) as exc:
        return _bad_input("swarm-robot", exc)
    exit_on_sigterm()
    wire = mission_wire(config, knowledge.grid, Keys(args.prefix))
    log.info("robot %d of %d on %s: %s, sensor R0 = %.0f Ω%s, %d candidate cells", args.id, config.robots,
             knowledge.spec.name, config.method, robot.sensor_params.baseline_ohm,
             " (calibrated)" if robot.sensor_params.calibrated else "", knowledge.grid.n_candidates)
    with open_session(settings, what=f"swarm-robot {args.id}") as session:
        spec = config.link_spec()
        links = None if spec.lossless else ReceiverLinks(spec, args.id, receiver_rng(config.seed, args.id))
        node = RobotNode(robot, wire, session, replace(NodeTimeouts(), start_s=args.start_timeout_s), links=links,
                         log=log)
        node.seed = config.seed
        return node.run()


# ------------------------------------------------------------------------------------ router
def router_main(argv: list[str] | None = None) -> int:
    """swarm-router: a Zenoh router in Python for the client + router topology."""
    parser = argparse.ArgumentParser(prog="swarm-router", description=router_main.__doc__)
    add_zenoh_arguments(parser, default_mode="router")
    parser.add_argument("--log-level", default="INFO")
    parser.add_argument("--log-name", default="router", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    log = setup_logging(args.log_name, args.log_level)
    try:
        settings = settings_from_args(args)
        settings.config()          # a bad Zenoh file fails here with exit code 2
    except ConfigError as exc:
        return _bad_input("swarm-router", exc)
    exit_on_sigterm()
    return run_router(settings, log)


# ---------------------------------------------------------------------------------- launcher
class Child:
    """One process of the swarm, its output streamed with a prefix and its stderr tail kept."""

    def __init__(self, name: str, argv: list[str], env: dict, on_line, wake: threading.Event):
        self.name = name
        self.argv = argv
        self.tail: deque[str] = deque(maxlen=25)
        self.ready = threading.Event()
        self._on_line = on_line
        self._wake = wake
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1,
                                     env=env, preexec_fn=_die_with_parent)
        self._threads = [threading.Thread(target=self._pump, args=(self.proc.stdout, False), daemon=True),
                         threading.Thread(target=self._pump, args=(self.proc.stderr, True), daemon=True)]
        for t in self._threads:
            t.start()

    def _pump(self, stream, is_err: bool) -> None:
        for line in stream:
            line = line.rstrip("\n")
            if is_err:
                self.tail.append(line)
            if line.endswith(" ready") or " ready:" in line:
                self.ready.set()
            self._on_line(self, line)
        self._wake.set()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def poll(self) -> int | None:
        return self.proc.poll()

    def stop(self, grace_s: float = 5.0) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        for t in self._threads:
            t.join(timeout=2.0)


def _die_with_parent() -> None:
    """Children get SIGTERM when swarm-up dies, even by SIGKILL (Linux), so nothing is orphaned."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def up_main(argv: list[str] | None = None) -> int:
    """swarm-up: launch the world and N robots as separate OS processes on loopback, wait for them,
    stream their logs, print the declared source and the result record."""
    parser = argparse.ArgumentParser(prog="swarm-up", description=up_main.__doc__)
    add_mission_arguments(parser)
    parser.add_argument("--topology", choices=TOPOLOGIES, default="peer",
                        help="peer: every process listens and connects to the ones started before it; "
                             "router: a swarm-router and clients")
    parser.add_argument("--realtime", type=float, default=None, metavar="FACTOR",
                        help="the world steps on the wall clock (default: lockstep)")
    parser.add_argument("--json", action="store_true", help="print the result record as one JSON object")
    parser.add_argument("--out", default=None, help="folder for result.json and trajectory.npz (default: a temp dir)")
    parser.add_argument("--start-timeout-s", type=float, default=180.0)
    parser.add_argument("--quiet", action="store_true", help="do not stream the children's logs")
    parser.add_argument("--record", default=None, metavar="FILE.mcap",
                        help="also run swarm-record: every message on gsl/** and Foxglove views into this MCAP file")
    parser.add_argument("--live", action="store_true", help="with --record: serve a live Foxglove view on "
                                                            "ws://127.0.0.1:8765")
    parser.add_argument("--checkpoint", default=None, metavar="FILE",
                        help="lockstep: the world checkpoints its state here every tick (default: none, or "
                             "OUT/world.ckpt with --world-restarts; '' for none)")
    parser.add_argument("--world-restarts", type=int, default=0, metavar="N",
                        help="lockstep: restart a world that crashes or is killed from its checkpoint, up to N "
                             "times; the robots wait for it and the mission goes on unchanged (default 0: a dead "
                             "world ends the run)")
    args = parser.parse_args(argv)
    try:
        config = mission_from_args(args)
        if args.realtime is not None and not args.realtime > 0:
            raise ConfigError("--realtime", "FACTOR", f"must be > 0, got {args.realtime}")
        if args.world_restarts < 0:
            raise ConfigError("--world-restarts", "N", f"must be >= 0, got {args.world_restarts}")
        if args.world_restarts and (args.realtime or args.checkpoint == ""):
            raise ConfigError("--world-restarts", "N", "needs a lockstep run with a checkpoint "
                                                       "(no --realtime, no --checkpoint '')")
        # solve (or load) the wind and the plume table once here, so the N + 1 children only read the cache
        t_prep = time.perf_counter()
        load_sensor_params(config.sensor_file)        # a bad sensor file fails here, not in N robots
        build_knowledge(config, args.cache_dir)
        print(f"swarm-up: wind field and plume model of {config.map} ready in {time.perf_counter() - t_prep:.1f} s "
              "(cached on disk)", file=sys.stderr, flush=True)
    except (ConfigError, MapError, DDPMCheckpointError) as exc:
        return _bad_input("swarm-up", exc)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="swarm-up-"))
    out.mkdir(parents=True, exist_ok=True)
    result_path, traj_path = out / "result.json", out / "trajectory.npz"
    result_path.unlink(missing_ok=True)
    checkpoint = None     # checkpointing costs the world ~0.3 ms per tick and a writer thread: only when asked
    if not args.realtime and (args.checkpoint or args.world_restarts):
        checkpoint = Path(args.checkpoint).resolve() if args.checkpoint else (out / "world.ckpt").resolve()
        checkpoint.unlink(missing_ok=True)        # a stale one of an earlier run must not be resumed

    n = config.robots
    ports = free_tcp_ports(n + 2)
    ep = [f"tcp/127.0.0.1:{p}" for p in ports]
    py = [sys.executable, "-m", "tools.swarm_cli"]
    common = mission_argv(args)
    plan: list[tuple[str, list[str]]] = []
    if args.topology == "router":
        plan.append(("router", py + ["router", "--listen", ep[-1], "--log-name", ""]))
        world_net = ["--mode", "client", "--connect", ep[-1]]
        robot_net = [world_net] * n
        record_net = world_net
    else:
        # the recorder (if any) listens on the spare port and everybody connects to it as well
        extra = [ep[-1]] if args.record else []
        world_net = ["--mode", "peer", "--listen", ep[0]] + (["--connect", ",".join(extra)] if extra else [])
        robot_net = [["--mode", "peer", "--listen", ep[1 + i], "--connect", ",".join(ep[:1 + i] + extra)]
                     for i in range(n)]
        record_net = ["--mode", "peer", "--listen", ep[-1]]
    if args.record:
        record_argv = py + ["record", "--out", str(Path(args.record).resolve())] + common + record_net + ["--log-name", ""]
        if args.live:
            record_argv += ["--live"]
        plan.append(("recorder", record_argv))
    world_argv = py + ["world"] + common + world_net + ["--result", str(result_path), "--trajectory", str(traj_path),
                                                       "--start-timeout-s", str(args.start_timeout_s), "--log-name", ""]
    if args.realtime:
        world_argv += ["--realtime", repr(args.realtime)]
    if checkpoint is not None:
        world_argv += ["--checkpoint", str(checkpoint)]
    plan.append(("world", world_argv))
    for i in range(n):
        plan.append((f"robot {i}", py + ["robot", "--id", str(i)] + common + robot_net[i]
                     + ["--start-timeout-s", str(args.start_timeout_s), "--log-name", ""]))

    env = dict(os.environ)
    env.setdefault("NUMBA_NUM_THREADS", "1")   # N+1 processes share the cores; one thread each
    env["PYTHONUNBUFFERED"] = "1"
    lock = threading.Lock()
    wake = threading.Event()
    started = {"ready": False}

    def on_line(child: Child, line: str) -> None:
        if "mission starts" in line:
            started["ready"] = True
            wake.set()
        if not args.quiet:
            with lock:
                print(f"[{child.name:>8}] {line}", file=sys.stderr, flush=True)

    children: list[Child] = []
    stopping = {"signal": None}

    def on_signal(signum, frame):
        stopping["signal"] = signum
        wake.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    t0 = time.perf_counter()
    rc = 1
    try:
        print(f"swarm-up: {n} robots on {config.map}, {config.method}, {config.sensors}, seed {config.seed}, "
              f"{args.topology} topology on loopback, {'real time ×%g' % args.realtime if args.realtime else 'lockstep'}",
              file=sys.stderr, flush=True)
        for name, child_argv in plan:
            child = Child(name, child_argv, env, on_line, wake)
            children.append(child)
            if name in ("router", "recorder"):
                ready_by = time.monotonic() + args.start_timeout_s
                while not child.ready.wait(timeout=0.5):
                    if child.poll() is not None:
                        raise RuntimeError(f"{name} (pid {child.pid}) exited with code {child.poll()} before it was "
                                           f"ready; last lines: {list(child.tail)[-5:]}")
                    if time.monotonic() > ready_by:
                        raise RuntimeError(f"{name} (pid {child.pid}) did not get ready within "
                                           f"{args.start_timeout_s:.0f} s; last lines: {list(child.tail)[-5:]}")
        print("swarm-up: started " + ", ".join(f"{c.name} (pid {c.pid})" for c in children), file=sys.stderr, flush=True)
        listens = {name: argv[argv.index("--listen") + 1] for name, argv in plan if "--listen" in argv}
        print("swarm-up: endpoints " + ", ".join(f"{name}={ep_}" for name, ep_ in listens.items()),
              file=sys.stderr, flush=True)
        if checkpoint is not None:
            print(f"swarm-up: world checkpoint {checkpoint} (every tick); the world is restarted from it "
                  + (f"up to {args.world_restarts} times" if args.world_restarts else "never (--world-restarts 0)"),
                  file=sys.stderr, flush=True)
        restarts = 0
        world = next(c for c in children if c.name == "world")
        robots = [c for c in children if c.name.startswith("robot ")]
        reported: set[int] = set()
        announced = False
        deadline = time.monotonic() + args.start_timeout_s
        while True:
            wake.wait(timeout=0.5)
            wake.clear()
            if stopping["signal"] is not None:
                print(f"swarm-up: {signal.Signals(stopping['signal']).name}: stopping every process", file=sys.stderr)
                rc = 128 + stopping["signal"]
                break
            if started["ready"] and not announced:
                announced = True
                print(f"swarm-up: all {n} robots ready after {time.perf_counter() - t0:.1f} s; mission running",
                      file=sys.stderr, flush=True)
            if not started["ready"] and time.monotonic() > deadline:
                print(f"swarm-up: the mission did not start within {args.start_timeout_s:.0f} s", file=sys.stderr)
                rc = 1
                break
            for c in children:
                code = c.poll()
                if code not in (None, 0) and c.pid not in reported and c is not world:
                    reported.add(c.pid)
                    _report_death(c, code)
            code = world.poll()
            if code is not None:
                if code != 0:
                    reported.add(world.pid)
                    _report_death(world, code)
                    if (code != 2 and restarts < args.world_restarts and started["ready"]
                            and checkpoint is not None and checkpoint.is_file()):
                        restarts += 1
                        world = _restart_world(world_argv, checkpoint, plan, args.topology, env, on_line, wake)
                        children.append(world)
                        print(f"swarm-up: restarting the world from {checkpoint} (restart {restarts} of "
                              f"{args.world_restarts}): world (pid {world.pid})", file=sys.stderr, flush=True)
                        continue
                    rc = code if code == 2 else 1
                    break
                for c in robots:          # robots leave once the world has acknowledged their report
                    try:
                        c.proc.wait(timeout=15.0)
                    except subprocess.TimeoutExpired:
                        print(f"swarm-up: {c.name} did not exit after the mission; stopping it", file=sys.stderr)
                rc = _print_result(result_path, traj_path, args.json, time.perf_counter() - t0)
                break
            if any(c.name == "router" and c.poll() is not None for c in children):
                rc = 1
                break
    except RuntimeError as exc:
        print(f"swarm-up: {exc}", file=sys.stderr)
        rc = 1
    finally:
        for c in reversed(children):
            c.stop()
        for s, h in old.items():
            signal.signal(s, h)
    return rc


def _restart_world(world_argv: list[str], checkpoint: Path, plan: list, topology: str, env: dict, on_line,
                   wake: threading.Event) -> Child:
    """A new world that resumes from ``checkpoint``. Peer topology: it listens on a fresh port
    (the dead world's may still be held by the kernel) and connects to every robot (and the
    recorder) itself, so nobody has to find it; router topology: it connects to the router."""
    argv = list(world_argv)
    if topology == "peer":
        i = argv.index("--listen")
        argv[i + 1] = f"tcp/127.0.0.1:{free_tcp_ports(1)[0]}"
        others = [a[a.index("--listen") + 1] for name, a in plan if name != "world" and "--listen" in a]
        if others:
            argv += ["--connect", ",".join(others)]
    return Child("world", argv + ["--resume", str(checkpoint)], env, on_line, wake)


def _report_death(child: Child, code: int) -> None:
    how = f"signal {signal.Signals(-code).name}" if code < 0 else f"exit code {code}"
    print(f"swarm-up: {child.name} (pid {child.pid}) died with {how}; last lines of its stderr:", file=sys.stderr)
    for line in child.tail:
        print(f"    {line}", file=sys.stderr)
    sys.stderr.flush()


def _print_result(result_path: Path, traj_path: Path, as_json: bool, wall_s: float) -> int:
    if not result_path.is_file():
        print(f"swarm-up: the world exited without writing {result_path}", file=sys.stderr)
        return 1
    record = json.loads(result_path.read_text())
    record["launcher_wall_s"] = round(wall_s, 3)
    x, y = record["declared_xy_m"]
    tx, ty = record["true_source_xy_m"]
    verdict = "within" if record["success"] else "NOT within"
    print(f"swarm-up: source {'declared' if record['declared'] else 'estimated'} at ({x:.2f}, {y:.2f}) m; "
          f"true source ({tx:.2f}, {ty:.2f}) m; error {record['error_m']:.2f} m ({verdict} 0.5 m); "
          f"{record['iterations']} iterations, {record['t_sim_s']:.0f} s simulated, {wall_s:.1f} s wall",
          file=sys.stderr, flush=True)
    if as_json:
        print(json.dumps(record), flush=True)
    else:
        for key in ("map", "seed", "method", "sensors", "robots", "true_source_xy_m", "declared_xy_m", "error_m",
                    "success", "declared", "iterations", "team_path_m", "t_sim_s", "wall_s", "loop_wall_s",
                    "final_entropy", "bytes_sent", "messages_dropped", "messages_malformed"):
            print(f"{key:18s} {record.get(key)}", flush=True)
        print(f"{'trajectory':18s} {traj_path}", flush=True)
    try:
        from tools.figures import swarm_figure
        from world.maps import resolve_map

        figure = swarm_figure(resolve_map(record["map"]), np.load(traj_path)["poses"], record,
                              result_path.parent / "mission.png")
        print(f"swarm-up: figure of the trajectories in {figure}", file=sys.stderr, flush=True)
    except (OSError, KeyError, ValueError) as exc:
        print(f"swarm-up: no figure ({exc})", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m tools.swarm_cli ROLE ...`` for the launcher's children."""
    argv = sys.argv[1:] if argv is None else argv
    def record_main(rest):
        from tools.record_node import record_main as run

        return run(rest)

    roles = {"world": world_main, "robot": robot_main, "router": router_main, "up": up_main, "record": record_main}
    if not argv or argv[0] not in roles:
        print(f"usage: python -m tools.swarm_cli {{{','.join(roles)}}} ...", file=sys.stderr)
        return 2
    return roles[argv[0]](argv[1:])


if __name__ == "__main__":
    sys.exit(main())
