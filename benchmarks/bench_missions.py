"""Mission benchmark: success rate, error and wall time of batch missions for every method ×
sensor setting on every built-in map, over a range of seeds (the paired design of docs/results/README.md at
small scale; the full 360-run experiment is gsl-bench's). Prints markdown; --out writes it.

    .venv/bin/python benchmarks/bench_missions.py --seeds 0-2 --out docs/benchmarks-missions.md
"""

from __future__ import annotations

import argparse
import datetime
import itertools
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from tables import emit  # noqa: E402

from swarm.methods import paper_methods  # noqa: E402

METHODS = paper_methods()
from tools.batch import run_mission  # noqa: E402
from tools.mission import SENSOR_SETTINGS, MissionConfig  # noqa: E402
from world.maps import builtin_map_names  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="0-2", help="inclusive range a-b")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    lo, hi = (int(v) for v in args.seeds.split("-"))
    seeds = range(lo, hi + 1)
    lines = [
        "# Mission benchmark (batch runtime, 3 robots)",
        "",
        f"Command: `.venv/bin/python benchmarks/bench_missions.py --seeds {args.seeds}"
        f"{' --out ' + args.out if args.out else ''}` ({datetime.date.today()}, 2-core machine). "
        "Success: error ≤ 0.5 m. Wall time per mission includes building the world (80 s gas warm-up) "
        "and loading the cached wind and plume table.",
        "",
        "| map | method | sensors | success | median error (m) | median iterations | median t_sim (s) | median wall (s) | max wall (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, method, sensors in itertools.product(builtin_map_names(), METHODS, SENSOR_SETTINGS):
        recs = [run_mission(MissionConfig(map=name, method=method, sensors=sensors, seed=s))[0] for s in seeds]
        lines.append(
            f"| {name} | {method} | {sensors} | {sum(r['success'] for r in recs)}/{len(recs)} | "
            f"{statistics.median(r['error_m'] for r in recs):.2f} | "
            f"{statistics.median(r['iterations'] for r in recs):.0f} | "
            f"{statistics.median(r['t_sim_s'] for r in recs):.0f} | "
            f"{statistics.median(r['wall_s'] for r in recs):.1f} | {max(r['wall_s'] for r in recs):.1f} |"
        )
        print(lines[-1], flush=True)
    return emit(lines, args.out)


if __name__ == "__main__":
    sys.exit(main())
