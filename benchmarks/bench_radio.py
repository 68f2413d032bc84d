"""Range-limited radios (docs/radio.md): success, mission time and bytes of Belief Sharing
(uncalibrated) when a robot hears only the peers within a range — shortened by every wall between
them — and shares reach the rest by relays, against full communication (everyone hears everyone),
for teams of M robots. Batch runtime (swarm ≡ batch is tested: tests/integration/test_swarm.py),
paired trials, through gsl-bench (resumable: rows already in OUT/radio.csv are kept).

    .venv/bin/python benchmarks/bench_radio.py --out docs/results/radio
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

FULL = "full"  # the tag of full communication


def radio_tag(range_m: float) -> str:
    return FULL if range_m == 0 else f"range-{range_m:g}m"


def parse_teams(text: str) -> list[tuple[int, str]]:
    """``"3,8,16:100-104"`` → [(3, default seeds), (8, ...), (16, "100-104")]."""
    out = []
    for item in text.split(","):
        team, _, seeds = item.partition(":")
        out.append((int(team), seeds))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument(
        "--teams", default="3,8,16:100-104,32:100-104", help="team sizes, each with its seeds if not --seeds"
    )
    ap.add_argument("--seeds", default="100-109", help="test seeds (nothing is tuned on them)")
    ap.add_argument("--maps", default="warehouse,office")
    ap.add_argument("--ranges", default="0,4,2", help="radio ranges in m (0: full communication)")
    ap.add_argument("--wall-factor", type=float, default=0.5)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default="docs/results/radio")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "radio.csv"
    for team, seeds in parse_teams(args.teams):
        for range_m in (float(r) for r in args.ranges.split(",")):
            sets = (
                []
                if range_m == 0
                else [f"--set=link_range_m={range_m:g}", f"--set=link_wall_factor={args.wall_factor:g}"]
            )
            rc = gsl_bench(
                [
                    *("--out", str(path), "--jobs", str(args.jobs), "--seeds", seeds or args.seeds),
                    *("--maps", args.maps, "--robots", str(team)),
                    *("--methods", "belief-sharing", "--sensors", "uncalibrated", "--tag", radio_tag(range_m), *sets),
                ]
            )
            if rc != 0:
                return rc
    rows = [r for r in csv.DictReader(path.open()) if r["status"] == "ok"]
    return emit(report(rows, args), out / "README.md")


def report(rows: list[dict], args, date: str | None = None) -> list[str]:
    """The markdown report of ``rows`` (radio.csv): one line per team × radio, against full
    communication on the same trials."""
    lines = [
        "# Range-limited radios: Belief Sharing over relays against full communication",
        "",
        f"Command: `.venv/bin/python benchmarks/bench_radio.py --teams {args.teams} --seeds {args.seeds} "
        f"--maps {args.maps} --ranges {args.ranges} --wall-factor {args.wall_factor:g} --out {args.out}` "
        f"({date or datetime.date.today()}, 2-core machine). Belief Sharing, uncalibrated sensors, test seeds "
        "(nothing was tuned on them), batch runtime, paired trials: every radio of a team flies the same "
        f"(map, seed) trials. A robot hears a peer within the range, multiplied by {args.wall_factor:g} for "
        "every wall (shelf, partition) between them; every share heard for the first time is relayed once, "
        "and a share that arrives twice is fused once (docs/radio.md).",
        "",
        "Bytes per robot: *Zenoh* is what the swarm's mesh carries (each publication times the team's other "
        "robots, relays included); *air* is each publication once, what a broadcast radio transmits "
        "(full communication: Zenoh ÷ (M − 1)). *Unheard*: peer messages from beyond the range, median "
        "per mission. *Share timeouts*: iterations decided after waiting 90 s without every peer's belief, summed. "
        "*Declared*: missions whose lead declared before the 900 s limit (the others count their final estimate).",
        "",
        "| robots | radio | trials | success | 95 % interval | declared | median time (s) | time vs full (median of "
        "pairs) | Zenoh MB per robot | air kB per robot | relays per robot | unheard | share timeouts |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    teams = sorted({int(r["robots"]) for r in rows})
    tags = [radio_tag(float(r)) for r in args.ranges.split(",")]
    for team in teams:
        full = {(r["map"], r["seed"]): r for r in rows if int(r["robots"]) == team and r["tag"] == FULL}
        for tag in tags:
            sel = [r for r in rows if int(r["robots"]) == team and r["tag"] == tag]
            if sel:
                lines.append(_row(team, tag, sel, full))
    lines.append("")
    return lines


def _air_bytes(r: dict) -> float:
    """A row's bytes on the air: counted with a radio, the mesh bytes ÷ (M − 1) without one."""
    if r["radio_air_bytes"] not in ("", None):
        return float(r["radio_air_bytes"])
    return float(r["bytes_sent_total"]) / max(int(r["robots"]) - 1, 1)


def _row(team: int, tag: str, sel: list[dict], full: dict[tuple[str, str], dict]) -> str:
    k, n = sum(r["success"] == "True" for r in sel), len(sel)
    lo, hi = wilson_interval(k, n)
    ratios = [
        float(r["t_sim_s"]) / float(full[r["map"], r["seed"]]["t_sim_s"]) for r in sel if (r["map"], r["seed"]) in full
    ]
    zenoh = statistics.median(float(r["bytes_sent_total"]) / team for r in sel) / 1e6
    air = statistics.median(_air_bytes(r) / team for r in sel) / 1e3
    relays = statistics.median(float(r["radio_relays"] or 0) / team for r in sel)
    unheard = [int(r["radio_unheard"] or 0) for r in sel]
    timeouts = sum(int(r["share_timeouts"] or 0) for r in sel)
    return (
        f"| {team} | {tag} | {n} | {k}/{n} = {100 * k / n:.0f} % | [{100 * lo:.0f}, {100 * hi:.0f}] | "
        f"{sum(r['declared'] == 'True' for r in sel)}/{n} | "
        f"{statistics.median(float(r['t_sim_s']) for r in sel):.0f} | "
        f"{statistics.median(ratios):.2f}× | {zenoh:.2f} | {air:.0f} | {relays:.0f} | "
        f"{statistics.median(unheard):.0f} | {timeouts} |"
    )


if __name__ == "__main__":
    sys.exit(main())
