"""The in-process transport: a bus with Zenoh's shape — put / subscribe on the protocol's keys, get
on queryables, liveliness tokens — and the ports that run the world's and the robots' node machines
(world/node/machine.py, swarm/node/machine.py) on it in one process, with one simulated clock.

This is how the batch runtime (tools/batch.py) flies a mission: the very machines the swarm's
processes run, with the same keys, payloads and query paths (sensor queries on
``gsl/world/sense/<id>``, recovery requests on ``gsl/recover/<id>``), so delivery, the lockstep
barrier, recovery and the record are written once, in the machines. A port does what a Zenoh
adapter does (``*/node/adapter.py``): the bus's callbacks only queue events for its machine; the
scheduler hands a port its queued events (or, once its ``wake_at`` is due, none: time passed) and
the port carries out the actions the machine returns. Every message is encoded by its sender, and
every message between robots (belief, meas, state, a recovery reply) is decoded by its receivers
through the wire codec, as on the network — a belief's decoding is its quantization; a payload
that reaches several receivers is decoded once and the message shared (``SharedDecodes``), as the
batch runtime always did, since a decoded message is never changed by its receiver. The world's
clock and the robots' commands hold only exact values (float64 readings and commands, integers,
strings), so their decoding would give back the sender's message: the bus hands the receivers that
message (``ClockSample.message``, ``CommandIn.message``) and neither encodes nor decodes them,
which would otherwise be most of the bus's cost (docs/benchmarks-batch-runtime.md); a transport
that sends bytes encodes them (``PublishClock.payload``, ``PublishCommand.payload``).

Order (docs/protocol.md §5): the scheduler turns the world, then the robots by id, again and again
while any port has events or is due; the bus delivers in publication order. Which robot steps a
tick first changes nothing: a robot delivers in tick k exactly its peers' messages of tick k − 1
(the clock's ``expect``), in (sender, seq) order through its own link model, and a peer serves a
recovery request only with what it published before the request's tick. Simulated wall time moves
only when no port has anything to do (the end of the mission: the world's result, the robots
leaving), so no wait of the protocol ever runs out during the ticks.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable

from swarm.node.machine import (
    AliveChange,
    ClockSample,
    Log,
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
from world.node.machine import (
    CommandIn,
    PublishClock,
    PublishResult,
    Refuse,
    Reply,
    ReportIn,
    SenseQuery,
    TokenChanged,
    WorldMachine,
)
from world.node.machine import Start as WorldStart

Deliver = Callable[[str, object], None]  # bytes; the clock's and a command's message itself
Answer = Callable[[bytes | None], None]  # a reply payload, or None for an error reply


def _matches(pattern: tuple[str, ...], key: tuple[str, ...]) -> bool:
    """Zenoh's ``*``: exactly one chunk (the protocol uses no ``**`` but ``everything``)."""
    if pattern[-1:] == ("**",):
        return key[: len(pattern) - 1] == pattern[:-1]
    return len(pattern) == len(key) and all(p == "*" or p == k for p, k in zip(pattern, key, strict=True))


class Bus:
    """Publish / subscribe, get / queryable and liveliness tokens on key expressions, in memory.
    Callbacks run at once, in declaration order; they only queue (the ports' rule)."""

    def __init__(self) -> None:
        self._subs: list[tuple[tuple[str, ...], Deliver]] = []
        self._routes: dict[str, list[Deliver]] = {}  # key -> its subscribers, looked up once
        self._queryables: list[tuple[tuple[str, ...], Callable[[str, bytes, Answer], None]]] = []
        self._tokens: set[str] = set()
        self._token_subs: list[tuple[tuple[str, ...], Callable[[str, bool], None]]] = []

    def subscribe(self, pattern: str, deliver: Deliver) -> None:
        self._subs.append((tuple(pattern.split("/")), deliver))
        self._routes.clear()

    def put(self, key: str, payload: object) -> None:
        """Deliver ``payload`` — bytes, or on the clock and command keys the message itself — to
        every subscriber of ``key``, in declaration order."""
        route = self._routes.get(key)
        if route is None:
            parts = tuple(key.split("/"))
            route = self._routes[key] = [d for p, d in self._subs if _matches(p, parts)]
        for deliver in route:
            deliver(key, payload)

    def declare_queryable(self, pattern: str, on_query: Callable[[str, bytes, Answer], None]) -> None:
        self._queryables.append((tuple(pattern.split("/")), on_query))

    def get(self, key: str, payload: bytes, answer: Answer) -> None:
        """Ask the queryable of ``key``; ``answer`` is called once, with its reply (or None: an
        error reply, or no queryable there), whenever the queryable's owner answers."""
        parts = tuple(key.split("/"))
        for pattern, on_query in self._queryables:
            if _matches(pattern, parts):
                on_query(key, payload, answer)
                return
        answer(None)

    def declare_token(self, key: str, present: bool = True) -> None:
        """A liveliness token appears (``present``) or is withdrawn."""
        if (key in self._tokens) == present:
            return
        (self._tokens.add if present else self._tokens.discard)(key)
        parts = tuple(key.split("/"))
        for pattern, on_change in self._token_subs:
            if _matches(pattern, parts):
                on_change(key, present)

    def subscribe_liveliness(self, pattern: str, on_change: Callable[[str, bool], None]) -> None:
        """With history: the tokens present now are announced at once."""
        parts = tuple(pattern.split("/"))
        self._token_subs.append((parts, on_change))
        for key in sorted(self._tokens):
            if _matches(parts, tuple(key.split("/"))):
                on_change(key, True)


class SimClock:
    """The one monotonic clock of every machine on the bus (seconds); it moves only when the
    scheduler says so."""

    def __init__(self, t: float = 0.0):
        self.t = float(t)

    def __call__(self) -> float:
        return self.t


class RobotPort:
    """Runs a ``RobotMachine`` on the bus, as swarm/node/adapter.py runs it on Zenoh."""

    def __init__(self, machine: RobotMachine, bus: Bus, log: logging.Logger | None = None):
        self.machine, self.bus = machine, bus
        self.id, k = machine.id, machine.keys
        self.events: deque = deque()
        self.log = log or logging.getLogger(f"gsl.bus.robot{self.id}")
        self._keys = {kind: getattr(k, kind)(self.id) for kind in ("belief", "meas", "state", "relay", "cmd", "report")}
        self._own = set(self._keys.values())
        self._alive = k.alive(self.id)
        peer = self._on_peer
        for pattern in (k.belief("*"), k.state("*"), k.meas("*"), k.relay("*")):
            bus.subscribe(pattern, peer)
        bus.subscribe(k.clock, lambda key, clock: self.events.append(ClockSample(b"", clock)))
        bus.subscribe(k.world_result, lambda key, p: self.events.append(ResultSeen()))
        bus.declare_queryable(k.recover(self.id), self._on_recover)
        bus.subscribe_liveliness(k.alive("*"), lambda key, present: self.events.append(AliveChange(key, present)))

    def _on_peer(self, key: str, payload: bytes) -> None:
        if key not in self._own:  # Zenoh delivers a robot its own publications; the machine skips them
            self.events.append(PeerSample(key, payload, time.time_ns()))

    def _on_recover(self, key: str, payload: bytes, answer: Answer) -> None:
        self.events.append(RecoverQuery(payload, ticket=answer))

    def start(self) -> None:
        self.bus.declare_token(self._alive)
        self.events.append(Start())

    @property
    def wake_at(self) -> float | None:
        return None if self.machine.exit_code is not None else self.machine.wake_at

    def turn(self) -> None:
        events, self.events = tuple(self.events), deque()
        for action in self.machine.handle(*events):
            if isinstance(action, Publish):
                self.bus.put(self._keys[action.kind], action.payload)
            elif isinstance(action, PublishCommand):
                self.bus.put(self._keys["cmd"], action.message)  # the world takes the message itself
            elif isinstance(action, RecoverReply):
                action.ticket(action.payload)
            elif isinstance(action, Recover):
                q = action.query
                self.bus.get(action.key, action.payload, lambda p, q=q: self.events.append(Recovered(q, p)))
            elif isinstance(action, Query):
                self.bus.get(action.key, action.payload, lambda p, q=action.query: self._sensed(q, p))
            elif isinstance(action, Log) and self.log.isEnabledFor(action.level):
                self.log.log(action.level, action.msg, *action.args)
        if self.machine.exit_code is not None:
            self.bus.declare_token(self._alive, False)  # the process ends: its token goes

    def _sensed(self, query: int, payload: bytes | None) -> None:
        self.events.append(SenseReplied(query, payload) if payload is not None else SenseFailed(query, "refused"))
        self.events.append(QueryDone(query))


class WorldPort:
    """Runs a ``WorldMachine`` on the bus, as world/node/adapter.py runs it on Zenoh."""

    def __init__(self, machine: WorldMachine, bus: Bus):
        self.machine, self.bus = machine, bus
        k = machine.keys
        self._clock_key, self._result_key = k.clock, k.world_result
        self.events: deque = deque()
        bus.subscribe(k.cmd("*"), lambda key, cmd: self.events.append(CommandIn(key, b"", cmd)))
        bus.subscribe(k.report("*"), lambda key, p: self.events.append(ReportIn(key, p)))
        bus.declare_queryable(k.sense("*"), lambda key, p, answer: self.events.append(SenseQuery(key, p, answer)))
        bus.subscribe_liveliness(k.alive("*"), lambda key, present: self.events.append(TokenChanged(key, present)))

    def start(self) -> None:
        self.events.append(WorldStart())

    @property
    def wake_at(self) -> float | None:
        return None if self.machine.outcome is not None else self.machine.wake_at

    def turn(self) -> None:
        events, self.events = tuple(self.events), deque()
        for action in self.machine.handle(*events):
            if isinstance(action, PublishClock):
                self.bus.put(self._clock_key, action.message)  # the robots take the message itself
            elif isinstance(action, PublishResult):
                self.bus.put(self._result_key, action.payload)
            elif isinstance(action, Reply):
                action.ticket(action.payload)
            elif isinstance(action, Refuse):
                action.ticket(None)


class Stalled(RuntimeError):
    """No machine on the bus has anything to do, and none waits for time to pass."""


def run_on_bus(world: WorldPort, robots: list[RobotPort], clock: SimClock) -> None:
    """Turn the ports until the world's mission is over and every robot has finished. Simulated
    time moves to the earliest ``wake_at`` only when no port has events or is due."""
    ports = [world, *robots]
    for port in ports:
        port.start()
    while world.machine.outcome is None or any(r.machine.exit_code is None for r in robots):
        busy = False
        for port in ports:
            if port.events:
                port.turn()
                busy = True
            else:
                wake = port.wake_at
                if wake is not None and wake <= clock.t:
                    port.turn()
                    busy = True
        if busy:
            continue
        wakes = [w for w in (p.wake_at for p in ports) if w is not None]
        if not wakes:
            raise Stalled("every machine waits for an event that no one will send")
        clock.t = max(clock.t, min(wakes))
