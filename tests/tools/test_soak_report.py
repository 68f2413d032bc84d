"""The soak (benchmarks/soak.py, issue 29 item 6): its committed report regenerates from its
committed CSV, its fault schedule is seeded, and the checks it runs after every mission see what
they are there to see — a process, a listening port or a temp file left behind."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import soak  # noqa: E402

SOAK = ROOT / "docs" / "soak"


def test_the_soak_report_regenerates_from_the_committed_csv():
    rows = soak.read_rows(SOAK / "soak.csv")
    assert rows, "no committed soak"
    command = (SOAK / "command.txt").read_text(encoding="utf-8")
    assert soak.summary(rows, command) == (SOAK / "README.md").read_text(encoding="utf-8")


def test_the_committed_soak_ran_an_hour_with_every_fault_and_left_nothing_behind():
    rows = soak.read_rows(SOAK / "soak.csv")
    assert sum(float(r["wall_s"]) for r in rows) >= 55 * 60  # the hour, less the checks between missions
    for kind, (has, needle) in soak.FAULT_KINDS.items():
        if kind != "no fault":
            fired = [r for r in rows if has(r) and (needle is None or needle in r["fired"])]
            assert fired, f"the soak never injected {kind}"
    assert all(r["leaked_pids"] == r["listening_ports"] == r["temp_files"] == "0" for r in rows)


def test_the_fault_schedule_is_seeded_and_draws_every_kind():
    def plans(seed: int) -> list[soak.Plan]:
        rng = np.random.default_rng(seed)
        return [soak.draw_plan(rng, i) for i in range(60)]

    a = plans(29)
    assert a == plans(29) and a != plans(30)
    assert all(p.topology == "router" for p in a if p.kill_router_at)  # a router exists to be killed
    assert all(0 <= p.kill_robot < p.robots for p in a if p.kill_robot >= 0)
    drawn = " ".join(f for p in a for f in p.faults())
    for word in ("loss", "partition", "SIGKILL robot", "SIGKILL world", "SIGKILL router"):
        assert word in drawn
    assert any(len(p.faults()) >= 3 for p in a)  # faults come together
    argv = soak.swarm_up_argv(a[0], Path("/tmp/x"))
    assert "--record" in argv and "--world-restarts" in argv and a[0].prefix in argv


def test_the_leak_checks_see_a_process_and_a_port_left_behind(tmp_path):
    needle = f"gsl-soak-test-{time.monotonic_ns()}"
    code = (
        "import socket, sys, time\n"
        "s = socket.socket(); s.bind(('127.0.0.1', 0)); s.listen()\n"
        "print(s.getsockname()[1], flush=True); time.sleep(60)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code, needle], stdout=subprocess.PIPE, text=True)
    try:
        port = int(proc.stdout.readline())
        assert soak.processes_with(needle) == [proc.pid]
        assert soak.listening([port, port + 1 if port < 65535 else port - 1]) == [port]
        assert soak.alive(proc.pid) and soak.rss_mb(proc.pid) > 0
        assert soak.alive_after([proc.pid], timeout_s=0.2) == [proc.pid]
    finally:
        proc.kill()
        proc.wait()
    assert not soak.alive(proc.pid) and soak.processes_with(needle) == []
    assert soak.alive_after([proc.pid], timeout_s=0.2) == []
    assert soak.listening([port]) == []


def test_a_run_ends_as_its_faults_allow():
    plan = soak.Plan(0, 1, "office", 3, "router", kill_router_at=2)
    named = ["swarm-up: router (pid 12) died with signal SIGKILL; last lines of its stderr:"]
    assert soak.expected_end(plan, 1, None, named) == ""
    assert "not named" in soak.expected_end(plan, 1, None, [])
    assert soak.expected_end(plan, 0, {"declared": True}, []) == ""  # it ended before the kill landed
    peer = soak.Plan(1, 1, "office", 3, "peer", kill_robot=1, kill_robot_at=1)
    assert "no result record" in soak.expected_end(peer, 1, None, named)
    assert soak.expected_end(peer, 0, {"declared": False}, []) == ""
