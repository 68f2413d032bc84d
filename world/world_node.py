"""The world as its own process on Zenoh: serves sensor queries, takes motion commands, and is
the clock (DESIGN §5).

Lockstep: tick k → k+1 only once every live robot has sent its command for tick k (the live
set comes from the robots' liveliness tokens), so a run is deterministic. Real time
(``realtime_factor``): the world steps on the wall clock and applies each robot's latest
command. All Zenoh callbacks only queue events; the main loop owns the World.

Checkpoints (lockstep, ``checkpoint=FILE``): at the start of every tick, before its readings
are taken and its clock goes out, the world copies everything it needs to go on from there
(``World.snapshot()``, the tick, the ``expect`` map of its clock, the live set, the trajectory,
counters) and a background thread writes it to FILE atomically (a temporary file, then
``os.replace``). A write finishes before the next one starts, so the file is at most one tick
behind the last clock published: a world started with ``resume=read_checkpoint(FILE, …)``
re-publishes the clock of its tick, robots that had already handled it (or the tick after)
re-send their command (docs/protocol.md §5), and the mission goes on bit for bit.
"""

from __future__ import annotations

import io
import json
import logging
import math
import os
import queue
import threading
import time
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import zenoh

from swarm.protocol import (WORLD_SENDER, ClockMessage, CommandMessage, ProtocolError, ReportMessage, SenseReply,
                            SenseRequest, Wire, WorldResult)
from world.simulation import World

# lockstep: the gas of the next step is advanced once every live robot has queried its sensor in
# this tick, or this long after the clock went out (a robot that does not query must not stall it)
PREPARE_AFTER_S = 0.05

CHECKPOINT_VERSION = 1


@dataclass(frozen=True)
class WorldTimeouts:
    start_s: float = 180.0        # every robot to say hello
    command_s: float = 60.0       # lockstep: a live robot silent this long is left behind
    report_s: float = 15.0        # final reports after the mission ends
    republish_s: float = 0.5      # the clock is re-sent this often while the world waits
    resume_s: float = 10.0        # resuming: the checkpoint's live robots to show their tokens


@dataclass
class WorldOutcome:
    result: WorldResult
    reports: dict[int, ReportMessage]
    wall_s: float                 # first tick to the end of the mission
    ticks: int
    malformed: int
    left_behind: list[int] = field(default_factory=list)


class WorldNode:
    """Runs ``world`` for a team of ``robots`` robots over an open Zenoh session."""

    def __init__(self, world: World, wire: Wire, session: zenoh.Session, robots: int, control_period_s: float,
                 max_steps: int, realtime_factor: float | None = None, timeouts: WorldTimeouts = WorldTimeouts(),
                 log: logging.Logger | None = None, checkpoint: str | Path | None = None,
                 mission: dict | None = None, resume: dict | None = None):
        if realtime_factor is not None and not realtime_factor > 0:
            raise ValueError(f"realtime factor must be > 0, got {realtime_factor}")
        if realtime_factor is not None and (checkpoint is not None or resume is not None):
            raise ValueError("checkpoints are for lockstep runs only")
        self.world = world
        self.wire = wire
        self.keys = wire.keys
        self.session = session
        self.team = tuple(range(robots))
        self.period_s = control_period_s
        self.max_steps = max_steps
        self.realtime = realtime_factor
        self.timeouts = timeouts
        self.log = log or logging.getLogger("gsl.world")
        self._events: queue.Queue = queue.Queue()
        self._seq = 0
        self.tick = -1
        self.live: set[int] = set()
        self.hello: set[int] = set()
        self.cmds: dict[int, CommandMessage] = {}
        self.latest: dict[int, CommandMessage] = {}
        self.reports: dict[int, ReportMessage] = {}
        self.malformed = 0
        self.queries = 0
        self._over = False
        self._sensed: set[int] = set()      # robots that have their sensor reading for this tick
        self._readings: dict[int, SenseReply] = {}   # lockstep: this tick's readings, by robot
        self.checkpoint = None if checkpoint is None else Path(checkpoint)
        self.mission = dict(mission or {})      # what a checkpoint must match to be resumed
        self.resume = resume                    # the node state of read_checkpoint(), world restored
        self.checkpoint_s: list[float] = []     # main-thread wall time of each checkpoint
        self.checkpoint_write_s: list[float] = []   # background write of each checkpoint
        self.checkpoint_wait_s: list[float] = []    # main thread waiting for the previous write
        self._writer: threading.Thread | None = None
        self._to_write: queue.Queue = queue.Queue()
        self._writer_error: OSError | None = None
        self._writer_failed = False
        self._wall_before = 0.0                 # loop wall time of the run(s) before a resume
        self._t0 = time.perf_counter()
        self._resuming = False
        self._in_tick = False       # lockstep: this tick's readings are taken, its commands awaited
        self._republish = False     # re-send the clock now (a joiner's reading was added)

    # ------------------------------------------------------------------- callbacks: queue only
    def _on_cmd(self, sample) -> None:
        self._events.put(("cmd", str(sample.key_expr), sample.payload.to_bytes()))

    def _on_report(self, sample) -> None:
        self._events.put(("report", str(sample.key_expr), sample.payload.to_bytes()))

    def _on_query(self, query) -> None:
        self._events.put(("query", query))

    def _on_alive(self, sample) -> None:
        rid = self.keys.robot_id(str(sample.key_expr))
        if rid is not None:
            self._events.put(("alive", rid, sample.kind == zenoh.SampleKind.PUT))

    # ------------------------------------------------------------------------------ events
    def _handle(self, event) -> None:
        kind = event[0]
        if kind == "alive":
            _, rid, present = event
            if present:
                self.live.add(rid)
                self.log.info("robot %d is alive", rid)
                self._read_for_joiner(rid)
            elif rid in self.live:
                self.live.discard(rid)
                if self._over:
                    self.log.info("robot %d left", rid)
                else:
                    self.log.warning("robot %d is gone (liveliness token withdrawn); lockstep goes on without it", rid)
        elif kind == "query":
            self._answer(event[1])
        elif kind == "cmd":
            msg = self._decode(event[1], event[2])
            if msg is None:
                return
            if msg.sender not in self.team:
                self.malformed += 1
                self.log.warning("command from robot %d, not in the team %s: dropped", msg.sender, self.team)
            elif msg.tick == -1:
                if msg.sender not in self.hello:
                    self.hello.add(msg.sender)
                    self.log.info("robot %d is ready (%d of %d)", msg.sender, len(self.hello), len(self.team))
            elif msg.tick == self.tick or (self.realtime and msg.tick <= self.tick):
                self.cmds[msg.sender] = msg
                prev = self.latest.get(msg.sender)
                if prev is None or msg.tick >= prev.tick:
                    self.latest[msg.sender] = msg
        elif kind == "report":
            msg = self._decode(event[1], event[2])
            if msg is not None and msg.sender in self.team and msg.sender not in self.reports:
                self.reports[msg.sender] = msg

    def _read_for_joiner(self, rid: int) -> None:
        """A robot that appears during a lockstep tick (restarted, or its link back) was not in
        the tick's readings: take its reading now and re-send the clock with it at once, so it
        needs no sensor query round trip (docs/protocol.md §5)."""
        if not self._in_tick or rid not in self.team or rid in self._readings:
            return
        self._readings[rid] = self._reply(rid, self.world.sense(rid), seq=0)
        self._sensed.add(rid)
        self._republish = True
        self.log.info("robot %d appeared during tick %d: its reading goes out with the clock", rid, self.tick)

    def _decode(self, key: str, payload: bytes):
        try:
            return self.wire.decode(key, payload)
        except ProtocolError as exc:
            self.malformed += 1
            self.log.warning("dropped malformed message: %s", exc)
            return None

    def _answer(self, query) -> None:
        key = str(query.key_expr)
        try:
            rid = self.keys.robot_id(key)
            payload = query.payload.to_bytes() if query.payload is not None else b""
            request = self.wire.decode(key, payload)
            if not isinstance(request, SenseRequest) or rid not in self.team:
                raise ProtocolError(key, rid, "not a sensor request of a robot of this team")
        except ProtocolError as exc:
            self.malformed += 1
            self.log.warning("refused a sensor query: %s", exc)
            query.reply_err(str(exc).encode())
            query.drop()
            return
        if self._resuming:
            query.reply_err(b"the world is resuming from a checkpoint; ask again")
            query.drop()
            return
        self.queries += 1
        reply = self._readings.get(rid)
        if reply is None:
            reply = self._reply(rid, self.world.sense(rid))
            if not self.realtime:
                self._readings[rid] = reply     # a second query in this tick gets the same samples
        elif reply.seq == 0:
            reply = replace(reply, seq=self._next_seq())     # it went out in the clock; this reply is a message
        self._sensed.add(rid)
        query.reply(query.key_expr, self.wire.encode(reply))
        query.drop()

    def _pump(self, timeout: float) -> bool:
        """Handle every queued event, waiting up to ``timeout`` for the first; False if none came."""
        try:
            event = self._events.get(timeout=max(timeout, 0.0))
        except queue.Empty:
            return False
        self._handle(event)
        while True:
            try:
                self._handle(self._events.get_nowait())
            except queue.Empty:
                return True

    # -------------------------------------------------------------------------------- run
    def run(self) -> WorldOutcome:
        s, k = self.session, self.keys
        entities = [s.declare_subscriber(k.cmd("*"), self._on_cmd), s.declare_subscriber(k.report("*"), self._on_report),
                    s.declare_queryable(k.sense("*"), self._on_query),
                    s.liveliness().declare_subscriber(k.alive("*"), self._on_alive, history=True)]
        self._clock_pub = s.declare_publisher(k.clock, congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        self._result_pub = s.declare_publisher(k.world_result, congestion_control=zenoh.CongestionControl.BLOCK)
        try:
            if self.resume is None:
                self._wait_for_team()
                trajectory, start = [self.world.poses], (0, {}, set(), False)
            else:
                trajectory, start = self._wait_to_resume()
            t0 = time.perf_counter()
            self._t0 = t0
            if self.realtime:
                left_behind = self._run_realtime(trajectory)
            else:
                left_behind = self._run_lockstep(trajectory, *start)
            wall = time.perf_counter() - t0 + self._wall_before
            self._finish_checkpoint()
            if self.checkpoint_write_s:
                ms, wms = np.array(self.checkpoint_s) * 1e3, np.array(self.checkpoint_write_s) * 1e3
                waits = np.array(self.checkpoint_wait_s) * 1e3
                self.log.info("checkpoint %s written %d times: copy in the main thread median %.3f ms (max %.2f), "
                              "waiting for the previous write median %.3f ms (max %.2f), background write median "
                              "%.2f ms (max %.2f), %d bytes", self.checkpoint, ms.size, np.median(ms), ms.max(),
                              np.median(waits), waits.max(), np.median(wms), wms.max(), self.checkpoint.stat().st_size)
            result = WorldResult(WORLD_SENDER, self._next_seq(), self.world.t_s, self.tick, self.world.source_xy,
                                 self.world.path_length_m, self.world.collisions, np.array(trajectory))
            self._collect_reports(result)
            return WorldOutcome(result, dict(self.reports), wall, self.tick, self.malformed, left_behind)
        finally:
            self._stop_writer()
            for e in entities:
                e.undeclare()

    def _wait_for_team(self) -> None:
        self.log.info("waiting for %d robots to say hello (up to %.0f s)", len(self.team), self.timeouts.start_s)
        deadline = time.monotonic() + self.timeouts.start_s
        while not set(self.team) <= self.hello:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"robots {sorted(set(self.team) - self.hello)} did not say hello within "
                                   f"{self.timeouts.start_s:.0f} s")
            self._pump(min(left, 1.0))
        self.log.info("all %d robots ready; mission starts (%s)", len(self.team),
                      f"real time ×{self.realtime:g}" if self.realtime else "lockstep")

    def _wait_to_resume(self) -> tuple[list, tuple]:
        """Resuming from a checkpoint: no hello phase (the robots are mid-mission); wait until the
        robots that were live at the checkpoint show their tokens again (the clock's live set
        must be the same for the run to be the same), then go on at the checkpoint's tick."""
        r = self.resume
        want = set(r["live"])
        self.hello = set(self.team)
        self._resuming = True           # no sensor query before the tick's readings are taken
        self.log.info("resuming the mission at tick %d (t_sim %.1f s) from checkpoint %s; waiting up to %.0f s for "
                      "robots %s", r["tick"], self.world.t_s, r["path"], self.timeouts.resume_s, sorted(want))
        deadline = time.monotonic() + self.timeouts.resume_s
        while not want <= self.live:
            left = deadline - time.monotonic()
            if left <= 0:
                self.log.warning("robots %s did not come back within %.0f s; resuming without them",
                                 sorted(want - self.live), self.timeouts.resume_s)
                break
            self._pump(min(left, 0.5))
        self._resuming = False
        self._seq = max(self._seq, r["seq"])
        self.malformed += r["malformed"]
        self.queries += r["queries"]
        self._wall_before = r["loop_wall_s"]
        self.log.info("mission resumes at tick %d with robots %s (lockstep)", r["tick"], sorted(self.live))
        return [p for p in r["trajectory"]], (r["tick"], r["expect"], set(r["left_behind"]), r["over"])

    def _write_checkpoint(self, expect: dict, left_behind: set, trajectory: list, over: bool = False) -> None:
        """The state at the start of this tick: copied here (the main thread, ~0.3 ms), written
        by a background thread atomically (tmp + os.replace). The previous write is finished
        first, so when the clock of tick k goes out the file holds tick k or k−1 — never older —
        and robots keep their commands of both (docs/protocol.md §5)."""
        if self.checkpoint is None:
            return
        t = time.perf_counter()
        self._finish_checkpoint()
        self.checkpoint_wait_s.append(time.perf_counter() - t)
        t = time.perf_counter()
        snap = self.world.snapshot()
        meta = {"version": CHECKPOINT_VERSION, "mission": self.mission, "tick": self.tick, "over": over,
                "expect": {str(r): list(v) for r, v in expect.items()}, "live": sorted(self.live & set(self.team)),
                "left_behind": sorted(left_behind), "seq": self._seq, "malformed": self.malformed,
                "queries": self.queries, "loop_wall_s": time.perf_counter() - self._t0 + self._wall_before,
                "world": snap["meta"]}
        arrays = {f"world/{k}": v for k, v in snap["arrays"].items()}
        arrays["trajectory"] = np.array(trajectory)
        arrays["meta"] = np.frombuffer(json.dumps(meta, default=_plain).encode(), dtype=np.uint8)
        if self._writer is None:
            self._writer = threading.Thread(target=self._checkpoint_writer, name="checkpoint", daemon=True)
            self._writer.start()
        self._to_write.put(arrays)      # the writer picks it up once this thread waits for events
        self.checkpoint_s.append(time.perf_counter() - t)

    def _checkpoint_writer(self) -> None:
        """The background writer: one checkpoint at a time, each atomically (tmp + os.replace)."""
        tmp = self.checkpoint.with_name(self.checkpoint.name + ".tmp")
        while (arrays := self._to_write.get()) is not None:
            t = time.perf_counter()
            try:
                with open(tmp, "wb") as f:
                    np.savez(f, **arrays)
                os.replace(tmp, self.checkpoint)
                self.checkpoint_write_s.append(time.perf_counter() - t)
            except OSError as exc:
                self._writer_error = exc
            finally:
                self._to_write.task_done()
        self._to_write.task_done()

    def _stop_writer(self) -> None:
        if self._writer is not None:
            self._to_write.put(None)
            self._writer.join()
            self._writer = None

    def _finish_checkpoint(self) -> None:
        """Wait for the checkpoint being written (if any); report a failed write once."""
        if self._writer is not None:
            self._to_write.join()
        if self._writer_error is not None:
            if not self._writer_failed:
                self.log.error("cannot write checkpoint %s: %s; the mission goes on (a restart would resume "
                               "from an older one)", self.checkpoint, self._writer_error)
            self._writer_failed, self._writer_error = True, None

    def _publish_clock(self, expect: dict, done: bool = False) -> None:
        mode = "realtime" if self.realtime else "lockstep"
        readings = {} if done else self._readings
        self._clock_pub.put(self.wire.encode(ClockMessage(WORLD_SENDER, self._next_seq(), self.world.t_s,
                                                          max(self.tick, 0), mode, expect, done,
                                                          tuple(sorted(self.live & set(self.team))), readings)))

    def _take_readings(self) -> None:
        """Lockstep: read every live robot's sensor for this tick now, to push with the clock (it
        saves each robot a query round trip); a query for this tick gets the same reading."""
        self._readings = {}
        for rid in sorted(self.live & set(self.team)):
            # a reading inside the clock takes the clock's number; only a query reply gets its own
            self._readings[rid] = self._reply(rid, self.world.sense(rid), seq=0)
        self._sensed = set(self._readings)

    def _reply(self, rid: int, s, seq: int | None = None) -> SenseReply:
        return SenseReply(WORLD_SENDER, self._next_seq() if seq is None else seq, s.t_s, self.tick, rid, s.pose,
                          s.sample_t_s, s.positions_m, s.concentration_ppm)

    def _all_declared(self, cmds: dict[int, CommandMessage]) -> bool:
        live = [r for r in self.team if r in self.live]
        return bool(live) and all(r in cmds and cmds[r].status == "declared" for r in live)

    def _run_lockstep(self, trajectory: list, start: int = 0, expect: dict | None = None,
                      left_behind: set[int] | None = None, over: bool = False) -> list[int]:
        expect = {} if expect is None else expect
        left_behind = set() if left_behind is None else left_behind
        if over:                                # the checkpoint was written after the last tick
            self.tick = start
            return sorted(left_behind)
        for tick in range(start, self.max_steps):
            self.tick = tick
            self.cmds = {}
            self._write_checkpoint(expect, left_behind, trajectory)
            self._take_readings()
            self._in_tick = True
            self._publish_clock(expect)
            last_pub = last_progress = time.monotonic()
            self._prepared = False
            while True:
                waiting = [r for r in self.team if r in self.live and r not in self.cmds and r not in left_behind]
                if not waiting:
                    break
                now = time.monotonic()
                if now - last_progress > self.timeouts.command_s:
                    self.log.error("tick %d: robots %s sent no command for %.0f s; going on without them",
                                   tick, waiting, self.timeouts.command_s)
                    left_behind.update(waiting)
                    break
                n_before = len(self.cmds)
                if not self._prepared and self._events.empty() and (
                        self._sensed >= {r for r in self.team if r in self.live} or now - last_pub > PREPARE_AFTER_S):
                    # every robot has its reading and thinks about tick k: advance the gas of the
                    # coming step meanwhile (before that, a query would wait for the gas)
                    self.world.prepare_step(self.period_s)
                    self._prepared = True
                    continue
                if self._pump(min(self.timeouts.republish_s, last_pub + self.timeouts.republish_s - now)):
                    if len(self.cmds) > n_before:
                        last_progress = time.monotonic()
                if self._republish or time.monotonic() - last_pub >= self.timeouts.republish_s:
                    self._publish_clock(expect)     # a robot that missed the clock gets it again
                    last_pub, self._republish = time.monotonic(), False
            self._in_tick = False
            if self._all_declared(self.cmds):
                self._write_checkpoint(expect, left_behind, trajectory, over=True)
                break
            self._step(self.cmds, trajectory)
            expect = {r: c.sent for r, c in self.cmds.items()}
            if tick % 500 == 0 and tick:
                self.log.info("tick %d, t_sim %.0f s", tick, self.world.t_s)
        return sorted(left_behind)

    def _run_realtime(self, trajectory: list) -> list[int]:
        period_wall = self.period_s / self.realtime
        t0 = time.monotonic()
        for tick in range(self.max_steps):
            self.tick = tick
            self._publish_clock({})
            deadline = t0 + (tick + 1) * period_wall
            while (left := deadline - time.monotonic()) > 0:
                self._pump(left)
            if self._all_declared(self.latest):
                break
            self._step(self.latest, trajectory)
        return []

    def _step(self, cmds: dict[int, CommandMessage], trajectory: list) -> None:
        commands = np.zeros((len(self.team), 2))
        for r, c in cmds.items():
            if r in self.live:
                commands[r] = c.command
        self.world.step(commands, self.period_s)
        trajectory.append(self.world.poses)

    def _collect_reports(self, result: WorldResult) -> None:
        """Announce the end, gather the live robots' reports, then acknowledge with the result."""
        deadline = time.monotonic() + self.timeouts.report_s
        while True:
            self._publish_clock({}, done=True)
            missing = [r for r in self.team if r in self.live and r not in self.reports]
            if not missing:
                break
            if time.monotonic() > deadline:
                self.log.warning("no final report from robots %s within %.0f s", missing, self.timeouts.report_s)
                break
            self._pump(self.timeouts.republish_s)
        self._over = True
        payload = self.wire.encode(result)
        deadline = time.monotonic() + self.timeouts.report_s
        while True:
            self._result_pub.put(payload)
            if not self.live or time.monotonic() > deadline:
                break
            self._pump(self.timeouts.republish_s)   # robots leave once they have seen the result
        self.log.info("mission over after %d ticks, t_sim %.1f s; %d sensor queries answered, %d malformed "
                      "messages dropped", self.tick, self.world.t_s, self.queries, self.malformed)

    def _next_seq(self) -> int:
        self._seq += 1
        return self._seq


def _plain(v):
    """json.dumps default: numpy scalars as Python numbers."""
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"{type(v).__name__} is not JSON serialisable")


class CheckpointError(ValueError):
    """A checkpoint that cannot be resumed: missing, corrupt, or of another mission."""

    def __init__(self, path: str | Path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"checkpoint {self.path}: {problem}")


def read_checkpoint(path: str | Path, mission: dict, world: World) -> dict:
    """Read the checkpoint ``path`` of ``mission``, restore ``world`` (built for the same
    mission) from it and return the node state to hand to ``WorldNode(resume=…)``. Raises
    CheckpointError (naming the file and what is wrong) and leaves ``world`` untouched if the
    file is missing, corrupt, or of another mission (map, seed, team size, period, steps)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(path, "no such file")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(arrays.pop("meta").tobytes().decode())
        trajectory = arrays.pop("trajectory")
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, UnicodeDecodeError, io.UnsupportedOperation) as exc:
        raise CheckpointError(path, f"not a readable checkpoint ({type(exc).__name__}: {exc})") from None
    if not isinstance(meta, dict) or meta.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(path, f"version {meta.get('version') if isinstance(meta, dict) else None!r}, "
                                    f"this world reads version {CHECKPOINT_VERSION}")
    theirs = meta.get("mission", {})
    for key, value in mission.items():
        if theirs.get(key) != value:
            raise CheckpointError(path, f"{key}: the checkpoint is of {key} {theirs.get(key)!r}, "
                                        f"this mission has {value!r}")
    try:
        snapshot = {"meta": meta["world"], "arrays": {k[len("world/"):]: v for k, v in arrays.items()
                                                      if k.startswith("world/")}}
        state = {"path": str(path), "tick": int(meta["tick"]), "over": bool(meta["over"]),
                 "expect": {int(r): tuple(int(s) for s in v) for r, v in meta["expect"].items()},
                 "live": [int(r) for r in meta["live"]], "left_behind": [int(r) for r in meta["left_behind"]],
                 "seq": int(meta["seq"]), "malformed": int(meta["malformed"]), "queries": int(meta["queries"]),
                 "loop_wall_s": float(meta["loop_wall_s"]),
                 "trajectory": [np.array(p, dtype=float) for p in trajectory]}
        if trajectory.ndim != 3 or trajectory.shape[1:] != (world.n_robots, 3) or len(trajectory) != state["tick"] + 1:
            raise ValueError(f"trajectory of shape {trajectory.shape} for tick {state['tick']}")
        world.restore(snapshot)
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise CheckpointError(path, f"incomplete or inconsistent ({type(exc).__name__}: {exc})") from None
    return state


def checkpoint_mission(map_name: str, map_hash: str, seed: int, robots: int, control_period_s: float,
                       max_steps: int) -> dict:
    """What a checkpoint must match to be resumed by a world."""
    return {"map": map_name, "map_hash": map_hash, "seed": seed, "robots": robots,
            "control_period_s": control_period_s, "max_steps": max_steps}


def max_steps_for(max_time_s: float, control_period_s: float) -> int:
    return math.ceil(max_time_s / control_period_s)
