"""Faulty robots (reliability): one robot of M with a stuck sensor, a sensor of reversed polarity,
or a poisoned belief (zero within 0.5 m of the true source), against the fault-free team — with
the paper's product of experts and with the robust fusion option (its defaults, swarm/fusion.py).
Belief Sharing, uncalibrated, the given seeds on each built-in map (paired trials). Batch runtime
through gsl-bench (resumable), then a markdown table.

    .venv/bin/python benchmarks/bench_faults.py --out docs/results/faults            # test seeds
    .venv/bin/python benchmarks/bench_faults.py --seeds 0-9 --out docs/results/faults/dev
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

from swarm.fusion import FusionParams  # noqa: E402
from tools.bench import main as gsl_bench  # noqa: E402
from tools.report import wilson_interval  # noqa: E402

FAULTS = ("none", "stuck", "reversed", "poison")
FUSIONS = ("poe", "robust")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="100-129", help="test seeds 100-129 (report); dev seeds 0-9 (tuning)")
    ap.add_argument("--teams", default="3")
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
    return emit(report(rows, args), out / "README.md")


def report(rows: list[dict], args, date: str | None = None) -> list[str]:
    """The markdown report of ``rows`` (faults.csv): what was flown, one line per team × fault ×
    fusion, and each team against the target (robust with a faulty robot within 10 points of the
    fault-free team with the paper's product of experts)."""
    p = FusionParams()
    which = "test seeds (nothing was tuned on them)" if args.seeds == "100-129" else "dev seeds (tuning)"
    n_maps = len({r["map"] for r in rows})
    lines = [
        "# Faulty robots: plain product of experts against robust fusion",
        "",
        f"Command: `.venv/bin/python benchmarks/bench_faults.py --seeds {args.seeds} --out {args.out}` "
        f"({date or datetime.date.today()}, 2-core machine). Belief Sharing, uncalibrated sensors, {which} "
        f"{args.seeds} on each of the {n_maps} built-in maps (paired trials); robot {args.faulty} is the "
        "faulty one. *stuck*: the sensor reads the clean-air voltage forever; *reversed*: it reports "
        "supply − output (rises when the gas falls); *poison*: the robot shares its belief with zero "
        "probability within 0.5 m of the true source (an adversary that knows the truth). *robust*: "
        f"experts floored at {p.floor_nats:g} nats below their maximum; two experts disagree when their "
        f"Bhattacharyya overlap is below {p.reject_overlap:g} or one sits on its floor at the other's MAP "
        f"cell or under ≥ {p.reject_mass:g} of its mass; the expert in the most disagreements is left out "
        f"(blame `{p.blame}`), and one left out in {p.distrust_after} iterations stays out (at most a "
        "minority; swarm/fusion.py). Every robot also runs the sensor health check (20 bit-identical "
        "readings = stuck → it shares the prior).",
        "",
        "| robots | fault | fusion | success | 95 % interval | median error (m) | 90 % region holds the source "
        "| vs fault-free, same fusion (points) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    rates: dict[tuple[str, str, str], float] = {}
    for team in args.teams.split(","):
        for fault in FAULTS:
            for fusion in FUSIONS:
                sel = [r for r in rows if r["tag"] == f"{fault}-{fusion}" and r["robots"] == team]
                if sel:
                    rates[team, fault, fusion] = 100 * sum(r["success"] == "True" for r in sel) / len(sel)
                    lines.append(_row(team, fault, fusion, sel, rates.get((team, "none", fusion))))
    lines.append("")
    for team in args.teams.split(","):
        free = rates.get((team, "none", "poe"))
        gaps = {
            f: rates[team, f, "robust"] - free for f in FAULTS[1:] if free is not None and (team, f, "robust") in rates
        }
        if gaps:
            verdict = "met" if all(g >= -10 for g in gaps.values()) else "not met"
            said = ", ".join(f"{f} {g:+.0f}" for f, g in gaps.items())
            lines.append(
                f"- **{team} robots, one faulty**, robust against the fault-free team with plain PoE "
                f"({free:.0f} %): {said} points; the target (within 10 points) is **{verdict}**."
            )
    return lines


def _row(team: str, fault: str, fusion: str, sel: list[dict], free_rate: float | None) -> str:
    """One table line: a cell's success, interval, median error, credible cover, and its gap to
    the fault-free team with the same fusion."""
    k, n = sum(r["success"] == "True" for r in sel), len(sel)
    rate = 100 * k / n
    lo, hi = wilson_interval(k, n)
    delta = "" if fault == "none" or free_rate is None else f"{rate - free_rate:+.0f}"
    cover = sum(r["credible_contains_source"] == "True" for r in sel)
    return (
        f"| {team} | {fault} | {fusion} | {k}/{n} = {rate:.0f} % | [{100 * lo:.0f}, {100 * hi:.0f}] | "
        f"{statistics.median(float(r['error_m']) for r in sel):.2f} | {cover}/{n} | {delta} |"
    )


if __name__ == "__main__":
    sys.exit(main())
