"""Where the mismatch design's time goes (issue 26: the whole design in ≤ 20 min on 2 cores): for
each method setting of docs/results/mismatch/results.csv, batch missions on the built-in maps
(no mismatch, dev seeds), their wall time split into the build (``build_mission``: the world's
gas warm-up, the robots' knowledge from the cache), the world's step (gas and kinematics,
``World.step`` and ``World.sense``), the robots' own step (``Robot.step``: sensing, the method,
planning) and the rest of the flight (the node machines, the in-process bus, the wire codec). The
flight's parts are per simulated second, so they project onto the design's own flight times:
results.csv's ``t_sim_s`` summed per setting, and the build once per mission.

    .venv/bin/python benchmarks/bench_design_time.py --out docs/benchmarks-design-time.md

Each mission runs once untimed first (plume tables and winds cached, numba compiled), then timed.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import platform
import sys
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tables import emit  # noqa: E402

import swarm.robot  # noqa: E402
import world.simulation  # noqa: E402
from tools.batch import build_mission, run_mission  # noqa: E402
from tools.mission import PRESETS, MissionConfig, apply_overrides  # noqa: E402

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results" / "mismatch" / "results.csv"
MAPS = ("lab", "office", "warehouse", "wind_tunnel")
# (label, method, preset, the results.csv tag)
SETTINGS = (
    ("Belief Sharing, defaults", "belief-sharing", "default", ""),
    ("Belief Sharing, paper", "belief-sharing", "paper", "paper"),
    ("Belief Sharing, ensemble-region", "belief-sharing", "ensemble-region", "ensemble-region"),
    ("Measurement Aggregation", "measurement-aggregation", "default", ""),
    ("surge-cast", "surge-cast", "default", ""),
    ("infotaxis", "infotaxis", "default", ""),
)
PARTS = ("world", "robots", "rest")  # of the flight, after the build


class Timers:
    """Seconds spent in World.step + World.sense and in Robot.step, by wrapping them."""

    def __init__(self):
        self.world = 0.0
        self.robots = 0.0
        for cls, name, part in (
            (world.simulation.World, "step", "world"),
            (world.simulation.World, "sense", "world"),
            (swarm.robot.Robot, "step", "robots"),
        ):
            setattr(cls, name, self._wrap(getattr(cls, name), part))

    def _wrap(self, fn, part: str):
        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                setattr(self, part, getattr(self, part) + time.perf_counter() - t0)

        return timed

    def reset(self) -> None:
        self.world = self.robots = 0.0


def fly(timers: Timers, method: str, preset: str, map_name: str, seed: int) -> dict:
    """One mission's seconds: its build (the world's gas warm-up, the robots' knowledge from the
    cache) and, per part, its flight."""
    config = apply_overrides(MissionConfig(map=map_name, seed=seed, method=method), PRESETS[preset])
    run_mission(config)  # caches and compilation
    t0 = time.perf_counter()
    mission = build_mission(config)
    build = time.perf_counter() - t0
    timers.reset()
    t0 = time.perf_counter()
    record, _ = run_mission(config, mission=mission)
    flight = time.perf_counter() - t0
    return {
        "sim_s": float(record["t_sim_s"]),
        "build": build,
        "world": timers.world,
        "robots": timers.robots,
        "rest": flight - timers.world - timers.robots,
    }


def design_sim_seconds(path: Path) -> dict[tuple[str, str], tuple[int, float]]:
    """(method, tag) → (missions, Σ t_sim_s) of the committed design."""
    out: dict[tuple[str, str], list[float]] = defaultdict(lambda: [0, 0.0])
    with path.open() as f:
        for row in csv.DictReader(f):
            entry = out[(row["method"], row["tag"])]
            entry[0] += 1
            entry[1] += float(row["t_sim_s"])
    return {k: (int(v[0]), v[1]) for k, v in out.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=2, help="dev seeds 0 .. N-1 per map (default 2)")
    ap.add_argument("--cores", type=int, default=2, help="cores the design's projection divides by")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    timers = Timers()
    design = design_sim_seconds(RESULTS)
    rows, total = [], {p: 0.0 for p in ("build", *PARTS)}
    for label, method, preset, tag in SETTINGS:
        flights = [fly(timers, method, preset, m, s) for m in MAPS for s in range(args.seeds)]
        sim = sum(f["sim_s"] for f in flights)
        build = sum(f["build"] for f in flights) / len(flights)  # s per mission
        per = {p: 1000.0 * sum(f[p] for f in flights) / sim for p in PARTS}  # ms per simulated s
        n, t_sim = design[(method, tag)]
        minutes = {"build": n * build / 60.0, **{p: per[p] * t_sim / 1000.0 / 60.0 for p in PARTS}}
        for p, v in minutes.items():
            total[p] += v
        print(f"{label}: build {build:.2f} s, {sum(per.values()):.1f} ms per simulated s", file=sys.stderr, flush=True)
        rows.append(
            [
                label,
                str(len(flights)),
                f"{build:.2f}",
                *(f"{per[p]:.1f}" for p in PARTS),
                f"{t_sim / n:.0f}",
                f"{sum(minutes.values()):.1f}",
            ]
        )
    core_min = sum(total.values())
    rows.append(
        [
            "**the design, projected (core-min)**",
            "",
            *(f"{total[p]:.1f} ({100 * total[p] / core_min:.0f} %)" for p in ("build", *PARTS)),
            "",
            f"**{core_min:.1f}** (≈ {core_min / args.cores:.0f} min on {args.cores} cores)",
        ]
    )
    header = [
        "setting",
        "missions timed",
        "build, s per mission (the gas warm-up, the knowledge)",
        "world, ms per simulated s (gas, kinematics)",
        "robots, ms per simulated s (Robot.step)",
        "rest, ms per simulated s (machines, bus, wire)",
        "design's mean simulated s",
        "design core-min (projected)",
    ]
    intro = (
        f"# Where the mismatch design's time goes\n\n"
        f"`{' '.join(['.venv/bin/python', 'benchmarks/bench_design_time.py', *(argv if argv is not None else sys.argv[1:])])}`"
        f" — {datetime.date.today().isoformat()}, {platform.processor() or platform.machine()}, Python "
        f"{platform.python_version()}. Missions: no mismatch on {', '.join(MAPS)}, dev seeds 0–{args.seeds - 1}, "
        "uncalibrated, each flown once untimed first. The projection: each setting's build × its missions "
        "in the committed design (docs/results/mismatch/results.csv, both sensor settings), plus each "
        "part's cost per simulated second × the simulated seconds that design flew.\n"
    )
    table = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    table += ["| " + " | ".join(r) + " |" for r in rows]
    return emit([intro, *table], args.out)


if __name__ == "__main__":
    raise SystemExit(main())
