"""Faults during a mission: the world pauses, garbage arrives on every key robots and the world
listen to. In lockstep neither may change the result: the record equals the batch runtime's."""

from __future__ import annotations

import os
import re
import signal

import msgpack
import pytest

from swarm_helpers import VOLATILE, wait_gone
from tools.batch import MissionConfig, run_mission

pytestmark = pytest.mark.zenoh

ARGS = ("--map", "office", "--seed", "3", "--max-time-s", "40")


def batch_record(cache_dir):
    record, _ = run_mission(MissionConfig(map="office", seed=3, max_time_s=40.0), cache_dir=cache_dir)
    return record


def same(a: dict, b: dict, also=()) -> bool:
    skip = set(VOLATILE) | set(also)
    return {k: v for k, v in a.items() if k not in skip} == {k: v for k, v in b.items() if k not in skip}


def test_a_paused_world_resumes_and_the_mission_is_unchanged(swarm, warm_cache):
    run = swarm(*ARGS)
    pids = run.child_pids()
    run.wait_for_line(r"iteration 1 at", 180)
    os.kill(pids["world"], signal.SIGSTOP)
    try:
        run.wait_for_line(r"no clock from the world for \d+ s", 60)   # the robots notice, and wait
    finally:
        os.kill(pids["world"], signal.SIGCONT)
    run.wait_for_line(r"the world is back", 60)
    rc, record = run.finish(timeout_s=240)
    assert rc == 0, "\n".join(run.lines[-40:])
    assert same(record, batch_record(warm_cache))
    assert wait_gone(pids.values()) == []


GARBAGE = [b"", b"\x00\xff garbage", msgpack.packb({"v": 1, "type": "belief", "sender": 1}),
           msgpack.packb({"v": 99, "type": "cmd", "sender": 2, "seq": 1, "stamp_ns": 0, "t_sim": 0.0}),
           msgpack.packb([1, 2, 3]), b"\x92" * 1000]


def test_garbage_on_every_key_is_counted_and_changes_nothing(swarm, warm_cache):
    import zenoh

    from swarm.transport import ZenohSettings, open_session

    run = swarm(*ARGS)
    pids = run.child_pids()
    endpoints = re.findall(r"=(tcp/[\d.:]+)", run.wait_for_line(r"swarm-up: endpoints (.*)", 30).group(1))
    run.wait_for_line(r"mission running", 180)
    keys = ["gsl/belief/1", "gsl/meas/2", "gsl/state/0", "gsl/robot/1/cmd", "gsl/world/clock", "gsl/report/2"]
    refused = 0
    with open_session(ZenohSettings(mode="peer", connect=tuple(endpoints)), what="garbage") as session:
        for key in keys:
            pub = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
            for g in GARBAGE:
                pub.put(g)
            pub.undeclare()
        for g in GARBAGE[1:]:
            for reply in session.get("gsl/world/sense/0", payload=g, timeout=10.0):
                refused += reply.err is not None
    rc, record = run.finish(timeout_s=240)
    assert rc == 0, "\n".join(run.lines[-40:])
    assert refused == len(GARBAGE) - 1, "the world must refuse every malformed sensor query with an error reply"
    assert record["messages_malformed"] > 0
    assert same(record, batch_record(warm_cache), also=("messages_malformed",))
    assert any("dropped malformed message" in line for line in run.lines)
    assert wait_gone(pids.values()) == []
