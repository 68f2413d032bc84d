"""``swarm-up``: launch the world and N robots (and a router, a recorder) as separate OS processes
on loopback, stream their logs, restart a world that dies from its checkpoint, and print the
declared source and the result record."""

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
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from swarm.errors import ConfigError, GslError
from swarm.sensor import load_sensor_params
from swarm.transport import ZenohSettings, free_tcp_ports, subscription
from swarm.wire import Keys, ProtocolError, Wire
from tools.cli import ArgumentParser, show_progress_logs
from tools.mission import (
    MissionConfig,
    add_role_arguments,
    mission_from_args,
    mission_knowledge,
    truth_wind,
    write_mission,
)
from tools.mission.record import SUMMARY_KEYS, record_notices, summary_lines
from tools.swarm_cli import bad_input, child_argv

TOPOLOGIES = ("peer", "router")
DRIVERS = ("world", "sim")  # who owns the bodies: the world (lockstep or --realtime), or simulated drivers


class Child:
    """One process of the swarm, its output streamed with a prefix and its stderr tail kept."""

    def __init__(self, name: str, argv: list[str], env: dict, on_line, wake: threading.Event):
        self.name = name
        self.argv = argv
        self.tail: deque[str] = deque(maxlen=25)
        self.ready = threading.Event()
        self._on_line = on_line
        self._wake = wake
        self.proc = subprocess.Popen(
            argv,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            bufsize=1,
            env=env,
            preexec_fn=_die_with_parent,
        )
        self._threads = [
            threading.Thread(target=self._pump, args=(self.proc.stdout, False), daemon=True),
            threading.Thread(target=self._pump, args=(self.proc.stderr, True), daemon=True),
        ]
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
    args = build_up_parser().parse_args(argv)
    show_progress_logs(quiet=args.quiet)
    try:
        config = _absolute_map(mission_from_args(args))
        _check_up_arguments(args, config.robots)
        # solve (or load) the wind and the plume table once here, so the N + 1 children only read the cache
        t_prep = time.perf_counter()
        load_sensor_params(config.sensor_file)  # a bad sensor file fails here, not in N robots
        mission_knowledge(config, args.cache_dir)
        truth_wind(config, args.cache_dir)  # the truth's own wind, where it is solved otherwise
        print(
            f"swarm-up: wind field and plume model of {config.map} ready in {time.perf_counter() - t_prep:.1f} s "
            "(cached on disk)",
            file=sys.stderr,
            flush=True,
        )
    except GslError as exc:
        return bad_input("swarm-up", exc)
    if args.drivers == "sim":  # the drivers run their clocks at the world's factor between two clocks
        config = replace(config, driver=replace(config.driver, realtime_factor=args.realtime))
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="swarm-up-"))
    out.mkdir(parents=True, exist_ok=True)
    return Launch(args, config, _plan(args, config, out)).run()


def build_up_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="swarm-up", description=up_main.__doc__)
    add_role_arguments(parser)
    parser.add_argument(
        "--topology",
        choices=TOPOLOGIES,
        default="peer",
        help="peer: every process listens and connects to the ones started before it; "
        "router: a swarm-router and clients",
    )
    parser.add_argument(
        "--realtime",
        type=float,
        default=None,
        metavar="FACTOR",
        help="the world steps on the wall clock (default: lockstep)",
    )
    parser.add_argument(
        "--drivers",
        choices=DRIVERS,
        default="world",
        help="world: the world moves the bodies and serves their samples (default); sim: one swarm-driver "
        "process per body (odometry drift, latency, jitter, dropped readings), the world serves only the gas, "
        "robots step on their drivers' clocks without lockstep (real time, ×1 unless --realtime)",
    )
    parser.add_argument(
        "--ros2",
        default="",
        metavar="IDS",
        help="with --drivers sim: these robots (comma-separated ids) are fake ROS 2 robots that speak only CDR "
        "(swarm-fake-ros2-robot), reached through swarm-driver-ros2 (default: none)",
    )
    parser.add_argument(
        "--ros2-profile",
        default="dds_bridge",
        metavar="NAME|FILE",
        help="the ROS 2 driver profile of --ros2 robots: a shipped name (configs/ros2: dds_bridge, turtlebot4) "
        "or a .toml file",
    )
    _add_output_arguments(parser)
    parser.add_argument(
        "--start-timeout-s", type=float, default=180.0, help="how long to wait for every process to start (s)"
    )
    parser.add_argument(
        "--quiet", action="store_true", help="do not stream the children's logs nor the first run's progress lines"
    )
    parser.add_argument(
        "--record",
        default=None,
        metavar="FILE.mcap",
        help="also run swarm-record: every message on gsl/** and Foxglove views into this MCAP file",
    )
    parser.add_argument(
        "--live", action="store_true", help="with --record: serve a live Foxglove view on ws://127.0.0.1:8765"
    )
    parser.add_argument(
        "--checkpoint",
        default=None,
        metavar="FILE",
        help="lockstep: the world checkpoints its state here every tick (default: none, or "
        "OUT/world.ckpt with --world-restarts; '' for none)",
    )
    parser.add_argument(
        "--world-restarts",
        type=int,
        default=0,
        metavar="N",
        help="lockstep: restart a world that crashes or is killed from its checkpoint, up to N "
        "times; the robots wait for it and the mission goes on unchanged (default 0: a dead "
        "world ends the run)",
    )
    return parser


def _add_output_arguments(parser: ArgumentParser) -> None:
    """The processes' grouping and what the run writes."""
    parser.add_argument(
        "--robots-per-process",
        type=int,
        default=1,
        metavar="K",
        help="run K robots in each robot process, on one Zenoh session and one loop (default 1: a process "
        "per robot); fewer processes wake on each tick of a large team (docs/benchmarks-big-teams.md)",
    )
    parser.add_argument("--json", action="store_true", help="print the result record as one JSON object")
    parser.add_argument(
        "--out",
        default=None,
        help="folder for mission.json, result.json, trajectory.npz and mission.png (default: a temp dir)",
    )
    parser.add_argument("--no-figure", action="store_true", help="do not draw mission.png (the trajectories)")


def _absolute_map(config: MissionConfig) -> MissionConfig:
    """A map given by path becomes an absolute path (the rule of ``resolve_map``: a ``.toml`` suffix
    or an existing file), so every child, the mission file and the record name the same file
    whatever their working directory; a built-in name is kept."""
    for key in ("map", "model_map"):
        name = getattr(config, key)
        candidate = Path(name)
        if name and (candidate.suffix == ".toml" or candidate.exists()):
            config = replace(config, **{key: str(candidate.resolve())})
    return config


def _check_up_arguments(args: argparse.Namespace, robots: int) -> None:
    if args.realtime is not None and not args.realtime > 0:
        raise ConfigError("--realtime", "FACTOR", f"must be > 0, got {args.realtime}")
    if args.drivers == "sim" and (args.checkpoint or args.world_restarts):
        raise ConfigError(
            "--drivers", "sim", "simulated drivers run in real time: no --checkpoint, no --world-restarts"
        )
    if args.drivers == "sim" and args.realtime is None:
        args.realtime = 1.0  # drivers run on the wall clock
    args.ros2_ids = _ros2_ids(args, robots)
    if args.robots_per_process < 1:
        raise ConfigError("--robots-per-process", "K", f"must be >= 1, got {args.robots_per_process}")
    if args.robots_per_process > 1 and args.drivers == "sim":
        raise ConfigError("--robots-per-process", "K", "robots on drivers run one per process (--drivers sim)")
    if args.world_restarts < 0:
        raise ConfigError("--world-restarts", "N", f"must be >= 0, got {args.world_restarts}")
    if args.world_restarts and (args.realtime or args.checkpoint == ""):
        raise ConfigError(
            "--world-restarts", "N", "needs a lockstep run with a checkpoint (no --realtime, no --checkpoint '')"
        )


def _ros2_ids(args: argparse.Namespace, robots: int) -> tuple[int, ...]:
    """The robots of ``--ros2`` (ConfigError naming the flag on a bad list)."""
    if not args.ros2:
        return ()
    if args.drivers != "sim":
        raise ConfigError("--ros2", "IDS", "fake ROS 2 robots are simulated drivers: give --drivers sim")
    try:
        ids = tuple(sorted({int(t) for t in args.ros2.split(",")}))
    except ValueError:
        raise ConfigError("--ros2", "IDS", f"expected robot ids separated by commas, got {args.ros2!r}") from None
    if any(not 0 <= i < robots for i in ids):
        raise ConfigError("--ros2", "IDS", f"robot ids must be in [0, {robots - 1}], got {list(ids)}")
    return ids


def ros2_profile_path(name: str) -> Path:
    """A ROS 2 driver profile: a shipped name (configs/ros2/<name>.toml) or a file."""
    import configs

    path = Path(name)
    if path.suffix == ".toml" or path.exists():
        return path.resolve()
    shipped = configs.builtin_dir("ros2") / f"{name}.toml"
    if not shipped.is_file():
        names = sorted(p.stem for p in configs.builtin_dir("ros2").glob("*.toml"))
        raise ConfigError("--ros2-profile", "NAME", f"no shipped ROS 2 profile {name!r} (shipped: {', '.join(names)})")
    return shipped


@dataclass
class Plan:
    """The processes of one run in start order (name, argv), and what the launcher reads back."""

    processes: list[tuple[str, list[str]]]
    world_argv: list[str]
    result_path: Path
    traj_path: Path
    checkpoint: Path | None


def _plan(args: argparse.Namespace, config: MissionConfig, out: Path) -> Plan:
    """Who starts with which flags: every child reads the mission from ``out/mission.json``."""
    result_path, traj_path = out / "result.json", out / "trajectory.npz"
    result_path.unlink(missing_ok=True)
    checkpoint = None  # a checkpoint costs the world a copy per tick and a writer thread: only when asked
    if not args.realtime and (args.checkpoint or args.world_restarts):
        checkpoint = Path(args.checkpoint).resolve() if args.checkpoint else (out / "world.ckpt").resolve()
        checkpoint.unlink(missing_ok=True)  # a stale one of an earlier run must not be resumed
    n = config.robots
    drivers = args.drivers == "sim"
    ep = [f"tcp/127.0.0.1:{p}" for p in free_tcp_ports(n + 2 + (n if drivers else 0))]
    py = [sys.executable, "-m", "tools.swarm_cli"]
    common = child_argv(write_mission(config, (out / "mission.json").resolve()), args)
    processes: list[tuple[str, list[str]]] = []
    if args.topology == "router":
        processes.append(("router", py + ["router", "--listen", ep[-1], "--log-name", ""]))
        world_net = ["--mode", "client", "--connect", ep[-1]]
        robot_net = dict.fromkeys(range(n), world_net)
        record_net = world_net
    else:
        # the recorder (if any) listens on the spare port and everybody connects to it as well
        extra = [ep[-1]] if args.record else []
        world_net = ["--mode", "peer", "--listen", ep[0]] + (["--connect", ",".join(extra)] if extra else [])
        # robot i listens on ep[1 + i] when it is the first robot of its process (robots-per-process)
        firsts = range(0, n, args.robots_per_process)
        robot_net = {
            i: [
                "--mode",
                "peer",
                "--listen",
                ep[1 + i],
                "--connect",
                ",".join([ep[0]] + [ep[1 + j] for j in firsts if j < i] + extra),
            ]
            for i in firsts
        }
        record_net = ["--mode", "peer", "--listen", ep[-1]]
    if args.record:
        record_argv = (
            py + ["record", "--out", str(Path(args.record).resolve())] + common + record_net + ["--log-name", ""]
        )
        processes.append(("recorder", record_argv + (["--live"] if args.live else [])))
    world_argv = (
        py
        + ["world"]
        + common
        + world_net
        + [
            "--result",
            str(result_path),
            "--trajectory",
            str(traj_path),
            "--start-timeout-s",
            str(args.start_timeout_s),
            "--log-name",
            "",
        ]
    )
    if args.realtime:
        world_argv += ["--realtime", repr(args.realtime)]
    if drivers:
        world_argv += ["--drivers"]
    if checkpoint is not None:
        world_argv += ["--checkpoint", str(checkpoint)]
    processes.append(("world", world_argv))
    processes += _robot_processes(args, n, py, common, robot_net, drivers)
    if drivers:
        processes += _driver_processes(args, n, common, ep, world_net if args.topology == "router" else None)
    return Plan(processes, world_argv, result_path, traj_path, checkpoint)


def _robot_processes(
    args: argparse.Namespace, n: int, py: list[str], common: list[str], robot_net: dict[int, list[str]], drivers: bool
) -> list[tuple[str, list[str]]]:
    """The robot processes: one per robot, or one per ``--robots-per-process`` robots ("robot 0-15")."""
    out = []
    k = args.robots_per_process
    for first in range(0, n, k):
        last = min(first + k, n) - 1
        ids = str(first) if first == last else f"{first}-{last}"
        tail = ["--start-timeout-s", str(args.start_timeout_s), "--log-name", ""] + (["--driver"] if drivers else [])
        out.append((f"robot {ids}", py + ["robot", "--id", ids] + common + robot_net[first] + tail))
    return out


def _driver_processes(
    args: argparse.Namespace, n: int, common: list[str], ep: list[str], router_net: list[str] | None
) -> list[tuple[str, list[str]]]:
    """The bodies of ``--drivers sim``: a ``swarm-driver --sim`` per robot, or, for the robots of
    ``--ros2``, a fake ROS 2 robot (CDR only) and the ``swarm-driver-ros2`` bridge that is its
    driver. Peer topology: each body listens on its own port (``ep[n + 2 + i]``) and connects to
    the world, its robot and the bodies before it; a bridge connects to its robot, its fake robot
    and the world. Router topology: every one is a client of the router."""
    driver_ep = ep[n + 2 :]
    out: list[tuple[str, list[str]]] = []
    for i in range(n):
        near = [ep[0], ep[1 + i], *driver_ep[:i]]
        net = router_net or ["--mode", "peer", "--listen", driver_ep[i], "--connect", ",".join(near)]
        if i in args.ros2_ids:
            profile = ["--profile", str(ros2_profile_path(args.ros2_profile))]
            role = [sys.executable, "-m", "tools.ros2_node"]
            bridge_net = router_net or ["--mode", "peer", "--connect", ",".join([driver_ep[i], ep[1 + i], ep[0]])]
            out.append((f"ros2 robot {i}", role + ["fake", "--id", str(i), *profile] + common + net))
            out.append((f"bridge {i}", role + ["bridge", "--id", str(i), *profile] + common + bridge_net))  # a daemon
        else:
            out.append(
                (f"driver {i}", [sys.executable, "-m", "tools.driver_node", "--sim", "--id", str(i)] + common + net)
            )
    return out


class Launch:
    """One run's processes, started in order and watched until the world ends the mission (or
    dies for good); every child is stopped by its PID on the way out."""

    def __init__(self, args: argparse.Namespace, config: MissionConfig, plan: Plan):
        self.args, self.config, self.plan = args, config, plan
        self.env = dict(os.environ)
        self.env.setdefault("NUMBA_NUM_THREADS", "1")  # N+1 processes share the cores; one thread each
        self.env["PYTHONUNBUFFERED"] = "1"
        self.lock = threading.Lock()
        self.wake = threading.Event()
        self.ready = False
        self.signal: int | None = None
        self.children: list[Child] = []
        self.t0 = time.perf_counter()

    def on_line(self, child: Child, line: str) -> None:
        if not self.args.quiet:
            with self.lock:
                print(f"[{child.name:>8}] {line}", file=sys.stderr, flush=True)

    @property
    def _keys(self) -> Keys:
        return Keys(getattr(self.args, "prefix", "") or "")

    def _next_to_world(self) -> ZenohSettings:
        """A client session of the launcher's own on the world's endpoint (peer topology) or the
        router (router topology), to hear the world's clock."""
        argv = self.plan.world_argv
        flag = "--listen" if "--listen" in argv else "--connect"
        return ZenohSettings(mode="client", connect=(argv[argv.index(flag) + 1].split(",")[0],))

    def _on_clock(self, payload: bytes) -> None:
        """On Zenoh's thread: a clock of the world (its first is published once every robot has said
        hello) is the readiness message — the mission runs (docs/protocol.md §5)."""
        try:
            Wire(None, keys=self._keys).decode(self._keys.clock, payload)
        except ProtocolError:
            return
        if not self.ready:
            self.ready = True
            self.wake.set()

    def on_signal(self, signum, frame) -> None:
        self.signal = signum
        self.wake.set()

    def run(self) -> int:
        old = {s: signal.signal(s, self.on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        self.t0 = time.perf_counter()
        try:
            self._start()
            with subscription(
                self._next_to_world(), self._keys.clock, self._on_clock, self.args.start_timeout_s, "swarm-up"
            ):
                return self._watch()
        except (RuntimeError, ConnectionError) as exc:
            print(f"swarm-up: {exc}", file=sys.stderr)
            return 1
        finally:
            for c in reversed(self.children):
                c.stop()
            for s, h in old.items():
                signal.signal(s, h)

    def _start(self) -> None:
        args, config = self.args, self.config
        mode = f"real time ×{args.realtime:g}" if args.realtime else "lockstep"
        if args.drivers == "sim":
            mode += ", simulated drivers own the bodies"
        print(
            f"swarm-up: {config.robots} robots on {config.map}, {config.method}, {config.sensors}, seed "
            f"{config.seed}, {args.topology} topology on loopback, {mode}",
            file=sys.stderr,
            flush=True,
        )
        for name, child_argv_ in self.plan.processes:
            child = Child(name, child_argv_, self.env, self.on_line, self.wake)
            self.children.append(child)
            if name in ("router", "recorder"):
                self._wait_ready(child)
        print(
            "swarm-up: started " + ", ".join(f"{c.name} (pid {c.pid})" for c in self.children),
            file=sys.stderr,
            flush=True,
        )
        listens = {name: argv[argv.index("--listen") + 1] for name, argv in self.plan.processes if "--listen" in argv}
        print(
            "swarm-up: endpoints " + ", ".join(f"{name}={ep_}" for name, ep_ in listens.items()),
            file=sys.stderr,
            flush=True,
        )
        if self.plan.checkpoint is not None:
            print(
                f"swarm-up: world checkpoint {self.plan.checkpoint} (every tick); the world is restarted from it "
                + (f"up to {args.world_restarts} times" if args.world_restarts else "never (--world-restarts 0)"),
                file=sys.stderr,
                flush=True,
            )

    def _wait_ready(self, child: Child) -> None:
        ready_by = time.monotonic() + self.args.start_timeout_s
        while not child.ready.wait(timeout=0.5):
            if child.poll() is not None:
                raise RuntimeError(
                    f"{child.name} (pid {child.pid}) exited with code {child.poll()} before it was "
                    f"ready; last lines: {list(child.tail)[-5:]}"
                )
            if time.monotonic() > ready_by:
                raise RuntimeError(
                    f"{child.name} (pid {child.pid}) did not get ready within "
                    f"{self.args.start_timeout_s:.0f} s; last lines: {list(child.tail)[-5:]}"
                )

    def _watch(self) -> int:
        """Until the world exits: report dead children, restart the world if allowed; the exit code."""
        self.restarts = 0
        self.world = next(c for c in self.children if c.name == "world")
        self.reported: set[int] = set()
        announced = False
        deadline = time.monotonic() + self.args.start_timeout_s
        while True:
            self.wake.wait(timeout=0.5)
            self.wake.clear()
            if self.signal is not None:
                print(f"swarm-up: {signal.Signals(self.signal).name}: stopping every process", file=sys.stderr)
                return 128 + self.signal
            if self.ready and not announced:
                announced = True
                print(
                    f"swarm-up: all {self.config.robots} robots ready after {time.perf_counter() - self.t0:.1f} s; "
                    "mission running",
                    file=sys.stderr,
                    flush=True,
                )
            if not self.ready and time.monotonic() > deadline:
                print(f"swarm-up: the mission did not start within {self.args.start_timeout_s:.0f} s", file=sys.stderr)
                return 1
            for c in self.children:
                code = c.poll()
                if code not in (None, 0) and c.pid not in self.reported and c is not self.world:
                    self.reported.add(c.pid)
                    _report_death(c, code)
            code = self.world.poll()
            if code is not None:
                rc = self._world_exited(code)
                if rc is not None:
                    return rc
            elif any(c.name == "router" and c.poll() is not None for c in self.children):
                return 1

    def _world_exited(self, code: int) -> int | None:
        """The exit code of the run once the world exited with ``code``; None if it was restarted."""
        plan = self.plan
        if code != 0:
            self.reported.add(self.world.pid)
            _report_death(self.world, code)
            if (
                code != 2
                and self.restarts < self.args.world_restarts
                and self.ready
                and plan.checkpoint is not None
                and plan.checkpoint.is_file()
            ):
                self.restarts += 1
                self.world = _restart_world(
                    plan.world_argv,
                    plan.checkpoint,
                    plan.processes,
                    self.args.topology,
                    self.env,
                    self.on_line,
                    self.wake,
                )
                self.children.append(self.world)
                print(
                    f"swarm-up: restarting the world from {plan.checkpoint} (restart {self.restarts} of "
                    f"{self.args.world_restarts}): world (pid {self.world.pid})",
                    file=sys.stderr,
                    flush=True,
                )
                return None
            return code if code == 2 else 1
        for c in self.children:  # robots (and drivers) leave once the world has acknowledged the end
            if c.name.startswith(("robot ", "driver ")):
                try:
                    c.proc.wait(timeout=15.0)
                except subprocess.TimeoutExpired:
                    print(f"swarm-up: {c.name} did not exit after the mission; stopping it", file=sys.stderr)
        wall_s = time.perf_counter() - self.t0
        return _print_result(plan.result_path, plan.traj_path, self.args.json, wall_s, not self.args.no_figure)


def _restart_world(
    world_argv: list[str], checkpoint: Path, plan: list, topology: str, env: dict, on_line, wake: threading.Event
) -> Child:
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


def _print_result(result_path: Path, traj_path: Path, as_json: bool, wall_s: float, figure: bool = True) -> int:
    if not result_path.is_file():
        print(f"swarm-up: the world exited without writing {result_path}", file=sys.stderr)
        return 1
    record = json.loads(result_path.read_text())
    record["launcher_wall_s"] = round(wall_s, 3)
    x, y = record["declared_xy_m"]
    tx, ty = record["true_source_xy_m"]
    verdict = "within" if record["success"] else "NOT within"
    print(
        f"swarm-up: source {'declared' if record['declared'] else 'estimated'} at ({x:.2f}, {y:.2f}) m; "
        f"true source ({tx:.2f}, {ty:.2f}) m; error {record['error_m']:.2f} m ({verdict} 0.5 m); "
        f"{record['iterations']} iterations, {record['t_sim_s']:.0f} s simulated, {wall_s:.1f} s wall",
        file=sys.stderr,
        flush=True,
    )
    if as_json:
        print(json.dumps(record), flush=True)
    else:
        wall = SUMMARY_KEYS.index("wall_s") + 1
        keys = (*SUMMARY_KEYS[:wall], "loop_wall_s", *SUMMARY_KEYS[wall:], "messages_malformed")
        print("\n".join(summary_lines(record, keys)), flush=True)
        print(f"{'trajectory':18s} {traj_path}", flush=True)
    for line in record_notices(record):
        print(f"swarm-up: {line}", file=sys.stderr, flush=True)
    if not figure:
        return 0
    try:
        from tools.figures import swarm_figure
        from world.maps import resolve_map

        figure = swarm_figure(
            resolve_map(record["map"]), np.load(traj_path)["poses"], record, result_path.parent / "mission.png"
        )
        print(f"swarm-up: figure of the trajectories in {figure}", file=sys.stderr, flush=True)
    except (OSError, KeyError, ValueError) as exc:
        print(f"swarm-up: no figure ({exc})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(up_main())
