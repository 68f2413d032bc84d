"""The robot node's state machine, without I/O ("sans-IO"): it owns the ``Robot`` core and every
piece of node state, takes events and returns actions. No Zenoh here; the adapter
(swarm/node/adapter.py) only moves bytes between the session and this machine.

Events (``handle(*events)``; each one is stored, then the machine goes as far as it can):

- ``Start``: the transport is up (subscribers, publishers, liveliness token, the link-loss query
  done): wait for the peers, then say hello;
- ``PeerSample(key, payload, recv_ns)``: a belief / meas / state payload of a peer, with its
  wall-clock receive time (for the belief latency); held undecoded, at most ``QUEUE_LIMIT`` of
  them, until the next delivery decodes them;
- ``ClockSample(payload, message)``: the world's clock (``message``: the clock itself, from the
  in-process bus, which does not encode it); only the latest one is kept, as the robot handles
  the newest clock;
- ``AliveChange(key, present)``: a liveliness token appeared or went;
- ``LinkLossSample(payload)``: a link-loss specification of the tool, applied at the next delivery;
- ``ResultSeen``: the world's result (the final report was collected);
- ``SenseReplied(query, payload)`` / ``SenseFailed(query, error)`` / ``QueryDone(query)``: a reply
  to the sensor query ``query`` (a ``Query`` action), an error reply, the end of its replies.
- ``Recovered(query, payload)``: the end of recovery query ``query`` (a ``Recover`` action), with
  the peer's reply or None (docs/protocol.md §5.1);
- ``RecoverQuery(payload, ticket)``: a peer's recovery query on this robot's ``gsl/recover/<id>``,
  answered by a ``RecoverReply`` carrying the ticket back (the history it is served from is the
  machine's, so it is served on the machine's loop, never on a transport's thread) once this robot
  has stepped the request's tick — at once if it has, else right after that step — so the history
  it is served from is the same whichever robot stepped first (docs/protocol.md §5.1, rule 3).

Time passing: ``handle()`` with no event. The machine reads the clock it was given (``now``,
monotonic seconds) only inside ``handle``; ``wake_at`` says when it next needs a ``handle()``
if nothing happens (None: only an event can move it on), so a test drives it with a fake clock
and never sleeps.

Actions (returned by ``handle``, to carry out in order): ``Publish(kind, payload)`` on this
robot's key of that kind (belief, meas, state, report, a re-sent cmd), ``PublishCommand(message)``
— a command on its cmd key, encoded (``payload``) when a transport asks, ``Query(query, key, payload,
timeout_s)`` — a sensor query whose replies come back as the events above, ``Recover(query, key,
payload, timeout_s)`` — a recovery query on a peer's key, whose end comes back as ``Recovered``
(the adapter must not block on it: the peer may be asking this robot at the same time),
``RecoverReply(ticket, payload)`` — the answer to a ``RecoverQuery`` (None: answer with an
error), and ``Log(level, msg, args)``.
``exit_code`` is set once the mission is over: 0 when the world ended it, 3 when the
world was lost.

Phases (``phase``): ``peers`` (every peer's token, or a running clock) → ``hello`` (a tick −1
command every 0.5 s until a clock) → for each clock: ``clock`` (the next clock of a later tick;
a repeat of a handled tick re-sends its command) → ``barrier`` (lockstep: the expected messages
of the peers) → ``sense`` (the reading from the clock, else by query) → the core steps, the
machine publishes its messages → ``recover`` (the step's recovery queries, if any, to their end,
so the world cannot start the next tick before the exchange is over) → the command → ``clock``
… → ``report`` (until the world's result) → ``done``. docs/protocol.md §5 has the protocol,
swarm/lockstep.py the rules shared with the batch runtime (which runs this machine on tools/bus.py).
"""

from __future__ import annotations

import collections
import logging
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from swarm import lockstep
from swarm.linkloss import ReceiverLinks, receiver_rng
from swarm.radio import IN_TOUCH_S, Radio, RelayBook, Walls
from swarm.recovery import History, RecoveryLinks, RecoveryRequest, recovery_rng
from swarm.robot import DECLARED, Robot
from swarm.wire import (
    BeliefMessage,
    ClockMessage,
    CommandMessage,
    LinkLossSpec,
    MeasurementsMessage,
    Message,
    ProtocolError,
    RecoverRequest,
    RelayMessage,
    SenseReply,
    SenseRequest,
    StateMessage,
    Wire,
)

KIND = {BeliefMessage: "belief", MeasurementsMessage: "meas", StateMessage: "state"}
NEW, PEERS, HELLO, CLOCK, BARRIER, SENSE, RECOVER, REPORT, DONE = (
    "new",
    "peers",
    "hello",
    "clock",
    "barrier",
    "sense",
    "recover",
    "report",
    "done",
)


@dataclass(frozen=True)
class NodeTimeouts:
    """Bounded waits (wall seconds): nothing a robot does waits forever."""

    start_s: float = 120.0  # peers and world to appear
    world_s: float = 30.0  # silence from the world before the robot gives up
    silent_warn_s: float = 2.0  # silence from the world before the robot says so
    barrier_s: float = 10.0  # lockstep: a peer's expected message still missing
    sense_s: float = 5.0  # one sensor query
    report_s: float = 10.0  # the world to acknowledge the final report


class WorldLost(RuntimeError):
    """The world stopped answering."""


class TickPassed(Exception):
    """Lockstep: the world went on to a later tick without this robot's command (it was not in
    the live set when that tick started, e.g. it joined just then); handle the later clock."""

    def __init__(self, tick: int, now: int):
        super().__init__(f"tick {tick} passed; the world is at tick {now}")
        self.tick, self.now = tick, now


# ------------------------------------------------------------------------------------ events
@dataclass(frozen=True)
class Start:
    """The transport is up: wait for the peers (``NodeTimeouts.start_s`` from now)."""


@dataclass(frozen=True)
class PeerSample:
    key: str
    payload: bytes
    recv_ns: int  # wall clock (time.time_ns) at reception


@dataclass(frozen=True)
class ClockSample:
    payload: bytes
    message: ClockMessage | None = None  # the clock itself, from an in-process transport (tools/bus.py)


@dataclass(frozen=True)
class AliveChange:
    key: str  # gsl/alive/<id>
    present: bool


@dataclass(frozen=True)
class LinkLossSample:
    payload: bytes


@dataclass(frozen=True)
class ResultSeen:
    pass


@dataclass(frozen=True)
class SenseReplied:
    query: int
    payload: bytes


@dataclass(frozen=True)
class SenseFailed:
    query: int
    error: str


@dataclass(frozen=True)
class QueryDone:
    query: int


@dataclass(frozen=True)
class Recovered:
    """The end of recovery query ``query`` (a ``Recover`` action): the peer's reply payload, or
    None when none came (lost, gone, or the peer no longer has it)."""

    query: int
    payload: bytes | None


@dataclass(frozen=True)
class RecoverQuery:
    """A peer's recovery query on this robot's ``gsl/recover/<id>``; ``ticket`` is the transport's
    handle, carried back by the ``RecoverReply`` that answers it."""

    payload: bytes
    ticket: object = None


Event = (
    Start
    | PeerSample
    | ClockSample
    | AliveChange
    | LinkLossSample
    | ResultSeen
    | SenseReplied
    | SenseFailed
    | QueryDone
    | Recovered
    | RecoverQuery
)


# ----------------------------------------------------------------------------------- actions
@dataclass(frozen=True)
class Publish:
    kind: str  # belief, meas, state or report: this robot's key of that kind (a re-sent cmd too)
    payload: bytes


@dataclass(frozen=True)
class PublishCommand:
    """Publish ``message`` on this robot's cmd key. ``payload``, its encoding, is made when first
    asked for: a transport that sends bytes asks; the in-process bus hands the world the command
    itself (exact values only, so decoding its bytes would give it back; tools/bus.py)."""

    message: CommandMessage
    encode: Callable[[CommandMessage], bytes] = field(compare=False, repr=False)

    @cached_property
    def payload(self) -> bytes:
        return self.encode(self.message)


@dataclass(frozen=True)
class Query:
    query: int  # the id its replies come back with
    key: str
    payload: bytes
    timeout_s: float


@dataclass(frozen=True)
class Log:
    level: int
    msg: str
    args: tuple = ()

    def text(self) -> str:
        return self.msg % self.args if self.args else self.msg


@dataclass(frozen=True)
class Recover:
    """A recovery query (docs/protocol.md §5.1): ``get`` on ``key`` (a peer's gsl/recover/<id>)
    with ``payload``; its end comes back as ``Recovered(query, reply or None)``."""

    query: int
    key: str
    payload: bytes
    timeout_s: float


@dataclass(frozen=True)
class RecoverReply:
    """Answer the recovery query of ``ticket`` with ``payload`` (None: with an error — malformed,
    or nothing kept to serve)."""

    ticket: object
    payload: bytes | None


@dataclass(frozen=True)
class Leave:
    """Withdraw this robot's liveliness token: it leaves the team (a robot on a driver whose
    pose went stale, swarm/node/driver.py)."""


Action = Publish | PublishCommand | Query | Recover | RecoverReply | Log | Leave


class RobotMachine:
    """One ``Robot`` on the swarm protocol, as a state machine (see the module docstring)."""

    QUEUE_LIMIT = 4096  # peer payloads held undecoded between two deliveries
    RESEND_MIN_S = 0.2  # at most this often per tick (the world repeats its clock every 0.5 s)
    HELLO_PERIOD_S = 0.5
    REPORT_PERIOD_S = 0.5
    SENSE_RETRY_S = 0.1  # back-off between sensor queries (a resuming world refuses them)
    RECOVER_TIMEOUT_S = 5.0  # one recovery query (the peer answers from memory once it has stepped the tick)
    RECOVER_WAIT_S = 6.0  # the command waits this long at most for the step's recovery queries

    def __init__(
        self,
        robot: Robot,
        wire: Wire,
        timeouts: NodeTimeouts = NodeTimeouts(),
        links: ReceiverLinks | None = None,
        seed: int = 0,
        now: Callable[[], float] = time.monotonic,
        recovery_links: RecoveryLinks | None = None,
        walls: Walls | None = None,
    ):
        self.robot = robot
        self.id = robot.id
        self.team = robot.team
        self.wire = wire
        self.keys = wire.keys
        self.timeouts = timeouts
        self.links = links  # this robot's receive-side link model; None = lossless
        self.seed = seed  # trial seed, for a link model that arrives from the tool
        self.lockstep = True  # follows the clock's mode
        self.phase = NEW
        self.exit_code: int | None = None
        self._now = now
        self._phases = {
            NEW: lambda: False,
            PEERS: self._in_peers,
            HELLO: self._in_hello,
            CLOCK: self._in_clock,
            BARRIER: self._in_barrier,
            SENSE: self._in_sense,
            RECOVER: self._in_recover,
            REPORT: self._in_report,
            DONE: lambda: False,
        }
        self._out: list[Action] = []
        self._raw: list[tuple[str, bytes, int]] = []
        self._clock_raw: ClockSample | None = None
        self._own_keys = {getattr(self.keys, kind)(self.id) for kind in (*KIND.values(), "relay")}  # peers' only
        self._linkloss_raw: bytes | None = None
        self._result_seen = False
        self._alive: set[int] = set()
        # lockstep delivery
        self._pending: dict[int, list] = collections.defaultdict(list)
        self._seen: dict[int, set[int]] = collections.defaultdict(set)
        self._deliver_upto: dict[int, int] = {}
        self._seq = 0
        self.tick = -1
        self.t_sim = 0.0
        self.bytes_sent = 0
        self.messages_dropped = 0  # dropped by the link model on this robot's receive path
        self.messages_late = 0  # expected in lockstep but not there when the barrier timed out
        self.messages_malformed = 0  # failed to decode (garbage, wrong version, wrong shape, ...)
        self.queue_overflows = 0
        self.received = 0
        self.latencies_ns: list[int] = []
        self._init_recovery(recovery_links)
        self._init_radio(walls)
        self._init_phase_state()

    def _init_recovery(self, recovery_links: RecoveryLinks | None) -> None:
        """What this robot serves and asks again: recovery (swarm.recovery), the link-loss specs it
        applied, and the commands of the last ticks it re-sends to a restarted world."""
        self.history = History()
        self._recovery_links = recovery_links  # None: made from the link spec at the first request
        self._recovering: dict[int, tuple[RecoveryRequest, bool]] = {}  # query -> (request, reply kept)
        self._recovered: dict[int, Message] = {}  # query -> reply, for the next step (in query order)
        self._held_cmd: CommandMessage | None = None  # recover: the command, once the queries end
        self._queries: list[tuple[RecoverRequest, object]] = []  # peers' queries held until a step
        self._lost: list = []  # shares the link model dropped at this tick's delivery
        self.recovery_bytes = 0
        self.belief_bytes = 0
        self.recovery_replies = 0
        self.linkloss_applied: list[tuple[float, LinkLossSpec]] = []  # the tool's, when applied
        # lockstep: the encoded commands of the last two ticks handled, to re-send when the clock
        # of one of them comes again (a restarted world lost them; docs/protocol.md §5)
        self._sent_cmds: dict[int, PublishCommand] = {}
        self._resent_at: dict[int, float] = {}
        self.commands_resent = 0
        self._world_back = False  # the world was silent, and is back: say so if it repeats a tick

    def _init_radio(self, walls: Walls | None) -> None:
        """A radio of limited range (swarm.radio), when the link specification gives one: where
        the robots are (the clock's readings), what this robot has heard and is to relay."""
        self.walls = walls  # the truth map's solid cells, for the radio's walls (None: no walls)
        self.radio = Radio.from_spec(self.links.spec, walls) if self.links is not None else None
        self._poses: dict[int, np.ndarray] = {}
        self.relay_book = RelayBook(self.id)
        self._payloads: dict[tuple[int, int], bytes] = {}  # peers' shares as received, to relay verbatim
        self._to_relay: list[tuple[str, Message, bytes, int]] = []  # (kind, share, payload, hops)
        self.messages_unheard = 0  # peers' messages from beyond the radio's range
        self.relays_sent = 0
        self.air_bytes = 0  # each robot-to-robot publication once: what a broadcast radio sends

    def radio_counts(self) -> tuple[int, ...]:
        """(unheard, relays, duplicates, air bytes) for the report; () when no radio was in use."""
        if self.radio is None and not self.messages_unheard and not self.relays_sent:
            return ()
        return (self.messages_unheard, self.relays_sent, self.relay_book.duplicates, self.air_bytes)

    def _init_phase_state(self) -> None:
        """The current phase's state."""
        self._deadline = 0.0  # its bounded wait ends (peers, hello, barrier, sense, report)
        self._next_at = 0.0  # the next hello / report publication, sensor query attempt
        self._last_heard = 0.0  # clock: the last clock payload came
        self._warned = False  # clock: the world's silence was reported
        self._clock: ClockMessage | None = None  # the tick being handled
        self._query: int | None = None  # the sensor query waited for
        self._reading: SenseReply | None = None  # its reply for the tick
        self._passed: TickPassed | None = None  # its reply was of a later tick
        self._report_payload = b""

    # ------------------------------------------------------------------------ interface
    def handle(self, *events: Event) -> list[Action]:
        """Take the events (none: time passed), go as far as possible; the actions to carry out."""
        out: list[Action] = []
        self._out = out
        try:
            for event in events:
                self._take(event)
            while self._phases[self.phase]():
                pass
        except WorldLost as exc:
            self._log(logging.ERROR, "%s", exc)
            self.phase, self.exit_code = DONE, 3
        return out

    @property
    def wake_at(self) -> float | None:
        """When (``now`` time) the machine needs a ``handle()`` if no event comes; None: it waits
        for an event only (a sensor query's end, or the mission is over)."""
        if self.phase in (PEERS, BARRIER, RECOVER):
            return self._deadline
        if self.phase in (HELLO, REPORT):
            return self._next_at
        if self.phase == CLOCK:
            return self._last_heard + (self.timeouts.world_s if self._warned else self.timeouts.silent_warn_s)
        if self.phase == SENSE and self._query is None:
            return self._next_at
        return None

    @property
    def awaiting_query(self) -> int | None:
        """The id of the sensor query whose replies the machine waits for, if any."""
        return self._query

    @property
    def backlog(self) -> int:
        """Peer payloads held undecoded (at most ``QUEUE_LIMIT``)."""
        return len(self._raw)

    # --------------------------------------------------------------------------- events
    def _take(self, event: Event) -> None:
        match event:
            case PeerSample(key, payload, recv_ns):
                if key in self._own_keys:
                    return
                if len(self._raw) >= self.QUEUE_LIMIT:
                    self.queue_overflows += 1
                    return
                self._raw.append((key, payload, recv_ns))
            case ClockSample():
                self._clock_raw = event
            case LinkLossSample(payload):
                self._linkloss_raw = payload
            case ResultSeen():
                self._result_seen = True
            case AliveChange(key, present):
                self._take_alive(key, present)
            case SenseReplied(query, payload) if query == self._query:
                self._take_reply(payload)
            case SenseFailed(query, error) if query == self._query:
                assert self._clock is not None
                self._log(logging.WARNING, "sensor query at tick %d failed: %s", self._clock.tick, error)
            case QueryDone(query) if query == self._query:
                self._query = None
                assert self._clock is not None
                now = self._now()
                if now > self._deadline:
                    raise WorldLost(
                        f"the world answered no sensor query for {self.timeouts.world_s:.0f} s "
                        f"(tick {self._clock.tick})"
                    )
                self._next_at = now + self.SENSE_RETRY_S
            case Recovered(query, payload) if query in self._recovering:
                self._take_recovered(query, payload)
            case RecoverQuery(payload, ticket):
                self._take_query(payload, ticket)
            case Start():
                if self.phase == NEW:
                    self.phase, self._deadline = PEERS, self._now() + self.timeouts.start_s
            case SenseReplied() | SenseFailed() | QueryDone() | Recovered():
                pass  # of a query no longer waited for
            case _:
                raise TypeError(f"not an event of the robot node: {event!r}")

    def _take_recovered(self, query: int, payload: bytes | None) -> None:
        req, kept = self._recovering.pop(query)
        if payload is None:
            return
        self.recovery_bytes += len(payload)
        if not kept:
            return  # the link model lost the reply on its way back
        try:
            self._recovered[query] = lockstep.recovered_message(self.wire, req, payload)
            self.recovery_replies += 1
        except ProtocolError as exc:
            self.messages_malformed += 1
            self._log(logging.WARNING, "dropped a malformed recovery reply of robot %d: %s", req.peer, exc)

    def _take_query(self, payload: bytes, ticket: object) -> None:
        """A peer's recovery query: refused if malformed; served now if this robot has stepped the
        request's tick (or will step no more), else held until it has."""
        try:
            req = self.wire.decode(self.keys.recover(self.id), payload)
        except ProtocolError as exc:
            self.messages_malformed += 1
            self._log(logging.WARNING, "refused a malformed recovery query: %s", exc)
            self._out.append(RecoverReply(ticket, None))
            return
        self._queries.append((req, ticket))
        self._serve_queries()

    def _serve_queries(self) -> None:
        """Answer the held recovery queries of the ticks this robot has stepped: from its history
        as it was right after that step (which, 16 iterations back, drops what a later share
        displaced), the same in every runtime whichever robot stepped first."""
        over = self.phase in (REPORT, DONE)
        held = []
        for req, ticket in self._queries:
            if over or (self.tick >= 0 and req.t_sim <= self.t_sim):
                self._out.append(RecoverReply(ticket, lockstep.serve(self.history, self.wire, self.id, req)))
            else:
                held.append((req, ticket))
        self._queries = held

    def _take_alive(self, key: str, present: bool) -> None:
        rid = self.keys.robot_id(key)
        if rid is None or rid == self.id:
            return
        if present:
            self._alive.add(rid)
        else:
            self._alive.discard(rid)
            if not self._result_seen:
                self._log(logging.WARNING, "robot %d left (liveliness token gone)", rid)

    def _take_reply(self, payload: bytes) -> None:
        assert self._clock is not None
        tick = self._clock.tick
        try:
            msg = self.wire.decode(self.keys.sense(self.id), payload)
        except ProtocolError as exc:
            self.messages_malformed += 1
            self._log(logging.WARNING, "dropped a malformed sensor reply: %s", exc)
            return
        # lockstep: the reply is for this tick; real time: the world may have moved on
        if isinstance(msg, SenseReply) and (msg.tick == tick or (not self.lockstep and msg.tick >= tick)):
            self._reading, self._query = msg, None
        elif isinstance(msg, SenseReply) and msg.tick > tick:
            self._passed, self._query = TickPassed(tick, msg.tick), None  # the world keeps it for its tick

    # ------------------------------------------------------------ phases (True: call again)
    def _in_peers(self) -> bool:
        # a robot that (re)starts during a mission finds the clock already running: it joins the
        # live team without waiting for peers that may be gone
        peers = set(self.team) - {self.id}
        if peers <= self._alive or self._clock_raw is not None:
            self._log(logging.INFO, "ready: subscribed, %d peers alive; saying hello to the world", len(self.team) - 1)
            self.phase, self._deadline = HELLO, self._now() + self.timeouts.start_s
            self._hello()
            return True
        if self._deadline - self._now() <= 0:
            raise WorldLost(f"peers {sorted(peers - self._alive)} did not appear within {self.timeouts.start_s:.0f} s")
        return False

    def _in_hello(self) -> bool:
        """Say hello every 0.5 s until the world's first clock arrives."""
        if self._clock_raw is not None:
            self._await_clock()
            return True
        now = self._now()
        if now < self._next_at:
            return False
        if now > self._deadline:
            raise WorldLost(f"no clock from the world within {self.timeouts.start_s:.0f} s")
        self._hello()
        return False

    def _hello(self) -> None:
        self._publish_cmd(CommandMessage(self.id, self._next_seq(), 0.0, -1, np.zeros(2), "searching", ()))
        self._next_at = self._now() + self.HELLO_PERIOD_S

    def _await_clock(self) -> None:
        self.phase, self._last_heard, self._warned = CLOCK, self._now(), False

    def _in_clock(self) -> bool:
        """The next clock with a tick after the last one handled (or done). The world re-sends
        its clock while it waits, so silence means it is paused or gone: warn after
        ``silent_warn_s``, give up after ``world_s`` without any clock."""
        raw, self._clock_raw = self._clock_raw, None
        now = self._now()
        if raw is None:
            silent = now - self._last_heard
            if silent >= self.timeouts.world_s:
                raise WorldLost(f"no clock from the world for {self.timeouts.world_s:.0f} s (tick {self.tick})")
            if silent >= self.timeouts.silent_warn_s and not self._warned:
                self._warned = True
                self._log(
                    logging.WARNING,
                    "no clock from the world for %.0f s after tick %d; waiting up to %.0f s",
                    silent,
                    self.tick,
                    self.timeouts.world_s,
                )
            return False
        self._last_heard = now
        try:
            clock = self._decode_clock(raw)
        except ProtocolError as exc:
            self.messages_malformed += 1
            self._log(logging.WARNING, "dropped a malformed clock: %s", exc)
            return True
        if self._warned:
            self._log(logging.INFO, "the world is back (tick %d)", clock.tick)
            self._warned = False
            self._world_back = True
        if not clock.done and clock.tick <= self.tick:
            self._resend_cmd(clock.tick)
            return True
        self._world_back = False
        if clock.done:
            self._log(logging.INFO, "world ended the mission at t_sim %.1f s (tick %d)", clock.t_sim, clock.tick)
            self._start_report()
        else:
            self._start_tick(clock)
        return True

    def _resend_cmd(self, tick: int) -> None:
        """A clock for a tick already handled: the world is waiting for that tick's command —
        it restarted from a checkpoint and lost it, or the command was lost — so publish the
        same bytes again (the world keeps one command per robot and tick). Never steps again."""
        sent = self._sent_cmds.get(tick)
        now = self._now()
        if sent is None or now - self._resent_at.get(tick, -1e9) < self.RESEND_MIN_S:
            return
        self._resent_at = {tick: now}
        self._publish("cmd", sent.payload)
        self.commands_resent += 1
        if self._world_back:
            self._world_back = False
            self._log(
                logging.INFO,
                "the world is back at tick %d, which this robot has handled%s: command of tick %d re-sent",
                tick,
                "" if tick == self.tick else f" (it is at tick {self.tick})",
                tick,
            )
        else:
            self._log(logging.DEBUG, "the world repeats the clock of tick %d: command re-sent", tick)

    def _start_tick(self, clock: ClockMessage) -> None:
        self._clock = clock
        if clock.readings:  # where the robots are: what a radio of limited range goes by
            self._poses.update({rid: r.pose[:2] for rid, r in clock.readings.items()})
            if self.radio is not None:
                self.radio.set_positions(self._poses)
        self.lockstep = clock.mode == "lockstep"
        if not self.lockstep:
            self._drain()
            self._start_reading()
            return
        for p, seqs in clock.expect.items():
            if p != self.id and seqs:
                self._deliver_upto[p] = max(self._deliver_upto.get(p, -1), max(seqs))
        if self.tick == -1 and clock.tick > 0:
            self._log(logging.INFO, "joining a running mission at tick %d (t_sim %.1f s)", clock.tick, clock.t_sim)
            self._drain()
            self._start_reading()  # what the peers sent before this robot subscribed never reaches it
            return
        self.phase, self._deadline = BARRIER, self._now() + self.timeouts.barrier_s

    def _in_barrier(self) -> bool:
        """Lockstep: wait until each live peer's expected seqs are in (at most ``barrier_s``)."""
        assert self._clock is not None
        clock = self._clock
        self._drain()
        missing = {
            p: set(seqs) - self._seen[p] for p, seqs in clock.expect.items() if p != self.id and p in self._alive
        }
        missing = {p: m for p, m in missing.items() if m}
        if (missing or self._recovering) and self._deadline - self._now() > 0:
            return False
        self._recovering = {}  # a recovery query still open now is given up
        if missing:
            n = sum(len(m) for m in missing.values())
            self.messages_late += n
            self._log(
                logging.WARNING,
                "tick %d: %d expected messages still missing after %.1f s: %s",
                clock.tick,
                n,
                self.timeouts.barrier_s,
                {p: sorted(m) for p, m in missing.items()},
            )
        self._start_reading()
        return True

    def _start_reading(self) -> None:
        """The reading pushed with the clock, or else sense by query."""
        assert self._clock is not None
        clock = self._clock
        s = clock.readings.get(self.id) if self.lockstep else None
        if s is not None and s.tick == clock.tick:
            self._step(clock, s)
            return
        now = self._now()
        self.phase, self._deadline, self._next_at = SENSE, now + self.timeouts.world_s, now
        self._query = self._reading = self._passed = None

    def _in_sense(self) -> bool:
        """Query the sensor until a reply of this tick comes (a retry every 0.1 s after a query
        without one; the world lost after ``world_s``). Before each query, a repeat of this
        tick's clock with this robot's reading in it (the world re-sends it for a robot that
        appears during the tick) serves instead; a clock or a reply of a later tick drops it."""
        assert self._clock is not None
        clock = self._clock
        if self._passed is not None:
            self._drop_tick(self._passed)
            return True
        if self._reading is not None:
            self._step(clock, self._reading)
            return True
        if self._query is not None or self._now() < self._next_at:
            return False
        try:
            reading = self._reading_in_repeated_clock(clock.tick) if self.lockstep else None
        except TickPassed as exc:
            self._drop_tick(exc)
            return True
        if reading is not None:
            self._step(clock, reading)
            return True
        seq = self._next_seq()
        self._query = seq
        self._out.append(
            Query(
                seq,
                self.keys.sense(self.id),
                self.wire.encode(SenseRequest(self.id, seq, clock.t_sim, clock.tick)),
                self.timeouts.sense_s,
            )
        )
        return False

    def _drop_tick(self, exc: TickPassed) -> None:
        # nothing of this tick is used yet: the messages stay pending for the later tick
        self._log(
            logging.WARNING,
            "%s without this robot's command (it was not live, or left behind, when the "
            "tick started): going on with tick %d",
            exc,
            exc.now,
        )
        self._await_clock()

    def _reading_in_repeated_clock(self, tick: int) -> SenseReply | None:
        """This robot's reading for ``tick`` from a repeat of that tick's clock, if one came
        (docs/protocol.md §5). A clock of a later tick raises TickPassed; it, or the end, stays
        for the clock phase."""
        raw = self._clock_raw
        if raw is None:
            return None
        try:
            clock = self._decode_clock(raw)
        except ProtocolError:
            return None  # the clock phase drops and counts it
        if clock.done:
            return None
        if clock.tick > tick:
            raise TickPassed(tick, clock.tick)
        reading = clock.readings.get(self.id)
        if clock.tick != tick or reading is None or reading.tick != tick:
            return None
        self._clock_raw = None  # a repeat of the tick being handled: nothing more in it
        return reading

    # -------------------------------------------------------------------------- a tick
    def _drain(self) -> None:
        """Decode every peer payload held; keep the messages pending until their tick."""
        raw, self._raw = self._raw, []
        for key, payload, recv_ns in raw:
            try:
                msg = self.wire.decode(key, payload)
            except ProtocolError as exc:
                self.messages_malformed += 1
                self._log(logging.WARNING, "dropped malformed message: %s", exc)
                continue
            if msg.sender not in self.team or msg.sender == self.id:
                self.messages_malformed += 1
                self._log(
                    logging.WARNING, "dropped a message from robot %s, not a peer of team %s", msg.sender, self.team
                )
                continue
            self.received += 1
            self._seen[msg.sender].add(msg.seq)
            self._pending[msg.sender].append(msg)
            if type(msg) in lockstep.SHARED_KINDS:  # kept until delivered, to relay verbatim with a radio
                self._payloads[(msg.sender, msg.seq)] = payload
            if isinstance(msg, BeliefMessage):
                self.latencies_ns.append(recv_ns - self.wire.last_stamp_ns)

    def _decode_clock(self, sample: ClockSample) -> ClockMessage:
        """The clock of a sample (ProtocolError if its payload is malformed)."""
        return sample.message if sample.message is not None else self.wire.decode(self.keys.clock, sample.payload)

    def _update_links(self) -> None:
        raw, self._linkloss_raw = self._linkloss_raw, None
        if raw is None:
            return
        try:
            msg = self.wire.decode(self.keys.linkloss, raw)
        except ProtocolError as exc:
            self.messages_malformed += 1
            self._log(logging.WARNING, "dropped a malformed link-loss specification: %s", exc)
            return
        if self.links is not None and self.links.spec == msg.spec:
            return  # the tool re-publishes its specification every 2 s
        if self.links is None:
            self.links = ReceiverLinks(msg.spec, self.id, receiver_rng(self.seed, self.id))
        else:
            self.links.set_spec(msg.spec)
        if self._recovery_links is not None:
            self._recovery_links.set_spec(msg.spec)
        self.radio = Radio.from_spec(msg.spec, self.walls)
        if self.radio is not None:
            self.radio.set_positions(self._poses)
        self.linkloss_applied.append((self.t_sim, msg.spec))
        self._log(logging.INFO, "link loss now %s (t_sim %.1f s)", msg.spec, self.t_sim)

    def _inbox(self) -> list:
        """The pending messages due (lockstep: up to the clock's expected seqs; real time: all),
        through the link model, in (sender, seq) order (swarm.lockstep.deliver)."""
        self._update_links()
        due = []
        for sender in sorted(self._pending):
            msgs = self._pending[sender]
            upto = self._deliver_upto.get(sender, -1) if self.lockstep else None
            due += [m for m in msgs if upto is None or m.seq <= upto]
            self._pending[sender] = [m for m in msgs if upto is not None and m.seq > upto]
        radio = self.radio
        hears = None if radio is None else (lambda sender: radio.hears(self.id, sender))
        delivered, dropped, unheard = lockstep.deliver(due, self.links, hears)
        self.messages_dropped += len(dropped)
        self.messages_unheard += len(unheard)
        for msg in dropped + unheard:
            self._payloads.pop((msg.sender, msg.seq), None)
        delivered = self._first_copies(delivered)
        recovered = [self._recovered[q] for q in sorted(self._recovered)]  # in request order
        self._recovered = {}
        inbox, missed, bad = lockstep.resolve(self.robot, delivered, recovered)
        self.messages_malformed += len(bad)
        self._lost = lockstep.lost_shares(dropped + missed)
        return inbox

    def _in_touch(self, alive: Iterable[int], t_sim: float) -> frozenset[int]:
        """The live robots the core plans and waits with: with a radio of limited range, those it
        heard from (directly, or a share of theirs relayed) within ``IN_TOUCH_S`` (swarm.radio)."""
        live = frozenset(alive) | {self.id}
        if self.radio is None:
            return live
        heard = self.relay_book.heard_at
        return frozenset(r for r in live if r == self.id or t_sim - heard.get(r, 0.0) <= IN_TOUCH_S)

    def _first_copies(self, delivered: list[Message]) -> list[Message]:
        """The delivered messages with each relay opened, and only the first copy of every peer
        share kept (swarm.radio): a share heard by two paths is fused once. With a radio, each
        share heard for the first time is kept to relay at this step."""
        out = []
        payload: bytes | None
        for msg in delivered:
            self.relay_book.touch(msg.sender, msg.t_sim)
            if isinstance(msg, RelayMessage):
                share, payload, hops = self._open_relay(msg), msg.payload, msg.hops + 1
                if share is None:
                    continue
            elif type(msg) in lockstep.SHARED_KINDS:
                share, payload, hops = msg, self._payloads.pop((msg.sender, msg.seq), None), 1
            else:
                out.append(msg)
                continue
            self.relay_book.touch(share.sender, share.t_sim)
            if not self.relay_book.first(share):
                continue
            out.append(share)
            if self.radio is not None and payload is not None:
                self._to_relay.append((KIND[type(share)], share, payload, hops))
        return out

    def _open_relay(self, relay: RelayMessage) -> Message | None:
        """The peer share a relay carries (None: this robot's own, or malformed — counted)."""
        if relay.origin == self.id:
            return None  # this robot's own share, come back
        try:
            share = self.wire.decode(getattr(self.keys, relay.kind)(relay.origin), relay.payload)
        except ProtocolError as exc:
            self.messages_malformed += 1
            self._log(logging.WARNING, "dropped a relay of robot %d carrying a malformed share: %s", relay.sender, exc)
            return None
        if share.sender not in self.team:
            self.messages_malformed += 1
            self._log(
                logging.WARNING,
                "dropped a relay of robot %d: robot %d is not of team %s",
                relay.sender,
                share.sender,
                self.team,
            )
            return None
        return share

    def _relay(self, t_sim: float) -> list[int]:
        """Pass on the shares first heard at this step (a radio of limited range only); their seqs."""
        relays, self._to_relay = self._to_relay, []
        if self.radio is None:
            return []
        sent = []
        for kind, share, payload, hops in relays:
            msg = RelayMessage(self.id, self.robot.next_seq(), t_sim, share.sender, kind, hops, payload)
            data = self.wire.encode(msg)
            self._publish("relay", data)
            self.bytes_sent += lockstep.mesh_bytes(data, len(self.team))
            self.air_bytes += len(data)
            self.relays_sent += 1
            sent.append(msg.seq)
        return sent

    def _step(self, clock: ClockMessage, s: SenseReply) -> None:
        """Step the core on the tick's reading and inbox, publish its messages, then the command."""
        inbox = self._inbox()
        self.tick, self.t_sim = clock.tick, s.t_sim
        iteration, phase, asked = self.robot.iteration, self.robot.phase, self.robot.recovery_requests
        out = self.robot.step(
            lockstep.observation(s, s.t_sim), inbox, alive=self._in_touch(clock.alive, s.t_sim), lost=self._lost
        )
        sent = self._share(out.outbox) + self._relay(s.t_sim)
        self._serve_queries()
        self._ask(out.requests, asked, s.t_sim)
        cmd = CommandMessage(
            self.id,
            self._next_seq(),
            s.t_sim,
            clock.tick,
            out.command,
            lockstep.command_status(self.robot),
            tuple(sent),
        )
        self._log_progress(iteration, phase, s.t_sim)
        if self._recovering:
            self._held_cmd = cmd
            self.phase, self._deadline = RECOVER, self._now() + self.RECOVER_WAIT_S
            return
        self._send_cmd(cmd)

    def _share(self, outbox: list[Message]) -> list[int]:
        """Publish the step's messages (kept for recovery, their mesh bytes counted); their seqs."""
        sent = []
        for msg in outbox:
            payload = self.wire.encode(msg)
            self._publish(KIND[type(msg)], payload)
            lockstep.record_share(self.history, msg, lockstep.whole_payload(self.wire, msg, payload))
            self.bytes_sent += lockstep.mesh_bytes(payload, len(self.team))
            self.air_bytes += len(payload)
            if isinstance(msg, BeliefMessage):
                self.belief_bytes += lockstep.mesh_bytes(payload, len(self.team))
            sent.append(msg.seq)
        return sent

    def _in_recover(self) -> bool:
        """The step's recovery queries to their end (or ``RECOVER_WAIT_S``), then the command."""
        if self._recovering and self._deadline - self._now() > 0:
            return False
        self._recovering = {}  # a query still open now is given up
        assert self._held_cmd is not None
        cmd, self._held_cmd = self._held_cmd, None
        self._send_cmd(cmd)
        return True

    def _send_cmd(self, cmd: CommandMessage) -> None:
        sent = self._publish_cmd(cmd)
        self._sent_cmds = {t: p for t, p in self._sent_cmds.items() if t == cmd.tick - 1}
        self._sent_cmds[cmd.tick] = sent
        self._await_clock()

    def _log_progress(self, iteration: int, phase: str, t_sim: float) -> None:
        if self.robot.iteration != iteration and self.robot.history:
            h = self.robot.history[-1]
            self._log(
                logging.INFO,
                "iteration %d at t_sim %.1f s: fused entropy %.2f nats over robots %s, regions for robots %s, goal %s",
                h.iteration,
                t_sim,
                h.entropy_nats,
                list(h.peers_used),
                list(self.robot.live_team()),
                None if h.goal_xy is None else [round(float(v), 2) for v in h.goal_xy],
            )
        if self.robot.phase == DECLARED and phase != DECLARED:
            xy, _ = self.robot.estimate()
            self._log(
                logging.INFO,
                "declared the source at (%.2f, %.2f) m after %d iterations, t_sim %.1f s, entropy %.2f nats",
                xy[0],
                xy[1],
                self.robot.iteration,
                t_sim,
                self.robot.final_entropy_nats,
            )

    def _ask(self, requests: list[RecoveryRequest], asked: int, t_sim: float) -> None:
        """The step's recovery queries (swarm.lockstep: the same draws and bytes as the batch runtime)."""
        if not requests:
            return
        if self._recovery_links is None:
            spec = self.links.spec if self.links is not None else LinkLossSpec()
            self._recovery_links = RecoveryLinks(spec, self.id, recovery_rng(self.seed, self.id))
        radio = self.radio
        hears = None if radio is None else (lambda peer: radio.hears(self.id, peer))
        plan = lockstep.recovery_plan(requests, self._recovery_links, t_sim, hears)
        for i, (req, reached, back) in enumerate(plan):
            payload = self.wire.encode(lockstep.request_message(self.id, asked + i + 1, t_sim, req))
            self.recovery_bytes += len(payload)
            if reached:  # a request the link model lost never reaches the peer
                q = self._next_seq()
                self._recovering[q] = (req, back)
                self._out.append(Recover(q, self.keys.recover(req.peer), payload, self.RECOVER_TIMEOUT_S))

    # ------------------------------------------------------------------------- the end
    def _start_report(self) -> None:
        """Publish the report every 0.5 s until the world's result shows it was collected."""
        lat = np.array(self.latencies_ns, dtype=float) / 1e6
        report = self.robot.report(self.t_sim, self.bytes_sent, self.messages_dropped)
        report = replace(
            report,
            messages_late=self.messages_late,
            messages_malformed=report.messages_malformed + self.messages_malformed,
            recovery_replies=self.recovery_replies,
            recovery_bytes=self.recovery_bytes,
            belief_bytes=self.belief_bytes,
            linkloss_applied=tuple(self.linkloss_applied),
            radio=self.radio_counts(),
            latency_ms=tuple(float(v) for v in np.percentile(lat, [50, 99, 100])) if lat.size else (),
        )
        self._report_payload = self.wire.encode(report)
        self.phase, self._deadline = REPORT, self._now() + self.timeouts.report_s
        self._serve_queries()  # no more steps: what is kept is all there is
        self._publish("report", self._report_payload)
        self._next_at = self._now() + self.REPORT_PERIOD_S

    def _in_report(self) -> bool:
        if self._result_seen:
            self._finish()
            return True
        now = self._now()
        if now < self._next_at:
            return False
        if now > self._deadline:
            self._log(logging.WARNING, "the world did not acknowledge the report within %.0f s", self.timeouts.report_s)
            self._finish()
            return True
        self._publish("report", self._report_payload)
        self._next_at = now + self.REPORT_PERIOD_S
        return False

    def _finish(self) -> None:
        lat = np.array(self.latencies_ns, dtype=float) / 1e6
        self._log(
            logging.INFO,
            "done: %d messages received, %d dropped by the link model, %d late, %d malformed, "
            "%d bytes sent, %d commands re-sent; belief latency p50 %.2f ms p99 %.2f ms",
            self.received,
            self.messages_dropped,
            self.messages_late,
            self.messages_malformed,
            self.bytes_sent,
            self.commands_resent,
            *(np.percentile(lat, [50, 99]) if lat.size else (float("nan"),) * 2),
        )
        self.phase, self.exit_code = DONE, 0

    # ------------------------------------------------------------------------- helpers
    def _publish(self, kind: str, payload: bytes) -> None:
        self._out.append(Publish(kind, payload))

    def _publish_cmd(self, cmd: CommandMessage) -> PublishCommand:
        action = PublishCommand(cmd, self.wire.encode)
        self._out.append(action)
        return action

    def _log(self, level: int, msg: str, *args) -> None:
        self._out.append(Log(level, msg, args))

    def _next_seq(self) -> int:
        # the node's own counter for commands and queries; the robot core numbers its messages
        self._seq += 1
        return self._seq
