"""The world as its own process on Zenoh: serves sensor queries, takes motion commands, and is
the clock (DESIGN §5).

Lockstep: tick k → k+1 only once every live robot has sent its command for tick k (the live
set comes from the robots' liveliness tokens), so a run is deterministic. Real time
(``realtime_factor``): the world steps on the wall clock and applies each robot's latest
command. All Zenoh callbacks only queue events; the main loop owns the World.
"""

from __future__ import annotations

import logging
import math
import queue
import time
from dataclasses import dataclass, field

import numpy as np
import zenoh

from swarm.protocol import (WORLD_SENDER, ClockMessage, CommandMessage, ProtocolError, ReportMessage, SenseReply,
                            SenseRequest, Wire, WorldResult)
from world.simulation import World

# lockstep: the gas of the next step is advanced once every live robot has queried its sensor in
# this tick, or this long after the clock went out (a robot that does not query must not stall it)
PREPARE_AFTER_S = 0.05


@dataclass(frozen=True)
class WorldTimeouts:
    start_s: float = 180.0        # every robot to say hello
    command_s: float = 60.0       # lockstep: a live robot silent this long is left behind
    report_s: float = 15.0        # final reports after the mission ends
    republish_s: float = 0.5      # the clock is re-sent this often while the world waits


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
                 log: logging.Logger | None = None):
        if realtime_factor is not None and not realtime_factor > 0:
            raise ValueError(f"realtime factor must be > 0, got {realtime_factor}")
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
        self.queries += 1
        reply = self._readings.get(rid)
        if reply is None:
            reply = self._reply(rid, self.world.sense(rid))
            if not self.realtime:
                self._readings[rid] = reply     # a second query in this tick gets the same samples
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
            self._wait_for_team()
            t0 = time.perf_counter()
            trajectory = [self.world.poses]
            left_behind = (self._run_realtime if self.realtime else self._run_lockstep)(trajectory)
            wall = time.perf_counter() - t0
            result = WorldResult(WORLD_SENDER, self._next_seq(), self.world.t_s, self.tick, self.world.source_xy,
                                 self.world.path_length_m, self.world.collisions, np.array(trajectory))
            self._collect_reports(result)
            return WorldOutcome(result, dict(self.reports), wall, self.tick, self.malformed, left_behind)
        finally:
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
            self._readings[rid] = self._reply(rid, self.world.sense(rid))
        self._sensed = set(self._readings)

    def _reply(self, rid: int, s) -> SenseReply:
        return SenseReply(WORLD_SENDER, self._next_seq(), s.t_s, self.tick, rid, s.pose, s.sample_t_s,
                          s.positions_m, s.concentration_ppm)

    def _all_declared(self, cmds: dict[int, CommandMessage]) -> bool:
        live = [r for r in self.team if r in self.live]
        return bool(live) and all(r in cmds and cmds[r].status == "declared" for r in live)

    def _run_lockstep(self, trajectory: list) -> list[int]:
        expect: dict[int, tuple[int, ...]] = {}
        left_behind: set[int] = set()
        for tick in range(self.max_steps):
            self.tick = tick
            self.cmds = {}
            self._take_readings()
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
                if time.monotonic() - last_pub >= self.timeouts.republish_s:
                    self._publish_clock(expect)     # a robot that missed the clock gets it again
                    last_pub = time.monotonic()
            if self._all_declared(self.cmds):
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


def max_steps_for(max_time_s: float, control_period_s: float) -> int:
    return math.ceil(max_time_s / control_period_s)
