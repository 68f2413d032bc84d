"""A robot as its own process on Zenoh: the core ``Robot.step`` driven by the world's clock.

Each tick: wait for the clock, (lockstep) wait until the peers' messages of the previous tick
are in, query the world for the pose and samples, step the core, publish what it sends, then
command the world. Callbacks only append raw bytes to a bounded queue; decoding, link loss and
fusion happen in the main loop, so a slow step never stalls the session's receive path.

Lockstep delivery reproduces the batch runtime exactly: the world's clock for tick k lists the
sequence numbers each robot published during tick k−1, a robot waits for those and delivers
precisely the messages up to them, in (sender, seq) order — what the batch runtime's inboxes
hold. Messages that arrive early (a fast peer already in tick k) wait for the next tick.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from dataclasses import dataclass, replace

import numpy as np
import zenoh

from swarm.protocol import (BeliefMessage, ClockMessage, CommandMessage, MeasurementsMessage, ProtocolError,
                            SenseReply, SenseRequest, StateMessage, Wire)
from swarm.linkloss import ReceiverLinks, receiver_rng
from swarm.robot import DECLARED, Observation, Robot

_KIND = {BeliefMessage: "belief", MeasurementsMessage: "meas", StateMessage: "state"}


@dataclass(frozen=True)
class NodeTimeouts:
    """Bounded waits (wall seconds): nothing a robot does waits forever."""

    start_s: float = 120.0       # peers and world to appear
    world_s: float = 30.0        # silence from the world before the robot gives up
    silent_warn_s: float = 2.0   # silence from the world before the robot says so
    barrier_s: float = 10.0      # lockstep: a peer's expected message still missing
    sense_s: float = 5.0         # one sensor query
    report_s: float = 10.0       # the world to acknowledge the final report


class WorldLost(RuntimeError):
    """The world stopped answering."""


class TickPassed(Exception):
    """Lockstep: the world went on to a later tick without this robot's command (it was not in
    the live set when that tick started, e.g. it joined just then); handle the later clock."""

    def __init__(self, tick: int, now: int):
        super().__init__(f"tick {tick} passed; the world is at tick {now}")
        self.tick, self.now = tick, now


class RobotNode:
    """Runs one ``Robot`` over an open Zenoh session until the world ends the mission."""

    QUEUE_LIMIT = 4096

    def __init__(self, robot: Robot, wire: Wire, session: zenoh.Session,
                 timeouts: NodeTimeouts = NodeTimeouts(), links: ReceiverLinks | None = None,
                 log: logging.Logger | None = None):
        self.robot = robot
        self.id = robot.id
        self.team = robot.team
        self.wire = wire
        self.keys = wire.keys
        self.session = session
        self.lockstep = True            # follows the clock's mode
        self.timeouts = timeouts
        self.links = links                  # this robot's receive-side link model; None = lossless
        self._linkloss_raw: bytes | None = None
        self.log = log or logging.getLogger(f"gsl.robot.{self.id}")
        self.seed = 0                       # trial seed, for a link model that arrives from the tool
        self._cv = threading.Condition()
        self._raw: collections.deque[tuple[str, bytes]] = collections.deque()
        self._clock_raw: bytes | None = None
        self._result_seen = False
        self._alive: set[int] = set()
        self._pending: dict[int, list] = collections.defaultdict(list)
        self._seen: dict[int, set[int]] = collections.defaultdict(set)
        self._deliver_upto: dict[int, int] = {}
        self._seq = 0
        self.tick = -1
        self.t_sim = 0.0
        self.bytes_sent = 0
        self.messages_dropped = 0       # dropped by the link model on this robot's receive path
        self.messages_late = 0          # expected in lockstep but not there when the barrier timed out
        self.messages_malformed = 0     # failed to decode (garbage, wrong version, wrong shape, ...)
        self.queue_overflows = 0
        self.received = 0
        self.latencies_ns: list[int] = []
        # lockstep: the encoded commands of the last two ticks handled, to re-send when the clock
        # of one of them comes again (a restarted world lost them; docs/protocol.md §5)
        self._sent_cmds: dict[int, bytes] = {}
        self._resent_at: dict[int, float] = {}
        self.commands_resent = 0
        self._world_back = False        # the world was silent, and is back: say so if it repeats a tick

    # ------------------------------------------------------------------ callbacks (O(1))
    def _on_peer(self, sample) -> None:
        key = str(sample.key_expr)
        if self.keys.robot_id(key) == self.id:
            return
        with self._cv:
            if len(self._raw) >= self.QUEUE_LIMIT:
                self.queue_overflows += 1
                return
            self._raw.append((key, sample.payload.to_bytes(), time.time_ns()))
            self._cv.notify_all()

    def _on_clock(self, sample) -> None:
        with self._cv:
            self._clock_raw = sample.payload.to_bytes()
            self._cv.notify_all()

    def _on_linkloss(self, sample) -> None:
        with self._cv:
            self._linkloss_raw = sample.payload.to_bytes()

    def _on_result(self, sample) -> None:
        with self._cv:
            self._result_seen = True
            self._cv.notify_all()

    def _on_alive(self, sample) -> None:
        rid = self.keys.robot_id(str(sample.key_expr))
        if rid is None or rid == self.id:
            return
        with self._cv:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(rid)
            else:
                self._alive.discard(rid)
                if not self._result_seen:
                    self.log.warning("robot %d left (liveliness token gone)", rid)
            self._cv.notify_all()

    # ----------------------------------------------------------------------- main loop
    def run(self) -> int:
        """Fly the mission; returns the process exit code (0: the world ended the mission)."""
        s, k = self.session, self.keys
        subs = [s.declare_subscriber(k.belief("*"), self._on_peer), s.declare_subscriber(k.state("*"), self._on_peer),
                s.declare_subscriber(k.meas("*"), self._on_peer), s.declare_subscriber(k.clock, self._on_clock),
                s.declare_subscriber(k.world_result, self._on_result),
                s.declare_subscriber(k.linkloss, self._on_linkloss),
                s.liveliness().declare_subscriber(k.alive("*"), self._on_alive, history=True)]
        block = zenoh.CongestionControl.BLOCK
        self._pubs = {kind: s.declare_publisher(getattr(k, kind)(self.id), congestion_control=block, express=True)
                      for kind in ("belief", "meas", "state", "cmd", "report")}
        token = s.liveliness().declare_token(k.alive(self.id))
        for reply in s.get(k.linkloss, timeout=1.0):      # a link-loss tool that started first
            if reply.ok is not None:
                with self._cv:
                    self._linkloss_raw = reply.ok.payload.to_bytes()
        try:
            self._wait_for_peers()
            self.log.info("ready: subscribed, %d peers alive; saying hello to the world", len(self.team) - 1)
            self._hello()
            while True:
                clock = self._next_clock()
                if clock.done:
                    self.log.info("world ended the mission at t_sim %.1f s (tick %d)", clock.t_sim, clock.tick)
                    break
                self._tick(clock)
            self._final_report()
            return 0
        except WorldLost as exc:
            self.log.error("%s", exc)
            return 3
        finally:
            token.undeclare()
            for sub in subs:
                sub.undeclare()

    def _wait_for_peers(self) -> None:
        peers = set(self.team) - {self.id}
        deadline = time.monotonic() + self.timeouts.start_s
        with self._cv:
            # a robot that (re)starts during a mission finds the clock already running: it joins
            # the live team without waiting for peers that may be gone
            while not peers <= self._alive and self._clock_raw is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    missing = sorted(peers - self._alive)
                    raise WorldLost(f"peers {missing} did not appear within {self.timeouts.start_s:.0f} s")
                self._cv.wait(timeout=left)

    def _hello(self) -> None:
        """Send the hello command until the world's first clock arrives."""
        deadline = time.monotonic() + self.timeouts.start_s
        while True:
            self._publish_cmd(CommandMessage(self.id, self._next_seq(), 0.0, -1, np.zeros(2), "searching", ()))
            with self._cv:
                if self._cv.wait_for(lambda: self._clock_raw is not None, timeout=0.5):
                    return
            if time.monotonic() > deadline:
                raise WorldLost(f"no clock from the world within {self.timeouts.start_s:.0f} s")

    def _next_clock(self) -> ClockMessage:
        """The next clock message with a tick after the last one handled (or done). The world
        re-sends its clock while it waits, so silence means it is paused or gone: warn after
        ``silent_warn_s``, give up after ``world_s`` without any clock."""
        last_heard = time.monotonic()
        warned = False
        while True:
            with self._cv:
                raw = self._clock_raw
                self._clock_raw = None
                if raw is None:
                    silent = time.monotonic() - last_heard
                    if silent >= self.timeouts.world_s:
                        raise WorldLost(f"no clock from the world for {self.timeouts.world_s:.0f} s (tick {self.tick})")
                    if silent >= self.timeouts.silent_warn_s and not warned:
                        warned = True
                        self.log.warning("no clock from the world for %.0f s after tick %d; waiting up to %.0f s",
                                         silent, self.tick, self.timeouts.world_s)
                    next_event = self.timeouts.silent_warn_s if not warned else self.timeouts.world_s
                    self._cv.wait(timeout=max(0.01, min(next_event - silent, 1.0)))
                    continue
            last_heard = time.monotonic()
            try:
                clock = self.wire.decode(self.keys.clock, raw)
            except ProtocolError as exc:
                self.messages_malformed += 1
                self.log.warning("dropped a malformed clock: %s", exc)
                continue
            if warned:
                self.log.info("the world is back (tick %d)", clock.tick)
                warned = False
                self._world_back = True
            if clock.done or clock.tick > self.tick:
                self._world_back = False
                return clock
            self._resend_cmd(clock.tick)

    RESEND_MIN_S = 0.2      # at most this often per tick (the world repeats its clock every 0.5 s)

    def _resend_cmd(self, tick: int) -> None:
        """A clock for a tick already handled: the world is waiting for that tick's command —
        it restarted from a checkpoint and lost it, or the command was lost — so publish the
        same bytes again (the world keeps one command per robot and tick). Never steps again."""
        payload = self._sent_cmds.get(tick)
        now = time.monotonic()
        if payload is None or now - self._resent_at.get(tick, -1e9) < self.RESEND_MIN_S:
            return
        self._resent_at = {tick: now}
        self._pubs["cmd"].put(payload)
        self.commands_resent += 1
        if self._world_back:
            self._world_back = False
            self.log.info("the world is back at tick %d, which this robot has handled%s: command of tick %d "
                          "re-sent", tick, "" if tick == self.tick else f" (it is at tick {self.tick})", tick)
        else:
            self.log.debug("the world repeats the clock of tick %d: command re-sent", tick)

    def _drain(self) -> None:
        """Decode everything the callbacks stored; keep it pending until its tick."""
        with self._cv:
            raw = list(self._raw)
            self._raw.clear()
        for key, payload, recv_ns in raw:
            try:
                msg = self.wire.decode(key, payload)
            except ProtocolError as exc:
                self.messages_malformed += 1
                self.log.warning("dropped malformed message: %s", exc)
                continue
            if msg.sender not in self.team or msg.sender == self.id:
                self.messages_malformed += 1
                self.log.warning("dropped a message from robot %s, not a peer of team %s", msg.sender, self.team)
                continue
            self.received += 1
            self._seen[msg.sender].add(msg.seq)
            self._pending[msg.sender].append(msg)
            if isinstance(msg, BeliefMessage):
                self.latencies_ns.append(recv_ns - self.wire.last_stamp_ns)

    def _barrier(self, clock: ClockMessage) -> None:
        for p, seqs in clock.expect.items():
            if p != self.id and seqs:
                self._deliver_upto[p] = max(self._deliver_upto.get(p, -1), max(seqs))
        if self.tick == -1 and clock.tick > 0:
            self.log.info("joining a running mission at tick %d (t_sim %.1f s)", clock.tick, clock.t_sim)
            self._drain()
            return          # what the peers sent before this robot subscribed never reaches it
        deadline = time.monotonic() + self.timeouts.barrier_s
        while True:
            self._drain()
            with self._cv:
                alive = set(self._alive)
            missing = {p: set(seqs) - self._seen[p] for p, seqs in clock.expect.items()
                       if p != self.id and p in alive}
            missing = {p: m for p, m in missing.items() if m}
            if not missing:
                return
            left = deadline - time.monotonic()
            if left <= 0:
                n = sum(len(m) for m in missing.values())
                self.messages_late += n
                self.log.warning("tick %d: %d expected messages still missing after %.1f s: %s", clock.tick, n,
                                 self.timeouts.barrier_s, {p: sorted(m) for p, m in missing.items()})
                return
            with self._cv:
                if not self._raw:
                    self._cv.wait(timeout=min(left, 0.5))

    def _update_links(self) -> None:
        with self._cv:
            raw, self._linkloss_raw = self._linkloss_raw, None
        if raw is None:
            return
        try:
            msg = self.wire.decode(self.keys.linkloss, raw)
        except ProtocolError as exc:
            self.messages_malformed += 1
            self.log.warning("dropped a malformed link-loss specification: %s", exc)
            return
        if self.links is None:
            self.links = ReceiverLinks(msg.spec, self.id, receiver_rng(self.seed, self.id))
        else:
            self.links.set_spec(msg.spec)
        self.log.info("link loss now %s", msg.spec)

    def _inbox(self) -> list:
        self._update_links()
        inbox = []
        for sender in sorted(self._pending):
            msgs = sorted(self._pending[sender], key=lambda m: m.seq)
            upto = self._deliver_upto.get(sender, -1) if self.lockstep else None
            now = [m for m in msgs if upto is None or m.seq <= upto]
            self._pending[sender] = [m for m in msgs if upto is not None and m.seq > upto]
            for m in now:
                if self.links is not None and not self.links.delivers(m.sender, m.t_sim):
                    self.messages_dropped += 1
                    continue
                inbox.append(m)
        return inbox

    def _reading_in_repeated_clock(self, tick: int) -> SenseReply | None:
        """This robot's reading for ``tick`` from a repeat of that tick's clock, if one came:
        the world adds the reading of a robot that appears during a tick and re-sends the clock
        (docs/protocol.md §5). A clock of a later tick raises TickPassed; it, or the end, stays
        for ``_next_clock``."""
        with self._cv:
            raw = self._clock_raw
        if raw is None:
            return None
        try:
            clock = self.wire.decode(self.keys.clock, raw)
        except ProtocolError:
            return None         # _next_clock drops and counts it
        if clock.done:
            return None
        if clock.tick > tick:
            raise TickPassed(tick, clock.tick)
        reading = clock.readings.get(self.id)
        if clock.tick != tick or reading is None or reading.tick != tick:
            return None
        with self._cv:
            if self._clock_raw is raw:
                self._clock_raw = None      # a repeat of the tick being handled: nothing more in it
        return reading

    def _sense(self, clock: ClockMessage) -> SenseReply:
        key = self.keys.sense(self.id)
        deadline = time.monotonic() + self.timeouts.world_s
        while True:
            if self.lockstep and (reading := self._reading_in_repeated_clock(clock.tick)) is not None:
                return reading
            request = self.wire.encode(SenseRequest(self.id, self._next_seq(), clock.t_sim, clock.tick))
            for reply in self.session.get(key, payload=request, timeout=self.timeouts.sense_s):
                if reply.ok is None:
                    self.log.warning("sensor query at tick %d failed: %s", clock.tick, reply.err.payload.to_string())
                    continue
                try:
                    msg = self.wire.decode(key, reply.ok.payload.to_bytes())
                except ProtocolError as exc:
                    self.messages_malformed += 1
                    self.log.warning("dropped a malformed sensor reply: %s", exc)
                    continue
                # lockstep: the reply is for this tick; real time: the world may have moved on
                if isinstance(msg, SenseReply) and (msg.tick == clock.tick or
                                                    (not self.lockstep and msg.tick >= clock.tick)):
                    return msg
                if isinstance(msg, SenseReply) and msg.tick > clock.tick:
                    raise TickPassed(clock.tick, msg.tick)  # the world keeps that reading for its tick
            if time.monotonic() > deadline:
                raise WorldLost(f"the world answered no sensor query for {self.timeouts.world_s:.0f} s "
                                f"(tick {clock.tick})")
            time.sleep(0.1)     # retry back-off (e.g. a world resuming from its checkpoint refuses queries)

    def _tick(self, clock: ClockMessage) -> None:
        self.lockstep = clock.mode == "lockstep"
        if self.lockstep:
            self._barrier(clock)
        else:
            self._drain()
        s = clock.readings.get(self.id) if self.lockstep else None
        if s is None or s.tick != clock.tick:
            try:
                s = self._sense(clock)
            except TickPassed as exc:
                # nothing of this tick is used yet: the messages stay pending for the later tick
                self.log.warning("%s without this robot's command (it was not live, or left behind, when "
                                 "the tick started): going on with tick %d", exc, exc.now)
                return
        inbox = self._inbox()
        self.tick, self.t_sim = clock.tick, s.t_sim
        obs = Observation(t_s=s.t_sim, pose=s.pose, sample_t_s=s.sample_t_s, positions_m=s.positions_m,
                          concentration_ppm=s.concentration_ppm)
        iteration, phase = self.robot.iteration, self.robot.phase
        out = self.robot.step(obs, inbox, alive=frozenset(clock.alive) | {self.id})
        sent = []
        for msg in out.outbox:
            payload = self.wire.encode(msg)
            self._pubs[_KIND[type(msg)]].put(payload)
            self.bytes_sent += len(payload) * (len(self.team) - 1)
            sent.append(msg.seq)
        status = "declared" if self.robot.phase == DECLARED else "searching"
        payload = self._publish_cmd(CommandMessage(self.id, self._next_seq(), s.t_sim, clock.tick, out.command,
                                                   status, tuple(sent)))
        self._sent_cmds = {t: p for t, p in self._sent_cmds.items() if t == clock.tick - 1}
        self._sent_cmds[clock.tick] = payload
        if self.robot.iteration != iteration and self.robot.history:
            h = self.robot.history[-1]
            self.log.info("iteration %d at t_sim %.1f s: fused entropy %.2f nats over robots %s, goal %s",
                          h.iteration, s.t_sim, h.entropy_nats, list(h.peers_used),
                          None if h.goal_xy is None else [round(float(v), 2) for v in h.goal_xy])
        if self.robot.phase == DECLARED and phase != DECLARED:
            xy, _ = self.robot.estimate()
            self.log.info("declared the source at (%.2f, %.2f) m after %d iterations, t_sim %.1f s, "
                          "entropy %.2f nats", xy[0], xy[1], self.robot.iteration, s.t_sim,
                          self.robot.final_entropy_nats)

    def _publish_cmd(self, cmd: CommandMessage) -> bytes:
        payload = self.wire.encode(cmd)
        self._pubs["cmd"].put(payload)
        return payload

    def _final_report(self) -> None:
        """Publish the report until the world's result shows it was collected."""
        lat = np.array(self.latencies_ns, dtype=float) / 1e6
        report = self.robot.report(self.t_sim, self.bytes_sent, self.messages_dropped)
        report = replace(report, messages_late=self.messages_late,
                         messages_malformed=report.messages_malformed + self.messages_malformed,
                         latency_ms=tuple(float(v) for v in np.percentile(lat, [50, 99, 100])) if lat.size else ())
        payload = self.wire.encode(report)
        deadline = time.monotonic() + self.timeouts.report_s
        while True:
            self._pubs["report"].put(payload)
            with self._cv:
                if self._cv.wait_for(lambda: self._result_seen, timeout=0.5):
                    break
            if time.monotonic() > deadline:
                self.log.warning("the world did not acknowledge the report within %.0f s", self.timeouts.report_s)
                break
        self.log.info("done: %d messages received, %d dropped by the link model, %d late, %d malformed, "
                      "%d bytes sent, %d commands re-sent; belief latency p50 %.2f ms p99 %.2f ms", self.received,
                      self.messages_dropped, self.messages_late, self.messages_malformed, self.bytes_sent,
                      self.commands_resent,
                      *(np.percentile(lat, [50, 99]) if lat.size else (float("nan"),) * 2))

    def _next_seq(self) -> int:
        # the node's own counter for commands and queries; the robot core numbers its messages
        self._seq += 1
        return self._seq

