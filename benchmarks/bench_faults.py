"""Faulty robots (reliability): one robot of M with a stuck sensor, a sensor of reversed polarity,
or a poisoned belief (zero within 0.5 m of the true source), against the fault-free team — with
the paper's product of experts and with the robust fusion option. Belief Sharing, uncalibrated,
seeds 0–9 on each built-in map (30 paired trials per cell). Batch runtime through gsl-bench
(resumable), then a markdown table.

    .venv/bin/python benchmarks/bench_faults.py --out docs/results/faults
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

from tables import emit  # noqa: E402

from tools.bench import main as gsl_bench  # noqa: E402
from tools.report import wilson_interval  # noqa: E402

FAULTS = ("none", "stuck", "reversed", "poison")
FUSIONS = ("poe", "robust")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="0-9")
    ap.add_argument("--teams", default="3,5")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--faulty", type=int, default=1, help="id of the faulty robot")
    ap.add_argument("--out", default="docs/results/faults")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "faults.csv"
    for team in args.teams.split(","):
        for fault in FAULTS:
            for fusion in FUSIONS:
                sets = [f"--set=robot.fusion.mode={fusion}"]
                if fault != "none":
                    sets.append(f"--set=faults={args.faulty}:{fault}")
                rc = gsl_bench(
                    [
                        "--out",
                        str(path),
                        "--jobs",
                        str(args.jobs),
                        "--seeds",
                        args.seeds,
                        "--robots",
                        team,
                        "--methods",
                        "belief-sharing",
                        "--sensors",
                        "uncalibrated",
                        "--tag",
                        f"{fault}-{fusion}",
                        *sets,
                    ]
                )
                if rc != 0:
                    return rc
    rows = [r for r in csv.DictReader(path.open()) if r["status"] == "ok"]
    lines = [
        "# Faulty robots: plain product of experts against robust fusion",
        "",
        f"Command: `.venv/bin/python benchmarks/bench_faults.py --out {args.out}` ({datetime.date.today()}, "
        f"2-core machine). Belief Sharing, uncalibrated sensors, seeds {args.seeds} on each built-in map "
        f"(30 paired trials per cell); robot {args.faulty} is the faulty one. *stuck*: the sensor reads the "
        "clean-air voltage forever; *reversed*: it reports supply − output (rises when the gas falls); "
        "*poison*: the robot shares its belief with zero probability within 0.5 m of the true source (an "
        "adversary that knows the truth). *robust*: experts floored at 20 nats below their maximum; an "
        "expert whose Bhattacharyya overlap with the product of the others is below 0.05, or that sits on "
        "its floor at the others' MAP cell or under ≥ 20 % of their mass, is left out, and stays out for the "
        "rest of the mission (sticky; at most a minority; swarm/fusion.py). Every robot also runs the sensor health check (20 bit-identical readings = stuck "
        "→ it shares the prior).",
        "",
        "| robots | fault | fusion | success | 95 % interval | median error (m) | vs fault-free, same fusion (points) |",
        "|---|---|---|---|---|---|---|",
    ]
    for team in args.teams.split(","):
        base = {}
        for fault in FAULTS:
            for fusion in FUSIONS:
                sel = [r for r in rows if r["tag"] == f"{fault}-{fusion}" and r["robots"] == team]
                k, n = sum(r["success"] == "True" for r in sel), len(sel)
                if not n:
                    continue
                rate = 100 * k / n
                if fault == "none":
                    base[fusion] = rate
                lo, hi = wilson_interval(k, n)
                delta = "" if fault == "none" else f"{rate - base.get(fusion, float('nan')):+.0f}"
                lines.append(
                    f"| {team} | {fault} | {fusion} | {k}/{n} = {rate:.0f} % | [{100 * lo:.0f}, {100 * hi:.0f}] | "
                    f"{statistics.median(float(r['error_m']) for r in sel):.2f} | {delta} |"
                )
                print(lines[-1], flush=True)
    return emit(lines, out / "README.md")


if __name__ == "__main__":
    sys.exit(main())
