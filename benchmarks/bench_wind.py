"""Wind solve and cache-load times for every built-in map; prints a markdown table.

Run: .venv/bin/python benchmarks/bench_wind.py [--repeats N]
The first solve of a process includes numba's compile/cache-load time (reported separately).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time

from world.geometry import rasterize
from world.maps import builtin_map_names, resolve_map
from world.wind import WindParams, load_wind, save_wind, solve_wind_report, wind_cache_key, wind_cache_path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5, help="cache loads per map (median reported)")
    args = ap.parse_args()
    params = WindParams()
    rows = []
    with tempfile.TemporaryDirectory() as cache_dir:
        t0 = time.perf_counter()
        solve_wind_report(rasterize(resolve_map("office")), WindParams(max_steps=250))  # warm numba
        warm = time.perf_counter() - t0
        for name in builtin_map_names():
            spec = resolve_map(name)
            grid = rasterize(spec)
            t0 = time.perf_counter()
            field, rep = solve_wind_report(grid, params)
            solve_s = time.perf_counter() - t0
            save_wind(wind_cache_path(spec, params, cache_dir), wind_cache_key(spec, params), field)
            loads = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                load_wind(spec, params, cache_dir)
                loads.append(time.perf_counter() - t0)
            inflow, outflow = field.boundary_fluxes_m2ps()
            rows.append(
                (
                    name,
                    grid.shape,
                    rep,
                    solve_s,
                    statistics.median(loads),
                    inflow,
                    outflow,
                    float(abs(field.divergence_per_s()).max()),
                )
            )
    print(f"params: {params}\n")
    print(f"numba warm-up (compile or load from numba cache, plus 250 steps): {warm:.2f} s\n")
    print(
        "| map | grid | Re_H | τ | steps | residual | converged | LBM s | projection s | solve s | "
        "cache load ms | max|div| 1/s | in / out m²/s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, shape, rep, solve_s, load_s, inflow, outflow, div in rows:
        print(
            f"| {name} | {shape[0]}×{shape[1]} | {rep.reynolds:.0f} | {rep.tau:.4f} | {rep.steps} | "
            f"{rep.residual:.2e} | {rep.converged} | {rep.lbm_wall_s:.1f} | {rep.projection_wall_s:.2f} | "
            f"{solve_s:.1f} | {1000 * load_s:.1f} | {div:.1e} | {inflow:.3f} / {outflow:.3f} |"
        )


if __name__ == "__main__":
    main()
