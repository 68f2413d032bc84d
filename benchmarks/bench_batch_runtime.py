"""Batch runtime on the in-process bus (issue 25, item 4) against the batch loop it replaced: the
wall time of the same missions under two code trees, interleaved A/B — each mission flown by the
old tree and the new one in turn, the order alternating from one mission to the next, each flight a
fresh process — so a machine shared with other jobs loads both alike. It also checks that both
trees give the same record (less its wall times) and the same trajectory for every mission.

    git worktree add /tmp/base-b <commit before the bus>
    .venv/bin/python benchmarks/bench_batch_runtime.py --old /tmp/base-b --new . \\
        --out docs/benchmarks-batch-runtime.md

The time compared is the record's ``loop_wall_s`` (the mission's ticks, without building the
world and the robots, which the two trees share) and ``wall_s`` (all of ``run_mission``).
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import os
import platform
import statistics
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from tables import emit  # noqa: E402

MAPS = ("office", "warehouse", "wind_tunnel")
METHODS = ("belief-sharing", "measurement-aggregation")
WALL = ("wall_s", "loop_wall_s", "cpu_s")

# one mission in a child process of the tree on PYTHONPATH: its record and a digest of its trajectory
_CHILD = """
import hashlib, json, sys, time
import numpy as np
import tools
from tools.batch import run_mission
from tools.mission import MissionConfig
cfg = json.loads(sys.argv[1])
run_mission(MissionConfig(**{**cfg, "max_time_s": 1.0}))  # warm: caches, JIT, imports
cpu = time.process_time()
record, mission = run_mission(MissionConfig(**cfg))
record["cpu_s"] = time.process_time() - cpu  # every thread of the process: what a busy machine disturbs least
poses = np.stack([np.array(t) for t in mission.trajectories], axis=1)
print(json.dumps({"tree": tools.__file__, "record": record,
                  "trajectory": hashlib.sha256(np.ascontiguousarray(poses).tobytes()).hexdigest()}))
"""


def fly(tree: Path, cfg: dict) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree.resolve())}
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, json.dumps(cfg)],
        env=env,
        cwd=tree,  # ``-c`` puts the working directory first on sys.path
        capture_output=True,
        text=True,
        check=True,
    )
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert Path(result["tree"]).resolve().parent.parent == tree.resolve(), result["tree"]
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--old", required=True, type=Path, help="the tree before the bus (a git worktree)")
    parser.add_argument("--new", default=Path("."), type=Path, help="the tree with the bus")
    parser.add_argument("--maps", default=",".join(MAPS))
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--max-time-s", type=float, default=60.0)
    parser.add_argument("--repeat", type=int, default=1, help="ABBA rounds per mission (4 flights each)")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    trees = {"old": args.old, "new": args.new}
    rows, ratios, loop_ratios, cpu_ratios, same = [], [], [], [], True
    n = 0
    for map_ in args.maps.split(","):
        for method in args.methods.split(","):
            for seed in (int(s) for s in args.seeds.split(",")):
                cfg = {"map": map_, "method": method, "seed": seed, "max_time_s": args.max_time_s}
                pair = ("old", "new") if n % 2 == 0 else ("new", "old")
                order = (pair + pair[::-1]) * args.repeat  # ABBA: a drift in the load falls on both
                n += 1
                got: dict[str, list[dict]] = {"old": [], "new": []}
                for name in order:
                    got[name].append(fly(trees[name], cfg))
                flights = got["old"] + got["new"]
                first = {k: v for k, v in flights[0]["record"].items() if k not in WALL}
                equal = all(
                    {k: v for k, v in f["record"].items() if k not in WALL} == first
                    and f["trajectory"] == flights[0]["trajectory"]
                    for f in flights
                )
                same &= equal
                lo, ln = (statistics.mean(f["record"]["loop_wall_s"] for f in got[t]) for t in ("old", "new"))
                wo, wn = (statistics.mean(f["record"]["wall_s"] for f in got[t]) for t in ("old", "new"))
                co, cn = (statistics.mean(f["record"]["cpu_s"] for f in got[t]) for t in ("old", "new"))
                ratios.append(wn / wo)
                cpu_ratios.append(cn / co)
                loop_ratios.append(ln / lo)
                rows.append(
                    f"| {map_} | {method} | {seed} | {first['t_sim_s']:.1f} | {''.join(t[0].upper() for t in order)} | "
                    f"{lo:.2f} | {ln:.2f} | {ln / lo:.3f} | {wo:.2f} | {wn:.2f} | {co:.2f} | {cn:.2f} | {cn / co:.3f} | "
                    f"{'yes' if equal else '**no**'} |"
                )
                print(rows[-1], file=sys.stderr, flush=True)
    geo = lambda xs: statistics.geometric_mean(xs)  # noqa: E731
    lines = [
        "# Batch runtime: the node machines on the in-process bus against the old batch loop",
        "",
        f"Command: `.venv/bin/python benchmarks/bench_batch_runtime.py --old {args.old} --new {args.new} "
        f"--maps {args.maps} --methods {args.methods} --seeds {args.seeds} --max-time-s {args.max_time_s:g} "
        f"--repeat {args.repeat} --out {args.out}`  ",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores shared with other jobs, Python "
        f"{platform.python_version()}; {datetime.date.today().isoformat()}",
        "",
        "Each mission is flown twice by each tree per round, each flight in a fresh process after a 1 s "
        "warm-up mission, in the order of the `order` column (O: old, N: new; ABBA, the pair's order "
        "alternating from one mission to the next), so the load of the shared machine falls on both alike; "
        "the times are the means of each tree's flights. loop: the mission's ticks (`loop_wall_s`); wall: all "
        "of `run_mission` (`wall_s`); CPU: the process's CPU time over `run_mission` (all threads), which the "
        "load of other jobs disturbs least. same: every flight's record less its wall times and its trajectory "
        "are identical.",
        "",
        "| map | method | seed | t_sim s | order | old loop s | new loop s | new/old loop | old wall s | new wall s "
        "| old CPU s | new CPU s | new/old CPU | same |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        f"Geometric mean of new/old over {len(rows)} missions: loop {geo(loop_ratios):.3f}, wall {geo(ratios):.3f}, "
        f"CPU {geo(cpu_ratios):.3f} (medians {statistics.median(loop_ratios):.3f}, {statistics.median(ratios):.3f}, "
        f"{statistics.median(cpu_ratios):.3f}); records and trajectories identical: {'all' if same else 'NOT all'}.",
    ]
    digest = hashlib.sha256("\n".join(rows).encode()).hexdigest()[:12]
    print(f"table digest {digest}", file=sys.stderr)
    emit(lines, args.out)
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
