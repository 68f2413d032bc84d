"""A third party reads a recording (issue 30): the reader of tests/integration/independent_reader.py,
written from docs/protocol.md and docs/traffic.md with msgpack, zstandard, numpy and the ``mcap``
reader only, decodes every raw message of a recorded router mission with link loss under a run
prefix, and recovers every belief's probabilities over the candidates from the metadata's mask
alone. The project is used only to run the mission (swarm-up --record); every process is ended by
its PID and every wait has a deadline."""

from __future__ import annotations

import ast
import re
import sys
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import pytest
from independent_reader import HEADER, decode, grid_of, probabilities, read_recording
from swarm_helpers import run_swarm_up

from tools.mission import MissionConfig, mission_knowledge

ROOT = Path(__file__).resolve().parents[2]
READER = Path(__file__).with_name("independent_reader.py")
PREFIX = "lab/run30"
MISSION = ["--map", "office", "--seed", "3", "--max-time-s", "20", "--topology", "router", "--link-loss", "0.2"]
THIRD_PARTY = {"msgpack", "zstandard", "numpy", "mcap"}


def test_the_reader_imports_no_module_of_the_project():
    roots = set()
    for node in ast.walk(ast.parse(READER.read_text())):
        if isinstance(node, ast.Import):
            roots |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            roots.add((node.module or "").split(".")[0])
    assert roots - {"__future__"} - set(sys.stdlib_module_names) == THIRD_PARTY


@pytest.fixture(scope="module", params=["lockstep", "realtime"])
def recording(request, wind_cache_dir, tmp_path_factory):
    """swarm-up --record of a 20 s office mission, router topology, 20 % link loss, a run prefix;
    in lockstep, and in real time at 2× (the case the issue's reader saw)."""
    mission_knowledge(MissionConfig(map="office"), wind_cache_dir)
    out = tmp_path_factory.mktemp(f"independent-reader-{request.param}")
    mcap = out / "run.mcap"
    argv = ["--json", "--quiet", "--out", str(out), "--record", str(mcap), *MISSION, "--prefix", PREFIX]
    argv += ["--realtime", "2"] if request.param == "realtime" else []
    t0 = time.perf_counter()
    rc, _, stderr, left = run_swarm_up(argv, wind_cache_dir, ROOT, timeout_s=300)
    assert rc == 0 and not left, stderr[-3000:]
    print(f"recorded the {request.param} mission in {time.perf_counter() - t0:.1f} s of wall time")
    return mcap


@pytest.mark.zenoh
@pytest.mark.slow
def test_a_third_party_decodes_every_message_and_every_belief(recording):
    meta, raw = read_recording(recording)
    run = meta["run"]
    assert run["prefix"] == PREFIX and run["subscribed"] == f"{PREFIX}/gsl/**"
    grid = grid_of(run)  # the candidates from the metadata alone
    assert all(r.topic.startswith(f"{PREFIX}/gsl/") for r in raw)  # the prefix: the run's, from its metadata
    assert not any(re.search(r"/gsl/(world/sense|recover)/", r.topic) for r in raw)  # queries are not recorded
    msgs = [decode(r.topic, r.data, grid, PREFIX) for r in raw]
    types = Counter(m["type"] for m in msgs)
    assert {"belief", "state", "cmd", "clock", "report", "result"} <= set(types), types
    for r, m in zip(raw, msgs, strict=True):
        assert tuple(m["keys"][:6]) == HEADER
        assert (r.publish_time, r.sequence) == (m["stamp_ns"], m["seq"] & 0xFFFFFFFF)
    beliefs = [m for m in msgs if m["type"] == "belief"]
    for b in beliefs:
        assert b["keys"][-1] == "data" and ("step0" in b["keys"]) == (b["enc"] == "logkl-zstd")
        p = probabilities(b["log_belief"], grid.candidates)
        assert p.shape == (grid.candidates.sum(),) and abs(p.sum() - 1.0) < 1e-12 and np.all(p >= 0)
    assert {b["sender"] for b in beliefs} == {0, 1, 2}
    check_counters(msgs)
    check_the_end(raw, msgs, grid)


def check_counters(msgs: list[dict]) -> None:
    """§2: a robot's core numbers its beliefs, states and reports from one counter (a report's
    copies keep theirs); the world its clocks and its result from one, the result before the
    done clocks it follows."""
    core = defaultdict(lambda: defaultdict(list))
    for m in msgs:
        if m["type"] in ("belief", "state", "report"):
            core[m["sender"]][m["type"]].append(m["seq"])
    for sender, by_type in core.items():
        for mtype in ("belief", "state"):
            assert by_type[mtype] == sorted(set(by_type[mtype])), (sender, mtype)
        assert not set(by_type["belief"]) & set(by_type["state"])
        assert len(set(by_type["report"])) == 1 and by_type["report"][0] > max(by_type["belief"] + by_type["state"])
    clocks = [m["seq"] for m in msgs if m["type"] == "clock"]
    assert clocks == sorted(set(clocks))
    results = {m["seq"] for m in msgs if m["type"] == "result"}
    done = [m["seq"] for m in msgs if m["type"] == "clock" and m["done"]]
    assert len(results) == 1 and not results & set(clocks) and done and max(results) < min(done)


def check_the_end(raw, msgs: list[dict], grid) -> None:
    """§5 End: done clocks, then the result (every copy the same bytes); the reports' credible
    regions ascending; the world's path no shorter than the trajectory's per-tick steps."""
    done = [m for m in msgs if m["type"] == "clock" and m["done"]]
    copies = {r.data for r, m in zip(raw, msgs, strict=True) if m["type"] == "result"}
    result = next(m for m in msgs if m["type"] == "result")
    # the result is encoded (stamped) when the reports are in, the last done clock as it is sent
    # right after it: their stamps may be out of order by microseconds, their numbers are not
    assert len(copies) == 1 and result["seq"] < min(c["seq"] for c in done)
    assert all(c["tick"] == done[0]["tick"] and c["expect"] == {} and not c["readings"] for c in done)
    reports = {m["sender"]: m for m in msgs if m["type"] == "report"}
    assert set(reports) == {0, 1, 2}
    for rep in reports.values():
        cells = rep["credible"]
        assert cells == sorted(set(cells)) and cells[-1] < grid.candidates.sum() and rep["linkloss"] == []
    assert sum(rep["dropped"] for rep in reports.values()) > 0  # the 20 % loss dropped something
    traj = result["trajectories"]
    declared = all(c["status"] == "declared" for c in last_commands(msgs).values())
    if done[0]["mode"] == "lockstep":  # in real time a command may reach the recorder, not the world
        assert traj.shape[0] == result["ticks"] + (1 if declared else 2)  # §3 result: steps
    assert traj.shape[0] in (result["ticks"] + 1, result["ticks"] + 2)
    per_tick = np.hypot(*np.diff(traj[:, :, :2], axis=0).transpose(2, 0, 1)).sum(axis=0)
    assert np.all(result["path"] >= per_tick - 1e-9)


def last_commands(msgs: list[dict]) -> dict[int, dict]:
    """Each robot's command of the highest tick."""
    last: dict[int, dict] = {}
    for m in msgs:
        if m["type"] == "cmd" and m["tick"] >= last.get(m["sender"], {"tick": -2})["tick"]:
            last[m["sender"]] = m
    return last
