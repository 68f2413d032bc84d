"""Gas (filament model) benchmark: step time vs live filaments, concentration-query time vs query
count, a 600 s trial with three robots' queries at every step, and the physics checks quoted in
docs/gas.md (closed-form match, intermittency). Prints markdown; --out writes it to a file.

    .venv/bin/python benchmarks/bench_gas.py --out docs/benchmarks-gas.md
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
from scipy import special

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from world.filaments import FilamentParams, FilamentState, concentration, simulate, step, warm_up  # noqa: E402
from world.flow import WindField  # noqa: E402
from world.geometry import rasterize  # noqa: E402
from world.maps import resolve_map  # noqa: E402
from world.wind import load_wind  # noqa: E402


def get_wind(spec, grid):
    t = time.perf_counter()
    wind = load_wind(spec)
    return wind, f"`world.wind.load_wind` (LBM; loaded/solved in {time.perf_counter() - t:.1f} s)"


def random_state(grid, n, rng):
    free = np.argwhere(~grid.solid)
    cells = free[rng.choice(free.shape[0], n)]
    pts = (cells[:, ::-1] + rng.uniform(0.05, 0.95, (n, 2))) * grid.cell_size_m
    return FilamentState(
        positions_m=pts, sigma2_m2=rng.uniform(0.01, 0.02, n), mass_ppm_m2=np.full(n, 0.2), ids=np.arange(n)
    )


def best_of(fn, reps):
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def bench_kernel(wind, grid, source, lines):
    rng = np.random.default_rng(0)
    p = FilamentParams()
    lines += [
        "## Step and query time vs live filaments",
        "",
        "Median of repeated calls on the same state (release on, midpoint advection).",
        "",
        "| live filaments | step | step (euler) | conc, 3 queries | conc, 16 queries | conc, 100 queries |",
        "|---|---|---|---|---|---|",
    ]
    pe = dataclasses.replace(p, advection="euler")
    for n in (500, 2000, 5000, 20000):
        st = random_state(grid, n, rng)
        reps = 200 if n <= 5000 else 50
        ts = best_of(lambda: step(st, wind, grid, source, p, rng), reps)
        te = best_of(lambda: step(st, wind, grid, source, pe, rng), reps)
        tq = [
            best_of(lambda q=q: concentration(st, rng.uniform((0, 0), (10, 4), (q, 2)), p), reps) for q in (3, 16, 100)
        ]
        lines.append(
            f"| {n} | {ts * 1e3:.2f} ms | {te * 1e3:.2f} ms | " + " | ".join(f"{t * 1e3:.2f} ms" for t in tq) + " |"
        )
    lines.append("")


def bench_trial(wind, grid, source, lines, advection="midpoint"):
    p = FilamentParams(advection=advection)
    rng = np.random.default_rng(1)
    robots = np.array([[1.0, 1.0], [1.5, 2.0], [1.0, 3.0]])
    t = time.perf_counter()
    st = warm_up(wind, grid, source, p, rng)
    t_warm = time.perf_counter() - t
    live = []
    t = time.perf_counter()
    for _ in range(6000):
        st = step(st, wind, grid, source, p, rng)
        concentration(st, robots, p)
        live.append(st.n_live)
    t_run = time.perf_counter() - t
    live = np.array(live)
    return (
        f"| {advection} | {t_warm:.2f} s | {t_run:.2f} s | {t_run / 6000 * 1e3:.2f} ms | "
        f"{live.min()}–{int(live.mean())}–{live.max()} | {st.n_released} | {st.n_removed_outlet} | {st.n_removed_cap} |"
    )


def channel():
    grid = rasterize(resolve_map("wind_tunnel"))
    grid = dataclasses.replace(grid, solid=np.zeros_like(grid.solid))
    ny, nx = grid.shape
    return WindField(grid.cell_size_m, grid.solid, np.full((ny, nx + 1), -0.7), np.zeros((ny + 1, nx))), grid


def closed_form(points, p, source, u=0.7, virtual_origin=True):
    K = p.effective_diffusivity_m2ps
    a0 = p.initial_width_m**2 / (2 * K) if virtual_origin else 0.0
    xd = source[0] + u * a0 - points[:, 0]
    r = np.hypot(xd, points[:, 1] - source[1])
    z = u * r / (2 * K)
    return p.release_ppm_m2ps / (2 * math.pi * K) * special.k0e(z) * np.exp(u * xd / (2 * K) - z)


def physics(lines):
    wind, grid = channel()
    src = (8.0, 2.0)
    probes = np.array(
        [[7.5, 2.0], [7.0, 2.0], [6.0, 2.0], [5.0, 2.0], [4.0, 2.0], [6.0, 2.12], [6.0, 2.3], [6.0, 2.4], [6.0, 1.5]]
    )
    names = [
        "0.5 m, axis",
        "1 m, axis",
        "2 m, axis",
        "3 m, axis",
        "4 m, axis",
        "2 m, 0.12 m off",
        "2 m, 0.3 m off",
        "2 m, 0.4 m off",
        "2 m, 0.5 m off",
    ]
    res = {}
    for label, kw in (
        ("no meander, dt 0.1", dict(meander=False)),
        ("no meander, dt 0.05", dict(meander=False, dt_s=0.05)),
        ("meander, dt 0.1", dict()),
        ("meander, dt 0.05", dict(dt_s=0.05)),
    ):
        p = FilamentParams(**kw)
        rng = np.random.default_rng(11)
        st = warm_up(wind, grid, src, p, rng, 60.0)
        _, series = simulate(st, wind, grid, src, p, rng, int(round(600.0 / p.dt_s)), probes)
        hz1 = series[int(round(1 / p.dt_s)) - 1 :: int(round(1 / p.dt_s))]
        res[label] = (p, series.mean(axis=0), hz1.std(axis=0) / hz1.mean(axis=0))
    p0 = res["no meander, dt 0.1"][0]
    cf = closed_form(probes, p0, src)
    lines += [
        "## Physics checks (uniform 0.7 m/s westward channel, source (8, 2), 600 s after 60 s warm-up)",
        "",
        f"Closed form: c = Q/(2πK)·exp(u·x/2K)·K0(u·r/2K), K = D + γ/2 = {p0.effective_diffusivity_m2ps:g} m²/s, "
        f"from a virtual origin σ0²·u/(2K) = {p0.initial_width_m**2 * 0.7 / (2 * p0.effective_diffusivity_m2ps):.2f} m "
        "upwind of the source (the initial kernel width). Mean over every step; CV of the 1 Hz samples.",
        "",
        "| probe (downwind, crosswind) | closed form | mean, no meander dt 0.1 | dt 0.05 | ratio to closed form (dt 0.1) "
        "| CV no meander | mean, meander dt 0.1 | dt 0.05 | CV meander dt 0.1 | dt 0.05 |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    a, b, c, d = (res[k] for k in ("no meander, dt 0.1", "no meander, dt 0.05", "meander, dt 0.1", "meander, dt 0.05"))
    for k, name in enumerate(names):
        lines.append(
            f"| {name} | {cf[k]:.2f} | {a[1][k]:.2f} | {b[1][k]:.2f} | {a[1][k] / cf[k]:.3f} | {a[2][k]:.2f} | "
            f"{c[1][k]:.2f} | {d[1][k]:.2f} | {c[2][k]:.2f} | {d[2][k]:.2f} |"
        )
    lines.append("")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="also write the markdown here")
    ap.add_argument("--no-physics", action="store_true", help="skip the physics-check table")
    args = ap.parse_args(argv)
    spec = resolve_map("wind_tunnel")
    grid = rasterize(spec)
    wind, wind_desc = get_wind(spec, grid)
    source = (9.0, 1.0)
    lines = [
        "# Gas (filament model) benchmark",
        "",
        f"Command: `.venv/bin/python benchmarks/bench_gas.py{' --out ' + str(args.out) if args.out else ''}`  ",
        f"Machine: {os.cpu_count()} cores, {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
        f"numpy {np.__version__}; {time.strftime('%Y-%m-%d')}  ",
        f"Map: wind_tunnel ({grid.ny}×{grid.nx} cells of {grid.cell_size_m} m); wind: {wind_desc}; source {source}; "
        "defaults of `FilamentParams` (dt 0.1 s, 50 filaments/s).",
        "",
    ]
    bench_kernel(wind, grid, source, lines)
    lines += [
        "## 600 s trial: 6000 steps, 3 robots' concentration queries at every step",
        "",
        "| advection | warm-up 80 s | 600 s trial | per step | live filaments min–mean–max | released | removed at outlet | capped |",
        "|---|---|---|---|---|---|---|---|",
        bench_trial(wind, grid, source, lines),
        bench_trial(wind, grid, source, lines, "euler"),
        "",
    ]
    if not args.no_physics:
        physics(lines)
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
