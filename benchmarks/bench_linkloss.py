"""Link-loss experiment (issue 6): success and error of Belief Sharing (uncalibrated) against the
loss probability of every link, p ∈ {0, 0.1, 0.3, 0.5}, and against a partition of robot 1 for
60 s — in the batch runtime on 30 paired trials per point (seeds 0–9 on each built-in map), plus one
swarm-up run per point that must give the batch's own record for its seed.

    .venv/bin/python benchmarks/bench_linkloss.py --out docs/results/linkloss

Resumable: the batch rows go to OUT/linkloss.csv through gsl-bench (rows already there are kept).
"""

from __future__ import annotations

import argparse
import csv
import datetime
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_swarm import swarm_up  # noqa: E402
from tables import emit  # noqa: E402

from tools.batch import run_mission  # noqa: E402
from tools.bench import main as gsl_bench  # noqa: E402
from tools.mission import MissionConfig  # noqa: E402
from tools.report import wilson_interval as wilson  # noqa: E402

POINTS = [
    ("loss-0", {"link_loss": 0.0}, []),
    ("loss-0.1", {"link_loss": 0.1}, ["--link-loss", "0.1"]),
    ("loss-0.3", {"link_loss": 0.3}, ["--link-loss", "0.3"]),
    ("loss-0.5", {"link_loss": 0.5}, ["--link-loss", "0.5"]),
    ("partition-1-60s", {"link_partition": "1@30-90"}, ["--partition", "1@30-90"]),
]
VOLATILE = (
    "wall_s",
    "loop_wall_s",
    "launcher_wall_s",
    "runtime",
    "robots_reported",
    "belief_latency_ms",
    "messages_late",
)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="0-9")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--swarm-map", default="office")
    ap.add_argument("--swarm-seed", type=int, default=0)
    ap.add_argument("--out", default="docs/results/linkloss")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "linkloss.csv"
    for tag, overrides, _ in POINTS:
        sets = [f"--set={k}={v}" for k, v in overrides.items()]
        rc = gsl_bench(
            [
                "--out",
                str(csv_path),
                "--jobs",
                str(args.jobs),
                "--seeds",
                args.seeds,
                "--methods",
                "belief-sharing",
                "--sensors",
                "uncalibrated",
                "--tag",
                tag,
                *sets,
            ]
        )
        if rc != 0:
            return rc
    rows = list(csv.DictReader(csv_path.open()))
    lines = [
        "# Link loss: Belief Sharing with uncalibrated sensors under message loss",
        "",
        f"Command: `.venv/bin/python benchmarks/bench_linkloss.py --out {args.out}` ({datetime.date.today()}, "
        f"2-core machine). Seeds {args.seeds} on each built-in map (30 paired trials per point), 3 robots. Loss is "
        "drawn on each robot's receive path (swarm/linkloss.py); a partition cuts robot 1 off from the others "
        "during [30 s, 90 s) of simulated time. A robot that waits for a lost belief stops waiting after "
        "share_timeout_s (90 s) and decides on what it has.",
        "",
        "| point | success | 95 % interval | median error (m) | median iterations | median t_sim (s) "
        "| messages dropped (median per run) | runs that ended by declaration |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for tag, _, _ in POINTS:
        sel = [r for r in rows if r["tag"] == tag and r["status"] == "ok"]
        k, n = sum(r["success"] == "True" for r in sel), len(sel)
        lo, hi = wilson(k, n)
        lines.append(
            f"| {tag} | {k}/{n} = {100 * k / max(n, 1):.0f} % | [{100 * lo:.0f}, {100 * hi:.0f}] | "
            f"{statistics.median(float(r['error_m']) for r in sel):.2f} | "
            f"{statistics.median(int(r['iterations']) for r in sel):.0f} | "
            f"{statistics.median(float(r['t_sim_s']) for r in sel):.0f} | "
            f"{statistics.median(int(r['messages_dropped']) for r in sel):.0f} | "
            f"{sum(r['declared'] == 'True' for r in sel)}/{n} |"
        )
        print(lines[-1], flush=True)
    lines += [
        "",
        "## The swarm confirms the batch figure",
        "",
        f"One `swarm-up` run per point ({args.swarm_map}, seed {args.swarm_seed}, full mission), against the batch "
        "runtime on the same seed: the receive-side model draws in the same order in both, so the records "
        "must be identical (wall times aside).",
        "",
        "| point | swarm error (m) | batch error (m) | dropped (swarm / batch) | iterations | identical record |",
        "|---|---|---|---|---|---|",
    ]
    for tag, overrides, flags in POINTS:
        record, _, _ = swarm_up(["--map", args.swarm_map, "--seed", str(args.swarm_seed), *flags])
        batch, _ = run_mission(MissionConfig(map=args.swarm_map, seed=args.swarm_seed, **overrides))
        same = {k: v for k, v in record.items() if k not in VOLATILE} == {
            k: v for k, v in batch.items() if k not in VOLATILE
        }
        lines.append(
            f"| {tag} | {record['error_m']:.2f} | {batch['error_m']:.2f} | "
            f"{record['messages_dropped']} / {batch['messages_dropped']} | {record['iterations']} | "
            f"{'yes' if same else '**no**'} |"
        )
        print(lines[-1], flush=True)
    return emit(lines, out / "README.md")


if __name__ == "__main__":
    sys.exit(main())
