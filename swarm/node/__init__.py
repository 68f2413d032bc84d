"""The robot node: its state machine without I/O (``machine``: ``RobotMachine``, its events and
actions) and the thin Zenoh adapter that runs it (``adapter``: ``RobotNode``).

The adapter, and with it zenoh, is imported on first use of ``RobotNode``, so that the machine
can be used (and tested) without zenoh."""

from __future__ import annotations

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
    TickPassed,
    WorldLost,
)

__all__ = [
    "Action",
    "AliveChange",
    "ClockSample",
    "Event",
    "LinkLossSample",
    "Log",
    "NodeTimeouts",
    "PeerSample",
    "Publish",
    "PublishCommand",
    "Query",
    "QueryDone",
    "Recover",
    "RecoverQuery",
    "RecoverReply",
    "Recovered",
    "ResultSeen",
    "RobotHost",
    "RobotMachine",
    "RobotNode",
    "SenseFailed",
    "SenseReplied",
    "Start",
    "TickPassed",
    "WorldLost",
]


def __getattr__(name: str):
    if name in ("RobotNode", "RobotHost"):
        from swarm.node import adapter

        return getattr(adapter, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
