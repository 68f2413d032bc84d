"""Faults during a mission: the world pauses, the world is killed and restarted from its
checkpoint, garbage arrives on every key robots and the world listen to. In lockstep none may
change the result: the record equals the batch runtime's."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys

import msgpack
import pytest
from swarm_helpers import VOLATILE, wait_gone

from tools.batch import run_mission
from tools.mission import MissionConfig, build_world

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
        run.wait_for_line(r"no clock from the world for \d+ s", 60)  # the robots notice, and wait
    finally:
        os.kill(pids["world"], signal.SIGCONT)
    run.wait_for_line(r"the world is back", 60)
    rc, record = run.finish(timeout_s=240)
    assert rc == 0, "\n".join(run.lines[-40:])
    assert same(record, batch_record(warm_cache))
    assert wait_gone(pids.values()) == []


# ARGS end at 40 s without a declaration; this seed declares at 67.4 s (337 ticks)
RESTART_ARGS = ("--map", "office", "--seed", "5", "--max-time-s", "80")


def test_a_killed_world_restarts_from_its_checkpoint_and_the_mission_is_unchanged(swarm, warm_cache):
    """SIGKILL the world mid-mission: swarm-up restarts it from its checkpoint, the robots wait for
    it, re-send the commands it lost, and the mission ends with a declaration and the batch
    runtime's record."""
    run = swarm(*RESTART_ARGS, "--world-restarts", "1")
    pids = run.child_pids()
    checkpoint = run.wait_for_line(r"swarm-up: world checkpoint (\S+) \(every tick\)", 30).group(1)
    run.wait_for_line(r"iteration 1 at", 180)
    os.kill(pids["world"], signal.SIGKILL)
    world2 = int(
        run.wait_for_line(r"restarting the world from \S+ \(restart 1 of 1\): world \(pid (\d+)\)", 60).group(1)
    )
    try:
        run.wait_for_line(r"world \(pid \d+\) died with signal SIGKILL", 5)
        run.wait_for_line(r"mission resumes at tick \d+", 60)
        rc, record = run.finish(timeout_s=240)
    finally:
        gone = wait_gone([*pids.values(), world2])
    assert rc == 0, "\n".join(run.lines[-40:])
    batch, _ = run_mission(MissionConfig(map="office", seed=5, max_time_s=80.0), cache_dir=warm_cache)
    assert record["declared"] and batch["declared"]
    assert same(record, batch)
    assert os.path.isfile(checkpoint)
    assert not any(re.search(r"giving up|no clock from the world for 30 s|exit code 3", line) for line in run.lines)
    assert gone == []


def _checkpoint_of(tmp_path, cache_dir, seed=3):
    """A real checkpoint of the office mission of ``ARGS`` at tick 0, written by the world's state
    machine without a session: every robot says hello, and tick 0 begins with its checkpoint."""
    import numpy as np

    from swarm.lockstep import max_steps
    from swarm.wire import CommandMessage, Wire
    from world.node import CommandIn, Start, WorldMachine, checkpoint_mission

    config = MissionConfig(map="office", seed=seed, max_time_s=40.0)
    spec, world = build_world(config, cache_dir)
    steps = max_steps(config.max_time_s, config.control_period_s)
    path = tmp_path / "world.ckpt"
    wire = Wire(None)
    machine = WorldMachine(
        world,
        wire,
        config.robots,
        config.control_period_s,
        steps,
        checkpoint=path,
        mission=checkpoint_mission(spec.name, spec.content_hash(), seed, config.robots, config.control_period_s, steps),
    )
    machine.handle(Start())
    hellos = [CommandMessage(r, 1, 0.0, -1, np.zeros(2), "searching") for r in range(config.robots)]
    machine.handle(*(CommandIn(wire.keys.cmd(r), wire.encode(h)) for r, h in enumerate(hellos)))  # tick 0 begins
    machine.close()
    return path


def test_a_missing_corrupt_or_foreign_checkpoint_exits_2_naming_the_file(tmp_path, warm_cache):
    good = _checkpoint_of(tmp_path, warm_cache)
    corrupt = tmp_path / "corrupt.ckpt"
    corrupt.write_bytes(good.read_bytes()[:1000])
    cases = [
        (tmp_path / "absent.ckpt", ARGS, "no such file"),
        (corrupt, ARGS, "not a readable checkpoint"),
        (good, ("--map", "office", "--seed", "4", "--max-time-s", "40"), "seed"),
        (good, ("--map", "office", "--seed", "3", "--max-time-s", "40", "--robots", "4"), "robots"),
        (good, ("--map", "wind_tunnel", "--seed", "3", "--max-time-s", "40"), "map"),
    ]
    env = dict(os.environ, GSL_SWARM_CACHE=str(warm_cache))
    for path, args, what in cases:
        p = subprocess.run(
            [
                sys.executable,
                "-m",
                "tools.swarm_cli",
                "world",
                *args,
                "--resume",
                str(path),
                "--mode",
                "peer",
                "--listen",
                "tcp/127.0.0.1:0",
            ],
            capture_output=True,
            text=True,
            env=env,
            timeout=120,
            check=False,
        )
        errors = [line for line in p.stderr.splitlines() if line.startswith("swarm-world:")]
        assert p.returncode == 2, p.stderr
        assert len(errors) == 1 and str(path) in errors[0] and what in errors[0], p.stderr


GARBAGE = [
    b"",
    b"\x00\xff garbage",
    msgpack.packb({"v": 1, "type": "belief", "sender": 1}),
    msgpack.packb({"v": 99, "type": "cmd", "sender": 2, "seq": 1, "stamp_ns": 0, "t_sim": 0.0}),
    msgpack.packb([1, 2, 3]),
    b"\x92" * 1000,
]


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
