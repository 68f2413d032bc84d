"""A robot as its own process on Zenoh: the thin adapter that runs a ``RobotMachine``.

It declares the subscribers (peers' belief / state / meas, the clock, the world's result, the
link-loss specification, liveliness with history), the publishers and the liveliness token, and
queries the link-loss tool once. Callbacks only append events to a queue (peer payloads bounded:
``QUEUE_LIMIT`` undecoded ones, counting those the machine holds; overflow is counted), so a slow
step never stalls the session's receive path; a peer's query on this robot's ``gsl/recover/<id>``
is queued too, with the Zenoh query as its ticket, and answered from the loop when the machine
returns its ``RecoverReply``. The loop hands the queued events to the machine — or, when none came
by the machine's ``wake_at``, tells it that time passed — and carries out its actions:
publications, log lines, replies, sensor queries (a ``get`` on ``gsl/world/sense/<id>``) and
recovery queries (a ``get`` on a peer's ``gsl/recover/<id>``). A ``get`` runs on a thread of its
own that only queues its replies and its end as events, so the loop never blocks on a peer that
may be asking this robot at the same time. Everything the robot decides is in
swarm/node/machine.py; nothing of it runs on Zenoh's threads.
"""

from __future__ import annotations

import collections
import logging
import threading
import time

import zenoh

from swarm.linkloss import ReceiverLinks
from swarm.node.driver import DriverRobotMachine, DriverSample, Leave
from swarm.node.machine import (
    Action,
    AliveChange,
    ClockSample,
    Event,
    LinkLossSample,
    Log,
    NodeTimeouts,
    PeerSample,
    Publish,
    PublishCommand,
    Query,
    QueryDone,
    Recover,
    Recovered,
    RecoverQuery,
    RecoverReply,
    ResultSeen,
    RobotMachine,
    SenseFailed,
    SenseReplied,
    Start,
)
from swarm.robot import Robot
from swarm.transport import wait_for_events
from swarm.wire import Wire

_TIMEOUTS = NodeTimeouts()


class _TeamCallbacks:
    """The callbacks of the samples every robot takes whole — the clock, the link-loss tool, the
    result, liveliness — each queued as one event by ``_push`` (a robot's own queue, or every
    queue of a host's robots)."""

    def _push(self, event: Event) -> None:
        raise NotImplementedError

    def _on_clock(self, sample) -> None:
        self._push(ClockSample(sample.payload.to_bytes()))

    def _on_linkloss(self, sample) -> None:
        self._push(LinkLossSample(sample.payload.to_bytes()))

    def _on_result(self, sample) -> None:
        self._push(ResultSeen())

    def _on_alive(self, sample) -> None:
        self._push(AliveChange(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))


class RobotNode(_TeamCallbacks):
    """Runs one ``Robot`` over an open Zenoh session until the world ends the mission."""

    QUEUE_LIMIT = RobotMachine.QUEUE_LIMIT

    def __init__(
        self,
        robot: Robot,
        wire: Wire,
        session: zenoh.Session,
        timeouts: NodeTimeouts = _TIMEOUTS,
        links: ReceiverLinks | None = None,
        log: logging.Logger | None = None,
        machine: RobotMachine | None = None,
        cv: threading.Condition | None = None,
    ):
        # the lockstep machine on the world's clock, or the one given (a DriverRobotMachine:
        # the body is its driver's, swarm/node/driver.py)
        self.machine = machine if machine is not None else RobotMachine(robot, wire, timeouts, links)
        self.id = robot.id
        self.keys = wire.keys
        self.session = session
        self.log = log or logging.getLogger(f"gsl.robot.{self.id}")
        self.queue_overflows = 0  # peer payloads the callbacks had no room for
        self._cv = cv if cv is not None else threading.Condition()  # a RobotHost's, shared by its robots
        self._events: collections.deque[Event] = collections.deque()
        self._queued_peers = 0
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._token = None  # the liveliness token, while the robot is in the team

    @property
    def seed(self) -> int:
        """Trial seed, for a link model that arrives from the tool."""
        return self.machine.seed

    @seed.setter
    def seed(self, value: int) -> None:
        self.machine.seed = value

    # ------------------------------------------------------------------ callbacks (O(1))
    def _push(self, event: Event) -> None:
        with self._cv:
            self._events.append(event)
            self._cv.notify_all()

    def _on_peer(self, sample) -> None:
        key = str(sample.key_expr)
        if self.keys.robot_id(key) == self.id:
            return
        self._queue_peer(key, sample.payload.to_bytes(), time.time_ns())

    def _queue_peer(self, key: str, payload: bytes, recv_ns: int) -> None:
        with self._cv:
            if self._queued_peers + self.machine.backlog >= self.QUEUE_LIMIT:
                self.queue_overflows += 1
                return
            self._queued_peers += 1
            self._events.append(PeerSample(key, payload, recv_ns))
            self._cv.notify_all()

    def _on_driver(self, sample) -> None:
        self._push(DriverSample(str(sample.key_expr), sample.payload.to_bytes()))

    def _on_recover(self, query) -> None:
        self._push(RecoverQuery(query.payload.to_bytes() if query.payload is not None else b"", ticket=query))

    # ----------------------------------------------------------------------- main loop
    def run(self) -> int:
        """Fly the mission; returns the process exit code (0: the world ended the mission)."""
        handles = self.open()
        try:
            self.pump(Start())
            while self.machine.exit_code is None:
                self._carry_out(self.machine.handle(*self._wait_events(self.machine.wake_at)))
            return self.machine.exit_code
        finally:
            self.close(handles)

    def open(self, subscribe: bool = True) -> list:
        """Declare the subscribers (``subscribe``: False when a ``RobotHost`` holds them for its
        robots), publishers, queryable and token, and ask for the link-loss tool's specification;
        the handles ``close`` undeclares."""
        s, k = self.session, self.keys
        subs = declare_shared_subscribers(s, k, self) if subscribe else []
        kinds = ["belief", "meas", "state", "relay", "cmd", "report"]
        if isinstance(self.machine, DriverRobotMachine):  # its driver's keys: odom, gas, wind in; drive out
            subs += [
                s.declare_subscriber(getattr(k, kind)(self.id), self._on_driver) for kind in ("odom", "gas", "wind")
            ]
            kinds.append("drive")
        block = zenoh.CongestionControl.BLOCK
        self._pubs = {
            kind: s.declare_publisher(getattr(k, kind)(self.id), congestion_control=block, express=True)
            for kind in kinds
        }
        subs.append(s.declare_queryable(k.recover(self.id), self._on_recover))
        self._token = s.liveliness().declare_token(k.alive(self.id))
        for reply in s.get(k.linkloss, timeout=1.0):  # a link-loss tool that started first
            if reply.ok is not None:
                self._push(LinkLossSample(reply.ok.payload.to_bytes()))
        return subs

    def close(self, handles: list) -> None:
        if self._token is not None:
            self._token.undeclare()
            self._token = None
        for handle in handles:
            handle.undeclare()

    def pump(self, *extra: Event) -> None:
        """Hand the machine what is queued (and ``extra``), carry out its actions."""
        self._carry_out(self.machine.handle(*self._take_events(), *extra))

    @property
    def queued(self) -> bool:
        return bool(self._events)

    def _take_events(self) -> list[Event]:
        with self._cv:
            events = list(self._events)
            self._events.clear()
            self._queued_peers = 0
        return events

    def _wait_events(self, wake_at: float | None) -> list[Event]:
        """The queued events, waiting for one at most until ``wake_at`` (monotonic)."""
        with self._cv:
            wait_for_events(self._cv, lambda: bool(self._events), wake_at)
        return self._take_events()

    def _carry_out(self, actions: list[Action]) -> None:
        for action in actions:
            if isinstance(action, Publish):
                self._pubs[action.kind].put(action.payload)
            elif isinstance(action, PublishCommand):
                self._pubs["cmd"].put(action.payload)
            elif isinstance(action, Log):
                self.log.log(action.level, action.msg, *action.args)
            elif isinstance(action, Leave) and self._token is not None:
                self._token.undeclare()  # out of the team: the peers' liveliness shows it gone
                self._token = None
            elif isinstance(action, RecoverReply):
                query = action.ticket
                with query:  # answered, then dropped: the asker's get ends
                    if action.payload is None:
                        query.reply_err("not kept, or not a recovery request")
                    else:
                        query.reply(query.key_expr, action.payload)
            elif isinstance(action, Query):
                self._in_background(self._query, action)
            elif isinstance(action, Recover):
                self._in_background(self._recover, action)

    def _in_background(self, run, action) -> None:
        threading.Thread(target=run, args=(action,), name=f"gsl-robot{self.id}-get", daemon=True).start()

    def _recover(self, r: Recover) -> None:
        """A recovery query to its end (milliseconds: the peer answers from memory), on its own
        thread: the first good reply, or None, goes to the machine as ``Recovered``."""
        payload = None
        for reply in self.session.get(r.key, payload=r.payload, timeout=r.timeout_s):
            if reply.ok is not None and payload is None:
                payload = reply.ok.payload.to_bytes()
        self._push(Recovered(r.query, payload))

    def _query(self, q: Query) -> None:
        """A sensor query to its end, on its own thread: each reply, then the end, go to the
        machine as events (it ignores those of a query it no longer waits for)."""
        for reply in self.session.get(q.key, payload=q.payload, timeout=q.timeout_s):
            self._push(
                SenseReplied(q.query, reply.ok.payload.to_bytes())
                if reply.ok is not None
                else SenseFailed(q.query, reply.err.payload.to_string())
            )
        self._push(QueryDone(q.query))


def declare_shared_subscribers(s: zenoh.Session, k, to) -> list:
    """The subscribers every robot has — peers' shares and states, relays, the clock, the result,
    the link-loss tool, liveliness — calling ``to``'s callbacks (a ``RobotNode``, or a ``RobotHost``
    that hands each sample to its robots)."""
    return [
        s.declare_subscriber(k.belief("*"), to._on_peer),
        s.declare_subscriber(k.state("*"), to._on_peer),
        s.declare_subscriber(k.meas("*"), to._on_peer),
        s.declare_subscriber(k.relay("*"), to._on_peer),
        s.declare_subscriber(k.clock, to._on_clock),
        s.declare_subscriber(k.world_result, to._on_result),
        s.declare_subscriber(k.linkloss, to._on_linkloss),
        s.liveliness().declare_subscriber(k.alive("*"), to._on_alive, history=True),
    ]


class RobotHost(_TeamCallbacks):
    """Several robots in one process (``swarm-robot --id A-B``, ``swarm-up --robots-per-process K``):
    each robot keeps its own ``RobotNode`` — subscribers, publishers, token, machine — on one shared
    Zenoh session, and one loop serves them all: it sleeps until any robot has an event or the
    earliest ``wake_at``, then hands each robot with events (or due) its events. A tick then wakes
    one process per K robots instead of K, which is what a lockstep team on few cores pays for
    (docs/benchmarks-big-teams.md). Robots in one host share the process's fate: a crash or a
    SIGKILL takes them all."""

    def __init__(self, nodes: list[RobotNode], cv: threading.Condition):
        if any(n._cv is not cv for n in nodes):
            raise ValueError("the robots of a host share its condition")
        self.nodes, self._cv = nodes, cv
        self.keys = nodes[0].keys

    # one subscriber of each kind for the host, each sample's bytes handed to every robot (the same
    # object: a wire that remembers its decodes, swarm.wire.SharedDecodes, decodes it once)
    def _on_peer(self, sample) -> None:
        key, payload, t_ns = str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()
        sender = self.keys.robot_id(key)
        for n in self.nodes:
            if sender != n.id:
                n._queue_peer(key, payload, t_ns)

    def _push(self, event: Event) -> None:
        """An event every robot of the host takes."""
        with self._cv:
            for n in self.nodes:
                n._events.append(event)
            self._cv.notify_all()

    def run(self) -> int:
        """Fly the mission for every robot; the process exit code (the first non-zero robot's, else 0)."""
        shared = declare_shared_subscribers(self.nodes[0].session, self.keys, self)
        handles = [n.open(subscribe=False) for n in self.nodes]
        try:
            for n in self.nodes:
                n.pump(Start())
            active = [n for n in self.nodes if n.machine.exit_code is None]
            while active:
                wakes = [w for w in (n.machine.wake_at for n in active) if w is not None]
                with self._cv:
                    wait_for_events(self._cv, lambda: any(n.queued for n in active), min(wakes, default=None))
                now = time.monotonic()
                for n in active:
                    wake = n.machine.wake_at
                    if n.queued or (wake is not None and wake <= now):
                        n.pump()
                active = [n for n in active if n.machine.exit_code is None]
            codes = [n.machine.exit_code for n in self.nodes]
            return next((c for c in codes if c), 0)
        finally:
            for n, h in zip(self.nodes, handles, strict=True):
                n.close(h)
            for sub in shared:
                sub.undeclare()
