"""The Zenoh swarm as separate OS processes on loopback (multicast scouting off, explicit
endpoints): batch ≡ swarm, topologies, real time, and how swarm-up handles deaths and signals.

Every process is started by ``swarm-up`` and ended by its PID; waits have deadlines."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from swarm_helpers import VOLATILE, wait_gone

from tools.batch import run_mission
from tools.mission import MissionConfig, apply_overrides, parse_set

pytestmark = pytest.mark.zenoh


def _batch(cache_dir, **kw):
    return run_mission(MissionConfig(**kw), cache_dir=cache_dir)


def _same_record(a: dict, b: dict) -> None:
    a = {k: v for k, v in a.items() if k not in VOLATILE}
    b = {k: v for k, v in b.items() if k not in VOLATILE}
    assert a == b


@pytest.mark.parametrize("method", ["belief-sharing", "measurement-aggregation"])
def test_swarm_equals_batch_for_the_same_seed(swarm, wind_cache_dir, method):
    """docs/architecture.md, lockstep protocol: lossless links and the lockstep clock give the same
    record and trajectories. Belief Sharing flies with the upwind probe (``robot.probe_upwind_m``,
    docs/mismatch.md §10; the team converges, probes once, then declares): the robots agree on the
    probe and its robot over Zenoh as in one process. (Its defaults are the lossy, radio, liar and
    router tests' below.)"""
    # Measurement Aggregation uncalibrated flies the whole 900 s budget: 150 s of it hold several
    # of its iterations (pooled batches, shared allocations) at a tenth of the test's time
    limit = 900.0 if method == "belief-sharing" else 150.0
    sets = ["robot.probe_upwind_m=1.0"] if method == "belief-sharing" else []
    kw = dict(map="wind_tunnel", robots=3, method=method, sensors="uncalibrated", seed=0, max_time_s=limit)
    args = ["--map", "wind_tunnel", "--robots", "3", "--method", method, "--seed", "0", "--max-time-s", str(limit)]
    run = swarm(*args, *[a for kv in sets for a in ("--set", kv)])
    pids = run.child_pids()
    rc, record = run.finish(timeout_s=240)
    assert rc == 0, "\n".join(run.lines[-40:])
    assert wait_gone(pids.values()) == []
    batch_record, mission = run_mission(apply_overrides(MissionConfig(**kw), parse_set(sets)), cache_dir=wind_cache_dir)
    if sets:
        assert [len(r.method._probed) for r in mission.robots] == [1, 1, 1]
    assert record["runtime"] == "swarm" and batch_record["runtime"] == "batch"
    _same_record(record, batch_record)
    poses = np.load(run.out / "trajectory.npz")["poses"]
    expected = np.stack([np.array(t) for t in mission.trajectories], axis=1)
    assert poses.shape == expected.shape
    assert np.array_equal(poses, expected)
    assert record["messages_malformed"] == 0 and record["messages_dropped"] == 0
    # nothing was lost, so nothing is asked again: the safety net asks only for what a peer's
    # state says it published (issue 29), in both runtimes
    assert record["recovery"] == {"requests": 0, "replies": 0, "bytes": 0}


@pytest.mark.parametrize("method", ["surge-cast", "infotaxis"])
def test_a_baseline_swarm_equals_its_batch_run(swarm, wind_cache_dir, method):
    """The field baselines over Zenoh: their hit batches, the state messages they coordinate on and
    (surge-cast) the anemometer's wind from the world's sense replies give the batch record."""
    kw = dict(map="wind_tunnel", robots=3, method=method, sensors="uncalibrated", seed=0, max_time_s=60.0)
    run = swarm("--map", "wind_tunnel", "--robots", "3", "--method", method, "--seed", "0", "--max-time-s", "60")
    pids = run.child_pids()
    rc, record = run.finish(timeout_s=240)
    assert rc == 0, "\n".join(run.lines[-40:])
    assert wait_gone(pids.values()) == []
    batch_record, mission = _batch(wind_cache_dir, **kw)
    _same_record(record, batch_record)
    assert sum(record["measurements"]) > 0 and record["bytes_sent"]["total"] > 0
    assert np.array_equal(np.load(run.out / "trajectory.npz")["poses"], np.stack(mission.trajectories, axis=1))


def test_a_model_map_swarm_equals_its_batch_run(swarm, warm_cache):
    """Truth and model apart over Zenoh: the robots plan on and model a map that lacks the office's
    table (an ensemble of three plume models over its inlet, weighed by the robots' anemometers,
    the credible region spread by their wind error), the truth's inflow pulses; the swarm's record,
    with its model map and its region, is the batch runtime's."""
    model = [
        "model_map=mismatch/office-table-missing",
        "model.inlet_shifts_m=[0.5]",
        "model.inlet_speed_factors=[1.5]",
        "robot.wind.on=true",
        "robot.wind.region_m=0.3",
    ]
    truth = ["truth.inflow_speed_amplitude=0.3"]
    sets = [a for kv in model + truth for a in ("--set", kv)]
    run = swarm("--map", "office", "--seed", "4", "--max-time-s", "80", *sets)
    pids = run.child_pids()
    rc, record = run.finish(timeout_s=240)
    assert rc == 0, "\n".join(run.lines[-40:])
    assert wait_gone(pids.values()) == []
    overrides = apply_overrides(MissionConfig(map="office", seed=4, max_time_s=80.0), parse_set(model + truth))
    batch_record, _ = run_mission(overrides, cache_dir=warm_cache)
    assert record["model_map"] == "mismatch/office-table-missing"
    assert record["config"]["truth"]["inflow_speed_amplitude"] == 0.3
    assert record["wind_fit"] is not None
    _same_record(record, batch_record)


def test_router_topology_gives_the_same_mission(swarm, wind_cache_dir):
    run = swarm("--topology", "router", "--map", "office", "--seed", "3", "--max-time-s", "30")
    pids = run.child_pids()
    assert "router" in pids
    rc, record = run.finish(timeout_s=180)
    assert rc == 0, "\n".join(run.lines[-40:])
    assert wait_gone(pids.values()) == []
    batch_record, _ = _batch(wind_cache_dir, map="office", seed=3, max_time_s=30.0)
    _same_record(record, batch_record)


def test_realtime_mode_runs_on_the_wall_clock(swarm):
    run = swarm("--realtime", "5", "--map", "office", "--seed", "1", "--max-time-s", "20")
    pids = run.child_pids()
    rc, record = run.finish(timeout_s=180)
    assert rc == 0, "\n".join(run.lines[-40:])
    assert wait_gone(pids.values()) == []
    # 20 s of simulated time at 5× real time takes at least 4 s of wall time
    assert record["loop_wall_s"] >= 20.0 / 5.0
    assert record["t_sim_s"] == pytest.approx(20.0, abs=0.25)
    assert record["team_path_m"] > 0.5


def test_world_death_stops_the_team_and_names_the_world(swarm):
    run = swarm("--map", "office", "--seed", "2")
    pids = run.child_pids()
    run.wait_for_line(r"mission running", 120)
    os.kill(pids["world"], signal.SIGKILL)
    rc, record = run.finish(timeout_s=60)
    assert rc != 0 and record is None
    assert any(re.search(r"world \(pid \d+\) died with signal SIGKILL", line) for line in run.lines)
    assert wait_gone(pids.values()) == []


def _log_time(line: str) -> float:
    """Seconds since midnight (local time) of a node's log line ``[name] HH:MM:SS.mmm ...``."""
    hh, mm, ss = re.search(r"(\d\d):(\d\d):(\d\d\.\d+)", line).groups()
    return int(hh) * 3600 + int(mm) * 60 + float(ss)


def _now_of_day() -> float:
    t = time.time()
    lt = time.localtime(t)
    return lt.tm_hour * 3600 + lt.tm_min * 60 + lt.tm_sec + (t % 1)


def test_a_robot_death_is_noticed_within_a_second_and_the_living_finish(swarm):
    run = swarm("--map", "office", "--seed", "2")
    pids = run.child_pids()
    run.wait_for_line(r"iteration 2 at", 180)
    t_kill = _now_of_day()
    os.kill(pids["robot 1"], signal.SIGKILL)
    killed_at = len(run.lines)  # every line from here on was read after the kill
    gone = run.wait_for_line(r"\[   world\].*robot 1 is gone", 30).string
    assert _log_time(gone) - t_kill < 1.0
    rc, record = run.finish(timeout_s=300)
    assert any(re.search(r"robot 1 \(pid \d+\) died with signal SIGKILL", line) for line in run.lines)
    assert rc == 0, "\n".join(run.lines[-40:])
    assert record["robots_reported"] == [0, 2]
    assert record["declared"], "the two living robots must still declare"
    # after the death the two survivors allocate between themselves: an iteration of robot 0,
    # logged after the kill, whose regions are for robots 0 and 2 only (before the death the
    # regions are for [0, 1, 2]; robot 1's last belief may still be fused, so "over robots" may
    # still name it)
    after = run.lines[killed_at:]
    assert any(
        re.search(r"\[ robot 0\].*iteration \d+ at .*regions for robots \[0, 2\], goal \[", line) for line in after
    ), "\n".join(after[-40:])
    assert not any(re.search(r"regions for robots \[0, 2\]", line) for line in run.lines[:killed_at])
    assert wait_gone(pids.values()) == []


def test_a_robot_restarted_with_the_same_id_rejoins(swarm, warm_cache):
    args = ["--map", "office", "--seed", "2"]
    run = swarm(*args)
    pids = run.child_pids()
    endpoints = dict(
        re.findall(r"(\w+(?: \d+)?)=(tcp/[\d.:]+)", run.wait_for_line(r"swarm-up: endpoints (.*)", 30).group(1))
    )
    run.wait_for_line(r"iteration 2 at", 180)
    os.kill(pids["robot 1"], signal.SIGKILL)
    run.wait_for_line(r"\[   world\].*robot 1 is gone", 30)
    gone_at = len(run.lines)  # the world's "robot 1 is gone" line is before this index
    from swarm.transport import free_tcp_ports

    (port,) = free_tcp_ports(1)
    connect = ",".join(endpoints[name] for name in ("world", "robot 0", "robot 2"))
    env = dict(os.environ, GSL_SWARM_CACHE=str(warm_cache), PYTHONUNBUFFERED="1")
    # the world pauses while the new process starts (imports, caches), or a short mission could
    # end before it joins; the others wait for the clock meanwhile (up to 30 s)
    os.kill(pids["world"], signal.SIGSTOP)
    lines: list[str] = []
    try:
        again = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "tools.swarm_cli",
                "robot",
                "--id",
                "1",
                *args,
                "--robots",
                "3",
                "--mode",
                "peer",
                "--listen",
                f"tcp/127.0.0.1:{port}",
                "--connect",
                connect,
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=env,
        )
        reader = threading.Thread(target=lambda: lines.extend(again.stdout), daemon=True)
        reader.start()
        deadline = time.monotonic() + 25
        while not any("saying hello" in line for line in list(lines)) and time.monotonic() < deadline:
            reader.join(timeout=0.2)
    finally:
        os.kill(pids["world"], signal.SIGCONT)
    try:
        rc, record = run.finish(timeout_s=300)
        again.wait(timeout=60)
        reader.join(timeout=5)
    finally:
        if again.poll() is None:
            again.kill()
            again.wait()
    out = "".join(lines)
    assert rc == 0, "\n".join(run.lines[-40:])
    assert "joining a running mission" in out, out[-3000:]
    # the world saw robot 1 alive twice: at the start and again after the restart, after its death
    assert sum("robot 1 is alive" in line for line in run.lines if "[   world]" in line) >= 2
    assert any("[   world]" in line and "robot 1 is alive" in line for line in run.lines[gone_at:]), "\n".join(
        run.lines[-40:]
    )
    # whether its token appeared during a tick (its reading then comes with a repeat of the clock,
    # docs/protocol.md §5) or between two (the next clock carries it) depends on where SIGSTOP
    # caught the world, so neither path is asserted here: tests/nodes/test_world_machine.py
    # (test_a_robot_appearing_mid_tick_..., test_no_reading_for_a_robot_that_appears_outside_a_tick)
    # and tests/nodes/test_robot_machine.py drive both deterministically
    story = "\n".join(line for line in run.lines if "world" in line or "WARN" in line or "robot 1" in line)
    assert record["robots_reported"] == [0, 1, 2], f"{story}\n--- the restarted robot 1 ---\n{out[-3000:]}"
    assert record["declared"]
    assert wait_gone([*pids.values(), again.pid]) == []


def test_sigterm_stops_everything_cleanly(swarm):
    run = swarm("--map", "office", "--seed", "2")
    pids = run.child_pids()
    run.wait_for_line(r"mission running", 120)
    run.proc.send_signal(signal.SIGTERM)
    rc, _ = run.finish(timeout_s=60)
    assert rc == 128 + signal.SIGTERM
    assert wait_gone(pids.values()) == []


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--robots", "0"], "robots"),
        (["--map", "no_such_map"], "no_such_map"),
        (["--model-map", "no_such_model"], "model_map"),
        (["--set", "robot.entropy_threshold_nats=abc"], "entropy_threshold_nats"),
        (["--realtime", "-1"], "FACTOR"),
    ],
)
def test_bad_config_exits_2_and_names_the_key(tmp_path, args, needle):
    proc = subprocess.run(
        [sys.executable, "-m", "tools.launcher", "--out", str(tmp_path), *args],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert needle in proc.stderr


def test_lossy_swarm_equals_lossy_batch(swarm, warm_cache):
    """The receive-side link model draws in the same order in both runtimes, so 30 % loss with a
    partition gives the same mission in the swarm as in the batch runtime."""
    run = swarm("--map", "office", "--seed", "5", "--max-time-s", "80", "--link-loss", "0.3", "--partition", "2@20-50")
    pids = run.child_pids()
    rc, record = run.finish(timeout_s=240)
    assert rc == 0, "\n".join(run.lines[-40:])
    assert wait_gone(pids.values()) == []
    batch_record, _ = _batch(warm_cache, map="office", seed=5, max_time_s=80.0, link_loss=0.3, link_partition="2@20-50")
    assert record["messages_dropped"] > 0
    _same_record(record, batch_record)


def test_a_swarm_with_a_liar_equals_its_batch_run_under_robust_fusion(swarm, warm_cache):
    """One robot of three with a reversed sensor and robust fusion on (docs/reliability.md): the
    robots leave it out by the same pairwise rule and keep the same reputation in both runtimes,
    so the swarm's record is the batch runtime's."""
    args = ("--faults", "1:reversed", "--set", "robot.fusion.mode=robust")
    run = swarm("--map", "lab", "--seed", "3", "--max-time-s", "300", *args)
    pids = run.child_pids()
    rc, record = run.finish(timeout_s=240)
    assert rc == 0, "\n".join(run.lines[-40:])
    assert wait_gone(pids.values()) == []
    config = apply_overrides(
        MissionConfig(map="lab", seed=3, max_time_s=300.0, faults="1:reversed"), {"robot.fusion.mode": "robust"}
    )
    batch_record, mission = run_mission(config, cache_dir=warm_cache)
    assert mission.robots[0].method._reputation.left_out.get(1, 0) >= 2  # the liar was left out, for good
    assert record["success"]
    _same_record(record, batch_record)


def test_robots_sharing_processes_fly_the_batch_runs_mission(swarm, wind_cache_dir):
    """swarm-up --robots-per-process 2: robots 0 and 1 in one process (a RobotHost on one session),
    robot 2 alone; the lockstep protocol does not care who shares a process, so the record is the
    batch runtime's."""
    run = swarm("--map", "office", "--seed", "5", "--max-time-s", "150", "--robots-per-process", "2")
    pids = run.child_pids()
    assert set(pids) >= {"robot 0-1", "robot 2"}, pids
    rc, record = run.finish(timeout_s=240)
    assert rc == 0, "\n".join(run.lines[-40:])
    assert wait_gone(pids.values()) == []
    batch_record, _ = _batch(wind_cache_dir, map="office", seed=5, max_time_s=150.0)
    _same_record(record, batch_record)


@pytest.mark.parametrize("method", ["belief-sharing", "measurement-aggregation"])
def test_a_swarm_with_a_radio_of_limited_range_equals_its_batch_run(swarm, wind_cache_dir, method):
    """docs/radio.md: robots 2 m apart or more (less through a shelf) do not hear each other and
    shares go on by relays; the swarm's robots decide who hears whom from the same clock, relay the
    same shares and drop the same copies as the batch runtime's, so the records are equal."""
    args = ("--radio-range-m", "2", "--radio-wall-factor", "0.5")
    run = swarm("--map", "office", "--seed", "5", "--method", method, "--max-time-s", "150", *args)
    pids = run.child_pids()
    rc, record = run.finish(timeout_s=240)
    assert rc == 0, "\n".join(run.lines[-40:])
    assert wait_gone(pids.values()) == []
    kw = dict(map="office", seed=5, method=method, max_time_s=150.0, link_range_m=2.0, link_wall_factor=0.5)
    batch_record, _ = _batch(wind_cache_dir, **kw)
    assert record["radio"]["unheard"] > 0 and record["radio"]["relays"] > 0
    _same_record(record, batch_record)


def test_linkloss_tool_publishes_and_serves_late_joiners(tmp_path):

    from swarm.transport import ZenohSettings, free_tcp_ports, open_session
    from swarm.wire import Wire

    (port,) = free_tcp_ports(1)
    ep = f"tcp/127.0.0.1:{port}"
    tool = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "tools.linkloss_node",
            "--listen",
            ep,
            "--default",
            "0.25",
            "--links",
            "0->2=0.9",
            "--partition",
            "1@10-20",
            "--republish-s",
            "0.2",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        got = threading.Event()
        seen = []
        with open_session(ZenohSettings(mode="peer", connect=(ep,))) as session:

            def on_spec(sample):
                seen.append(sample.payload.to_bytes())
                got.set()

            sub = session.declare_subscriber("gsl/ctl/linkloss", on_spec)
            assert got.wait(timeout=30), "no link-loss specification published"
            replies = []
            deadline = time.monotonic() + 30
            while not replies and time.monotonic() < deadline:
                replies = [r.ok.payload.to_bytes() for r in session.get("gsl/ctl/linkloss", timeout=2.0) if r.ok]
            sub.undeclare()
        assert replies, "the queryable did not answer"
        for payload in (seen[0], replies[0]):
            spec = Wire().decode("gsl/ctl/linkloss", payload).spec
            assert spec.default == 0.25 and spec.links == {"0->2": 0.9} and spec.partitions[0].robots == (1,)
    finally:
        tool.terminate()
        tool.wait(timeout=20)
    assert wait_gone([tool.pid]) == []
