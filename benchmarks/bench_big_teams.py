"""Big teams on one host (issue 29 item 2): one swarm-up mission per team size M against the batch
runtime on the same mission — start-up, the mission loop of each runtime and their ratio, the
robots' memory (PSS) while the mission runs, bytes per robot, recovery requests — and whether it
localized. Prints markdown; --out writes it.

    .venv/bin/python benchmarks/bench_big_teams.py --teams 32,64 --out docs/benchmarks-big-teams.md

The loop is the record's ``loop_wall_s`` (the mission's ticks, without building or starting); the
swarm's processes share the host's cores, so the ratio says what one host costs a team of
processes against the same robots stepped in one process. PSS (proportional set size, a page
shared by n processes counted 1/n to each) is read from ``/proc/<pid>/smaps_rollup`` of every
robot process (divided by its robots, with ``--per-process`` K > 1) every ``--interval-s`` between the launcher's ``all M robots ready`` and the end.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_robot_footprint import cpu_s  # noqa: E402

from tools.batch import run_mission  # noqa: E402
from tools.mission import MissionConfig  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def pss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
            if line.startswith("Pss:"):
                return int(line.split()[1]) / 1024
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    return None


def swarm_mission(args: list[str], interval_s: float) -> dict:
    """One swarm-up run: its record, the launcher's ready time, every robot's median PSS in mission."""
    with tempfile.TemporaryDirectory() as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "tools.launcher", "--json", "--out", out, "--start-timeout-s", "900", *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=ROOT,
        )
        robots: dict[int, int] = {}
        ready_s: list[float] = []
        ready_cpu: dict[int, float | None] = {}
        samples: dict[int, list[float]] = {}
        running = threading.Event()

        def sample() -> None:
            while proc.poll() is None:
                if running.is_set():
                    for r, pid in robots.items():
                        v = pss_mb(pid)
                        if v is not None:
                            samples.setdefault(r, []).append(v)
                time.sleep(interval_s)  # the sampling period

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        assert proc.stderr is not None
        for line in proc.stderr:
            if line.startswith("swarm-up: started "):  # a process per robot, or per K robots ("robot 0-15")
                robots = {int(r): int(p) for r, p in re.findall(r"robot (\d+)(?:-\d+)? \(pid (\d+)\)", line)}
            elif m := re.match(r"swarm-up: all \d+ robots ready after ([\d.]+) s", line):
                ready_s.append(float(m.group(1)))
                ready_cpu = {pid: cpu_s(pid) for pid in set(robots.values())}  # CPU of each robot process
                running.set()
        stdout = proc.stdout.read() if proc.stdout else ""
        rc = proc.wait()
        sampler.join(timeout=10)
    if rc != 0 or not stdout.strip():
        raise RuntimeError(f"swarm-up {' '.join(args)} failed with exit code {rc}")
    pss = [statistics.median(v) for v in samples.values() if v]
    cpu = [c for c in ready_cpu.values() if c is not None]
    return {
        "record": json.loads(stdout),
        "ready_s": ready_s[0] if ready_s else float("nan"),
        "pss": pss,
        "ready_cpu_s": sum(cpu),  # every robot process's CPU (user + sys) at the launcher's "all ready"
    }


def row(
    m: int, k: int, batch: dict, map_name: str, seed: int, topology: str, max_time_s: float, interval_s: float
) -> str:
    args = ["--map", map_name, "--robots", str(m), "--seed", str(seed), "--max-time-s", f"{max_time_s:g}"]
    swarm = swarm_mission([*args, "--topology", topology, "--robots-per-process", str(k), "--quiet"], interval_s)
    rec = swarm["record"]
    same = {k: rec[k] for k in ("declared_xy_m", "iterations", "t_sim_s")} == {
        k: batch[k] for k in ("declared_xy_m", "iterations", "t_sim_s")
    }
    pss = [v / min(k, m) for v in swarm["pss"]]  # a process's PSS over its robots (the last may hold fewer)
    per_robot = rec["bytes_sent"]["total"] / m
    return (
        f"| {m} | {k} | {topology} | {swarm['ready_s']:.1f} | {swarm['ready_cpu_s'] / m:.2f} | {rec['loop_wall_s']:.1f} | {batch['loop_wall_s']:.1f} | "
        f"**{rec['loop_wall_s'] / batch['loop_wall_s']:.2f}×** | "
        f"{statistics.median(pss):.0f} ({max(pss):.0f}) | {per_robot / 1e6:.2f} | {rec['recovery']['requests']} / "
        f"{batch['recovery']['requests']} | {rec['iterations']} it., {rec['t_sim_s']:.0f} s, error "
        f"{rec['error_m']:.2f} m{'' if rec['declared'] else ' (not declared)'} | {'yes' if same else 'no'} |"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--teams", default="32,64")
    ap.add_argument("--map", default="warehouse")
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--topology", choices=("peer", "router"), default="peer")
    ap.add_argument("--per-process", default="1", help="robots per process (swarm-up --robots-per-process), a list")
    ap.add_argument(
        "--runs", default="", help="instead of --teams x --per-process: team x robots per process, e.g. 32x1,64x16"
    )
    ap.add_argument("--max-time-s", type=float, default=900.0)
    ap.add_argument("--interval-s", type=float, default=2.0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    cmd = " ".join(["benchmarks/bench_big_teams.py", *(sys.argv[1:] if argv is None else argv)])
    lines = [
        "# Big teams on one host: the swarm against the batch runtime",
        "",
        f"Command: `.venv/bin/python {cmd}` ({datetime.date.today()}, {os.cpu_count()}-core machine, "
        f"load average {os.getloadavg()[0]:.1f} at the start). Belief Sharing, uncalibrated, map {args.map}, "
        f"seed {args.seed} (a held-back test seed), lockstep; the batch runtime flies the same mission.",
        "",
        "| robots | robots per process | topology | swarm ready after (s) | CPU to ready per robot (s) | swarm loop (s) | batch loop (s) | loop "
        "ratio | robot PSS in mission, median (max) MB | bytes sent per robot (MB) | recovery requests swarm / batch "
        "| mission | same decisions as batch |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    runs: dict[int, list[int]] = {}
    if args.runs:
        for item in args.runs.split(","):
            m, k = (int(v) for v in item.split("x"))
            runs.setdefault(m, []).append(k)
    else:
        runs = {int(m): [int(k) for k in args.per_process.split(",") if k] for m in args.teams.split(",") if m}
    for m, ks in runs.items():
        batch, _ = run_mission(MissionConfig(map=args.map, robots=m, seed=args.seed, max_time_s=args.max_time_s))
        for k in ks:
            lines.append(row(m, k, batch, args.map, args.seed, args.topology, args.max_time_s, args.interval_s))
            print(lines[-1], file=sys.stderr, flush=True)
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        Path(args.out).write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
