"""Swarm benchmark: one mission in the Zenoh swarm (world + M robot processes, lockstep) against
the batch runtime; belief latency (receive − sender stamp); CPU and latency of the peer-to-peer
mesh against clients + a Python router at M = 3, 8, 16. Prints markdown; --out writes it.

    .venv/bin/python benchmarks/bench_swarm.py --out docs/benchmarks-swarm.md

CPU is the user + system time of every process of a run (getrusage of the children, which
swarm-up waits for), minus the CPU of the same run stopped after one tick, so start-up (imports,
numba, cache loads) is not counted against the mission loop.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from tables import emit  # noqa: E402

from tools.batch import run_mission  # noqa: E402
from tools.mission import MissionConfig, mission_knowledge  # noqa: E402


def children_cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def swarm_up(args: list[str]) -> tuple[dict, float, float]:
    """(record, launcher wall s, CPU s of every process) of one swarm-up run."""
    with tempfile.TemporaryDirectory() as out:
        cpu0, t0 = children_cpu_s(), time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-m", "tools.launcher", "--json", "--quiet", "--out", out, *args],
            capture_output=True,
            text=True,
            timeout=900,
            env=dict(os.environ),
        )
        wall, cpu = time.perf_counter() - t0, children_cpu_s() - cpu0
    if proc.returncode != 0:
        raise RuntimeError(f"swarm-up {' '.join(args)} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1]), wall, cpu


def latency(record: dict) -> tuple[float, float, float]:
    """Median over robots of each robot's p50, p99, and the max of the maxima (ms)."""
    values = [v for v in record["belief_latency_ms"].values() if v]
    if not values:
        return float("nan"), float("nan"), float("nan")
    return (statistics.median(v[0] for v in values), statistics.median(v[1] for v in values), max(v[2] for v in values))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--maps", default="wind_tunnel,office,warehouse")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--teams", default="3,8,16")
    ap.add_argument("--topology-map", default="warehouse")
    ap.add_argument("--topology-time-s", type=float, default=30.0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    maps = args.maps.split(",")
    teams = [int(v) for v in args.teams.split(",") if v]
    for name in {*maps, args.topology_map}:
        mission_knowledge(MissionConfig(map=name))  # warm the caches outside the timings

    cmd = "benchmarks/bench_swarm.py" + (f" --out {args.out}" if args.out else "")
    lines = [
        "# Swarm benchmark (Zenoh, one process per robot, on loopback)",
        "",
        f"Command: `.venv/bin/python {cmd}` ({datetime.date.today()}, 2-core machine, "
        "nothing else running). Lockstep clock, peer-to-peer unless stated, default codec.",
        "",
        "## One mission: swarm against batch",
        "",
        "Belief Sharing, uncalibrated, 3 robots, full mission to the declaration. *Loop* is the mission "
        "from the first tick to the end (batch: the tick loop; swarm: the world's tick loop, with every "
        "robot in its own process). *Total* adds building the world (80 s of gas warm-up) and, for the "
        "swarm, starting 4 Python processes (imports, numba, cache loads) and the launcher's own cache check. "
        "Both runtimes give the same record (the equivalence test asserts it).",
        "",
        "| map | ticks | batch loop (s) | swarm loop (s) | loop ratio | batch total (s) | swarm total, launcher (s) "
        "| total ratio | belief latency p50 / p99 / max (ms) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    ratios = []
    for name in maps:
        batch, _ = run_mission(MissionConfig(map=name, seed=args.seed))
        record, wall, _ = swarm_up(["--map", name, "--seed", str(args.seed)])
        same = {k: v for k, v in record.items() if k in batch and k not in ("wall_s", "loop_wall_s", "runtime")} == {
            k: v for k, v in batch.items() if k in record and k not in ("wall_s", "loop_wall_s", "runtime")
        }
        ratio = record["loop_wall_s"] / batch["loop_wall_s"]
        ratios.append(ratio)
        p50, p99, mx = latency(record)
        lines.append(
            f"| {name} | {round(record['t_sim_s'] / 0.2)} | {batch['loop_wall_s']:.2f} | "
            f"{record['loop_wall_s']:.2f} | **{ratio:.2f}** | {batch['wall_s']:.2f} | {wall:.2f} | "
            f"{wall / batch['wall_s']:.2f} | {p50:.2f} / {p99:.2f} / {mx:.1f} |"
            + ("" if same else " (records differ!)")
        )
        print(lines[-1], flush=True)
    lines += [
        "",
        f"Loop ratio swarm / batch: median {statistics.median(ratios):.2f} (target ≤ 1.5, limit 3).",
        "",
        "## Topologies: peer-to-peer mesh against clients + router",
        "",
        f"Map {args.topology_map}, seed {args.seed}, Belief Sharing, {args.topology_time_s:.0f} s of simulated "
        "time (not to the declaration). In the mesh every process listens on its own port and connects to "
        "every process started before it; in the router topology every process is a client of one "
        "`swarm-router` (a Zenoh router inside a Python process). CPU is summed over every process of the "
        "run, with the start-up (the same run stopped after one tick) subtracted; 200 % would be both cores.",
        "",
        "| robots | topology | ticks | loop (s) | ms per tick | loop CPU (s) | CPU (% of one core) | start-up wall (s) "
        "| belief latency p50 / p99 / max (ms) | bytes sent per robot |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m in teams:
        for topology in ("peer", "router"):
            base = ["--map", args.topology_map, "--seed", str(args.seed), "--robots", str(m), "--topology", topology]
            start_rec, start_wall, start_cpu = swarm_up(base + ["--max-time-s", "0.2"])
            record, wall, cpu = swarm_up(base + ["--max-time-s", str(args.topology_time_s)])
            ticks = round(record["t_sim_s"] / 0.2)
            loop_cpu = cpu - start_cpu
            p50, p99, mx = latency(record)
            lines.append(
                f"| {m} | {topology} | {ticks} | {record['loop_wall_s']:.2f} | "
                f"{1000 * record['loop_wall_s'] / max(ticks, 1):.1f} | {loop_cpu:.1f} | "
                f"{100 * loop_cpu / record['loop_wall_s']:.0f} | {start_wall:.1f} | "
                f"{p50:.2f} / {p99:.2f} / {mx:.1f} | {record['bytes_sent']['total'] // m} |"
            )
            print(lines[-1], flush=True)
    return emit(lines, args.out)


if __name__ == "__main__":
    sys.exit(main())
