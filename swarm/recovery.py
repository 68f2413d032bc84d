"""Recovery of lost robot-to-robot messages (docs/protocol.md §5.1), pure and seeded.

A robot asks a peer again for each belief (or, for Measurement Aggregation, measurement batch)
its runtime's link model dropped, at once and then with back-off until it is in, and — the safety
net — for a peer's belief it has waited ``recover_poll_s`` for (``RecoveryRequest``; the rule is
``Robot._recovery``). Its runtime fetches it from the
peer's ``History`` of published payloads — a ``get`` on ``gsl/recover/<peer>``, which the peer's
node machine answers as one of its events (over Zenoh in the swarm, over the in-process bus in the
batch runtime, tools/bus.py) — and hands the reply to the core
with the next tick's messages. A peer serves only what it published before the tick the request
was made in, so the answer does not depend on which process stepped first; a peer still on its
way has nothing to give yet, and the robot asks again. A recovery exchange crosses the
same links as every message: ``RecoveryLinks`` draws, for each request in order, whether the
request reached the peer and whether its reply came back, from the requester's own recovery
generator, so both runtimes decide alike and the receive-side draws of ordinary messages are not
shifted.

Only the requester pays for a lost reply it never sees; the bytes counted are the request and,
when the peer answered, its reply, each once (a directed exchange, not a broadcast).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from swarm.linkloss import ReceiverLinks
from swarm.wire import RECOVER_KINDS, LinkLossSpec

HISTORY_ITERATIONS = 16  # a robot keeps this many iterations of its own shares to serve


@dataclass(frozen=True)
class RecoveryRequest:
    """Ask ``peer`` for its ``kind`` message of iteration ``iteration`` again."""

    peer: int
    kind: str
    iteration: int


def recovery_rng(seed: int, robot: int) -> np.random.Generator:
    """Robot ``robot``'s recovery generator for trial ``seed``: child (3, robot) of the trial's
    SeedSequence (after the link stream's (2, robot); docs/architecture.md, seeds)."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(3, int(robot))))


class History:
    """The payloads a robot published, by kind and iteration (the latest one of each, with the
    simulated time it was published at), for ``HISTORY_ITERATIONS`` iterations back. Only its
    robot's node machine reads and writes it, on the machine's own loop (a peer's query is an event
    of that loop), so it holds no lock."""

    def __init__(self, iterations: int = HISTORY_ITERATIONS):
        self.iterations = int(iterations)
        self._store: dict[str, OrderedDict[int, tuple[float, bytes]]] = {k: OrderedDict() for k in RECOVER_KINDS}

    def record(self, kind: str, iteration: int, t_sim: float, payload: bytes) -> None:
        if kind not in self._store:
            return  # states and commands are not served again: a newer one supersedes them
        store = self._store[kind]
        store.pop(iteration, None)
        store[iteration] = (float(t_sim), payload)
        while len(store) > self.iterations:
            store.popitem(last=False)

    def lookup(self, kind: str, iteration: int, before_s: float, or_later: bool = False) -> bytes | None:
        """The payload of (kind, iteration) published before simulated time ``before_s``; with
        ``or_later``, when that iteration is not kept, the next later one kept (the asker fuses
        what its peers fused whenever it can); None when there is none."""
        store = self._store.get(kind, OrderedDict())
        found = [
            (i, p) for i, (t, p) in store.items() if t < before_s and (i == iteration or (or_later and i > iteration))
        ]
        return min(found)[1] if found else None

    def __len__(self) -> int:
        return sum(len(s) for s in self._store.values())


class RecoveryLinks:
    """The requester's view of the links a recovery exchange crosses, under the same link-loss
    specification as its ordinary messages: the request over requester→peer, the reply over
    peer→requester. Each direction has its own burst state (``ReceiverLinks``), and every draw
    comes from the requester's recovery generator, in request order (the same in both runtimes)."""

    def __init__(self, spec: LinkLossSpec, requester: int, rng: np.random.Generator):
        self.requester = int(requester)
        self._rng = rng
        self.set_spec(spec)

    def set_spec(self, spec: LinkLossSpec) -> None:
        self.spec = spec
        self._links: dict[tuple[int, int], ReceiverLinks] = {}

    def _link(self, sender: int, receiver: int) -> ReceiverLinks:
        link = self._links.get((sender, receiver))
        if link is None:
            link = self._links[(sender, receiver)] = ReceiverLinks(self.spec, receiver, self._rng)
        return link

    def exchange(self, peer: int, t_sim: float) -> tuple[bool, bool]:
        """(the request reached ``peer``, its reply came back), drawn at simulated time ``t_sim``."""
        asked = self._link(self.requester, int(peer)).delivers(self.requester, t_sim)
        answered = self._link(int(peer), self.requester).delivers(int(peer), t_sim)  # drawn either way
        return asked, asked and answered
