"""The lockstep rules both runtimes follow: how a sensing becomes the robot's observation, in
which order and through which link model a robot's messages are delivered, how bytes are counted,
what status a command carries and how many ticks a mission has.

The batch runtime (tools/batch.py) and the Zenoh robot node (swarm/node/) call these functions
instead of each writing them, so for the same seed the two records are identical
(docs/architecture.md, the two runtimes)."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import replace
from typing import Protocol

import numpy as np

from swarm.linkloss import ReceiverLinks
from swarm.recovery import History, RecoveryLinks, RecoveryRequest
from swarm.robot import DECLARED, Observation, Robot
from swarm.wire import BeliefMessage, MeasurementsMessage, Message, ProtocolError, RecoverRequest, Wire

SHARED_KINDS = {BeliefMessage: "belief", MeasurementsMessage: "meas"}


class Reading(Protocol):
    """A sensing as either runtime has it: the world's ``Sensing`` (``t_s``) in memory, a
    ``SenseReply`` (``t_sim``) on the wire; both carry the pose and the samples, and the world's
    wind at each sample as ``wind_mps`` (K, 2) m/s — all NaN from a sender without it. The wind is
    read with ``getattr`` (None when a reading lacks the attribute), so it is not a member here."""

    @property
    def pose(self) -> np.ndarray: ...

    @property
    def sample_t_s(self) -> np.ndarray: ...

    @property
    def positions_m(self) -> np.ndarray: ...

    @property
    def concentration_ppm(self) -> np.ndarray: ...


def observation(reading: Reading, t_s: float) -> Observation:
    """The robot's observation of one tick: the reading's pose and samples (the wind at them
    included, None when the reading has none) at time ``t_s``."""
    return Observation(
        t_s=t_s,
        pose=reading.pose,
        sample_t_s=reading.sample_t_s,
        positions_m=reading.positions_m,
        concentration_ppm=reading.concentration_ppm,
        wind_mps=getattr(reading, "wind_mps", None),
    )


def deliver(
    messages: Iterable[Message], links: ReceiverLinks | None, hears: Callable[[int], bool] | None = None
) -> tuple[list[Message], list[Message], list[Message]]:
    """The messages a robot takes this tick, in (sender, seq) order, less those of senders out of
    its radio's range (``hears``, swarm.radio: no draw) and those its receive-side link model drops
    (it draws once per message heard, in that order, in both runtimes); returns the delivered
    messages, the dropped ones and the unheard ones."""
    delivered, dropped, unheard = [], [], []
    for msg in sorted(messages, key=lambda m: (m.sender, m.seq)):
        if hears is not None and not hears(msg.sender):
            unheard.append(msg)
            continue
        if links is not None and not links.delivers(msg.sender, msg.t_sim):
            dropped.append(msg)
            continue
        delivered.append(msg)
    return delivered, dropped, unheard


def lost_shares(dropped: list[Message]) -> list[Message]:
    """The dropped messages recovery can fetch again: beliefs and measurement batches (a state
    is superseded by the next one, every 0.5 s)."""
    return [m for m in dropped if type(m) in SHARED_KINDS]


def resolve(
    robot: Robot, delivered: list[Message], recovered: list[Message]
) -> tuple[list[Message], list[Message], list[Message]]:
    """The robot's inbox: the delivered messages with each delta belief rebuilt from the robot's
    reference (docs/protocol.md §4.1), then the recovered ones; the deltas it lacks the reference
    of (lost: recovery asks for them, and the peer serves them whole) and those that do not fit
    (malformed). A stand-in for the core without a method (the node machine's tests) rebuilds
    nothing."""
    method = getattr(robot, "method", None)
    if method is None:
        return [*delivered, *recovered], [], []
    return method.resolve(delivered, recovered)


def whole_payload(wire: Wire, msg: Message, payload: bytes) -> bytes:
    """What recovery serves for a published message: the payload itself, or for a delta belief the
    whole belief of the same message (a peer that lacked the reference can decode that)."""
    if isinstance(msg, BeliefMessage) and msg.delta is not None:
        return wire.encode(replace(msg, ref=-1, delta=None))
    return payload


def mesh_bytes(payload: bytes, team_size: int) -> int:
    """Bytes one publication costs on a full mesh: the payload once for every peer."""
    return len(payload) * (team_size - 1)


def command_status(robot: Robot) -> str:
    """The status a robot's command (and the world's end-of-mission check) carries."""
    return "declared" if robot.phase == DECLARED else "searching"  # wire STATUSES


def max_steps(max_time_s: float, control_period_s: float) -> int:
    """Ticks in a mission of ``max_time_s`` at one command every ``control_period_s``."""
    return math.ceil(max_time_s / control_period_s)


# ---------------------------------------------------------------------------- recovery
def record_share(history: History, msg: Message, payload: bytes) -> None:
    """Keep a published belief or measurement batch to serve again (swarm.recovery)."""
    kind = SHARED_KINDS.get(type(msg))
    if kind is not None:
        history.record(kind, msg.iteration, msg.t_sim, payload)


def request_message(robot: int, n: int, t_sim: float, req: RecoveryRequest) -> RecoverRequest:
    """Robot ``robot``'s ``n``-th recovery request as sent (numbered by the core's count, so its
    bytes are the same in both runtimes)."""
    return RecoverRequest(robot, n, t_sim, req.peer, req.kind, req.iteration)


def serve(history: History, wire: Wire, robot: int, req: RecoverRequest) -> bytes | None:
    """The reply robot ``robot`` gives ``req``, from what it published before the request's tick:
    its belief of the iteration asked or a later one, or its measurement batch of that iteration
    (an empty batch for an iteration it shared a belief in without one); None when it has none."""
    payload = history.lookup(req.kind, req.iteration, req.t_sim, or_later=req.kind == "belief")
    if payload is None and req.kind == "meas" and history.lookup("belief", req.iteration, req.t_sim) is not None:
        empty = MeasurementsMessage(robot, 0, 0.0, req.iteration, np.zeros((0, 2)), np.zeros(0))
        payload = wire.encode(empty)
    return payload


def recovery_plan(
    requests: list[RecoveryRequest], links: RecoveryLinks, t_sim: float, hears: Callable[[int], bool] | None = None
) -> list[tuple[RecoveryRequest, bool, bool]]:
    """(request, it reached the peer, its reply came back) for each request in order: the link
    draws both runtimes make for a step's requests; a peer out of radio range (``hears``, swarm.radio)
    is reached by none (its draws are made all the same, so the sequence stays aligned)."""
    plan = []
    for req in requests:
        asked, answered = links.exchange(req.peer, t_sim)
        if hears is not None and not hears(req.peer):
            asked = answered = False
        plan.append((req, asked, answered))
    return plan


def recovered_message(wire: Wire, req: RecoveryRequest, payload: bytes) -> Message:
    """The peer's message in a recovery reply (decoded as on its own key; ProtocolError if bad)."""
    key = wire.keys.belief(req.peer) if req.kind == "belief" else wire.keys.meas(req.peer)
    msg = wire.decode(key, payload)
    if msg.iteration < req.iteration or (req.kind == "meas" and msg.iteration != req.iteration):
        raise ProtocolError(key, req.peer, f"recovery reply of iteration {msg.iteration}, asked for {req.iteration}")
    return msg
