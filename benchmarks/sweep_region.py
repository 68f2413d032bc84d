"""The credible region's spread (``robot.wind.region_m``, ``robot.wind.region_net``;
docs/mismatch.md §8) measured on the dev kinds and dev seeds only, where it is chosen.

Flies Belief Sharing with ``--preset ensemble-walls`` (both sensor settings) on every dev kind of
tools/mission/mismatch.py and without a mismatch on the built-in maps, and for each mission draws
the lead robot's 90 % region from its final belief spread by σ = region_m · e, e its relative wind
error (``raw``: √(1 − wind fit); ``net``: less the instrument's noise), for every region_m of the
grid. The spread touches the reported region only (the robots plan, stop and declare on their
belief as before), so one flight gives every curve; at region_m = 0 the region is the record's own,
which the sweep checks mission by mission.

    .venv/bin/python benchmarks/sweep_region.py --out docs/region/region-sweep.csv

Writes one row per mission, error and region_m (resumable: missions already in OUT are kept);
:func:`choose` (tested by tests/tools/test_region_sweep.py) picks the setting from that file.
"""

from __future__ import annotations

import argparse
import csv
import os
import statistics
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from swarm import fusion  # noqa: E402
from swarm.methods.base import CREDIBLE_MASS  # noqa: E402
from swarm.wind_weighting import region_sigma_m  # noqa: E402
from tools.batch import run_mission  # noqa: E402
from tools.bench import THREAD_ENV, RunSpec, design, limit_threads, mission_config, parse_seeds  # noqa: E402
from tools.mission import preset_overrides  # noqa: E402
from tools.mission.mismatch import select  # noqa: E402
from tools.mission.record import source_cell  # noqa: E402
from tools.progress import LineProgress  # noqa: E402

PRESET = "ensemble-walls"
ERRORS = ("raw", "net")  # the relative wind error: √(1 − wind fit), or less the instrument's noise
COLUMNS = (
    "mismatch",
    "map",
    "seed",
    "sensors",
    "success",
    "error_m",
    "wind_fit",
    "error",
    "region_m",
    "sigma_m",
    "area_m2",
    "contains",
)
# the rule (docs/mismatch.md §8): a 90 % region should hold the source in 90 % of the dev missions
# pooled (every dev kind and no mismatch), and without a mismatch in no more than 95 % of them
TARGET = 0.90
NONE_MAX = 0.95


def sweep_rows(spec: RunSpec, scales: list[float], cache_dir: str | None) -> list[dict]:
    """Fly one mission; one row per error formula and region_m of ``scales`` for its lead robot's
    region."""
    record, mission = run_mission(mission_config(spec), cache_dir=cache_dir)
    robots = sorted(mission.robots, key=lambda r: r.id)
    lead = next((r for r in robots if r.estimate()[1]), robots[0])
    method = lead.method
    wind = method.wind_weighting
    truth = source_cell(mission.grid, mission.source_xy)
    final = method.final_belief()
    rows = []
    for error in ERRORS:
        e = None if wind is None else wind.model_error(net=error == "net")
        for scale in scales:
            sigma = region_sigma_m(scale, e)
            belief = fusion.spread_belief(final, mission.grid, sigma)
            cells = fusion.credible_region(belief, CREDIBLE_MASS)
            contains = bool(truth in set(cells.tolist()))
            if scale == 0.0 and contains != record["credible_contains_source"]:
                raise AssertionError(f"{spec.label()}: the region at region_m = 0 is not the record's")
            rows.append(
                {
                    "mismatch": spec.mismatch,
                    "map": spec.map,
                    "seed": spec.seed,
                    "sensors": spec.sensors,
                    "success": record["success"],
                    "error_m": record["error_m"],
                    "wind_fit": "" if record["wind_fit"] is None else record["wind_fit"],
                    "error": error,
                    "region_m": scale,
                    "sigma_m": round(sigma, 4),
                    "area_m2": round(float(cells.size * mission.grid.cell_size_m**2), 4),
                    "contains": contains,
                }
            )
    return rows


def mission_key(row: dict) -> tuple[str, str, str, str]:
    return (row["mismatch"], row["map"], str(row["seed"]), row["sensors"])


def cover_by_group(rows: list[dict], error: str, scale: float) -> dict[str, tuple[int, int]]:
    """(holds, missions) of the region at (``error``, ``scale``) per kind ("" = no mismatch, the
    maps pooled)."""
    out: dict[str, tuple[int, int]] = {}
    for r in rows:
        if r["error"] != error or float(r["region_m"]) != scale:
            continue
        held, n = out.get(r["mismatch"], (0, 0))
        out[r["mismatch"]] = (held + (str(r["contains"]) == "True"), n + 1)
    return out


def pooled(groups: dict[str, tuple[int, int]]) -> float:
    return sum(h for h, _ in groups.values()) / sum(n for _, n in groups.values())


def best_scale(rows: list[dict], error: str) -> float:
    """region_m whose pooled cover is closest to TARGET, with no mismatch at most NONE_MAX (the
    smaller on a tie)."""
    scales = sorted({float(r["region_m"]) for r in rows if r["error"] == error})

    def score(scale: float) -> tuple[bool, float, float]:
        groups = cover_by_group(rows, error, scale)
        held, n = groups.get("", (0, 1))
        return (held / n > NONE_MAX, round(abs(pooled(groups) - TARGET), 9), scale)

    return min(scales, key=score)


def choose(rows: list[dict]) -> tuple[str, float]:
    """(error, region_m): each error formula's :func:`best_scale`, then the one whose worst group
    (a dev kind, or no mismatch) is covered best there; ``net`` on a tie."""

    def worst(error: str) -> float:
        return min(h / n for h, n in cover_by_group(rows, error, best_scale(rows, error)).values())

    error = max(sorted(ERRORS, key=lambda e: e != "net"), key=worst)
    return error, best_scale(rows, error)


def report(rows: list[dict], source: str) -> list[str]:
    """The sweep's table (Markdown): per error formula and region_m, the region's cover per group
    and pooled, and the median region; the chosen setting marked."""
    chosen = choose(rows)
    groups = sorted({r["mismatch"] for r in rows}, key=lambda g: (g != "", g))
    seeds = sorted({int(r["seed"]) for r in rows})
    out = [
        "# The credible region's spread, chosen on the dev kinds and seeds",
        "",
        f"Made by `benchmarks/sweep_region.py` from `{source}`: Belief Sharing, `--preset {PRESET}`, both sensor"
        f" settings, dev seeds {seeds[0]}–{seeds[-1]}, every dev kind and no mismatch on the built-in maps"
        " (docs/mismatch.md §8). A cell is *missions whose 90 % region holds the source / missions*, the region"
        " drawn from the lead robot's final belief spread by σ = region_m · e (*raw* e = √(1 − wind fit), *net*"
        " less the instrument's noise). The rule: the pooled cover closest to 90 % with no mismatch at most 95 %,"
        f" then the formula whose worst group is covered best: **{chosen[0]}, region_m = {chosen[1]:g} m**.",
        "",
        "| error | region_m (m) | pooled | median region m² | " + " | ".join(g or "no mismatch" for g in groups) + " |",
        "|---|---|---|---|" + "---|" * len(groups),
    ]
    for error in ERRORS:
        for scale in sorted({float(r["region_m"]) for r in rows if r["error"] == error}):
            cover = cover_by_group(rows, error, scale)
            areas = [float(r["area_m2"]) for r in rows if r["error"] == error and float(r["region_m"]) == scale]
            mark = "**" if (error, scale) == chosen else ""
            cells = [f"{cover[g][0]}/{cover[g][1]}" for g in groups]
            out.append(
                f"| {mark}{error}{mark} | {mark}{scale:g}{mark} | {pooled(cover):.1%} | {statistics.median(areas):.2f} | "
                + " | ".join(cells)
                + " |"
            )
    return out


def read_rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _plan(args: argparse.Namespace) -> list[RunSpec]:
    overrides = preset_overrides(PRESET)
    seeds = parse_seeds(args.seeds)
    sensors = ["uncalibrated", "calibrated"]
    kinds = design([], seeds, ["belief-sharing"], sensors, [3], PRESET, overrides, mismatches=select(args.kinds))
    maps = [m for m in args.maps.split(",") if m]
    return kinds + (design(maps, seeds, ["belief-sharing"], sensors, [3], PRESET, overrides) if maps else [])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kinds", default="dev", help="mismatch kinds (dev only: this is where region_m is chosen)")
    ap.add_argument("--maps", default="lab,office,warehouse,wind_tunnel", help="no-mismatch maps ('' for none)")
    ap.add_argument("--seeds", default="dev", help="'dev' (0-9) or dev seeds as ranges and lists, e.g. 0-4,7")
    ap.add_argument("--scales", default="0,0.1,0.2,0.3,0.4,0.5,0.6,0.8,1,1.25,1.5,2,2.5,3", help="region_m values (m)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--cache-dir", default=None)
    ap.add_argument("--out", default="docs/region/region-sweep.csv")
    args = ap.parse_args(argv)
    scales = [float(s) for s in args.scales.split(",")]
    if 0.0 not in scales:
        ap.error("--scales must hold 0 (the record's own region, which the sweep checks)")
    out = Path(args.out)
    done = {mission_key(r) for r in read_rows(out)}
    todo = [s for s in _plan(args) if (s.mismatch, s.map, str(s.seed), s.sensors) not in done]
    out.parent.mkdir(parents=True, exist_ok=True)
    fresh = not out.exists()
    progress = LineProgress(len(todo), "missions")
    for name in THREAD_ENV:
        os.environ[name] = "1"
    with (
        out.open("a", newline="") as f,
        ProcessPoolExecutor(max_workers=args.jobs, mp_context=get_context("spawn"), initializer=limit_threads) as pool,
    ):
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        if fresh:
            writer.writeheader()
        futures = [pool.submit(sweep_rows, s, scales, args.cache_dir) for s in todo]
        for fut in as_completed(futures):
            writer.writerows(fut.result())
            f.flush()
            progress.update()
    progress.close()
    rows = read_rows(out)
    out.with_suffix(".md").write_text("\n".join(report(rows, out.as_posix())) + "\n")
    chosen = choose(rows)
    for error in ERRORS:
        for scale in sorted({float(r["region_m"]) for r in rows if r["error"] == error}):
            groups = cover_by_group(rows, error, scale)
            cells = " ".join(f"{g or 'none'}={h}/{n}" for g, (h, n) in sorted(groups.items()))
            mark = " (chosen)" if (error, scale) == chosen else ""
            print(f"{error} region_m={scale:g}{mark}: pooled {pooled(groups):.3f} {cells}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
