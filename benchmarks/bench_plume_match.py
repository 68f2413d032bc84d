"""How well does the plume model match the filament ground truth's long-time mean on the real maps?

For each built-in map and a few sources, the filament model's mean concentration (meander on and
off) is averaged over the plume-grid cell centres, and compared with the plume model for several
choices of the eddy diffusivity: Spearman rank correlation over the cells (what a rank-based
estimator cares about) and the median |log10 ratio| where the mean exceeds 1 % of its maximum.

    .venv/bin/python benchmarks/bench_plume_match.py --out docs/benchmarks-plume-match.md
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from tables import emit  # noqa: E402

from knowledge.plume import PlumeModel, PlumeParams, eddy_diffusivity_m2ps  # noqa: E402
from world import filaments  # noqa: E402
from world.geometry import rasterize  # noqa: E402
from world.maps import builtin_map_names, resolve_map  # noqa: E402
from world.physics import world_params  # noqa: E402
from world.wind import load_wind  # noqa: E402


def filament_mean(spec, wind, source, gas, seed, average_s, pts):
    grid = rasterize(spec)
    rng = np.random.default_rng(seed)
    state = filaments.warm_up(wind, grid, source, gas, rng, duration_s=80.0)
    total = np.zeros(len(pts))
    n = round(average_s)
    per_s = round(1.0 / gas.dt_s)
    for _ in range(n):
        for _ in range(per_s):
            state = filaments.step(state, wind, grid, source, gas, rng)
        total += filaments.concentration(state, pts, gas)
    return total / n


def compare(model_field, mean, fluid):
    m = fluid.ravel()
    a, b = model_field.ravel()[m], mean[m]
    rho = stats.spearmanr(a, b).statistic
    sig = b > 0.01 * b.max()
    ratio = np.median(np.abs(np.log10(np.maximum(a[sig], 1e-12) / b[sig])))
    return rho, ratio


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=None)
    ap.add_argument("--average-s", type=float, default=400.0)
    ap.add_argument("--maps", default=",".join(builtin_map_names()))
    args = ap.parse_args(argv)
    variants = {"D+γ/2": None, "Taylor θ²T|u|²": "taylor"}
    for lm in (0.25, 0.5, 1.0):
        variants[f"capped, L={lm} m"] = lm
    lines = [
        "# Plume model vs filament long-time mean",
        "",
        f"Command: `.venv/bin/python benchmarks/bench_plume_match.py --average-s {args.average_s:g}"
        f"{' --out ' + args.out if args.out else ''}`",
        "",
        f"Filament mean over {args.average_s:g} s (1 Hz) after 80 s warm-up, at the 0.1 m plume-cell "
        "centres. ρ: Spearman over all fluid cells; |log r|: median |log10(model/mean)| over cells where the "
        "mean exceeds 1 % of its maximum. The meander term: 'Taylor' is θs²·T·|u|²; 'capped, L' is "
        "θs²·|u|·min(|u|·T, L) (the meander's decorrelation length capped at a room mixing length L).",
        "",
        "| map | source | meander in gas | " + " | ".join(f"{k}: ρ / \\|log r\\|" for k in variants) + " |",
        "|---|---|---|" + "---|" * len(variants),
    ]
    for name in args.maps.split(","):
        spec = resolve_map(name)
        wind = load_wind(spec)
        pm = PlumeModel(wind, PlumeParams())
        coarse = pm.wind
        ny, nx = coarse.shape
        h = coarse.cell_size_m
        xs, ys = (np.arange(nx) + 0.5) * h, (np.arange(ny) + 0.5) * h
        pts = np.column_stack([np.tile(xs, ny), np.repeat(ys, nx)])
        fluid = ~coarse.solid
        speed = np.linalg.norm(coarse.cell_velocity_mps(), axis=-1)
        reg = spec.source_region
        sources = [
            ((reg.x_min_m + reg.x_max_m) / 2, (reg.y_min_m + reg.y_max_m) / 2),
            (reg.x_min_m + 0.25 * (reg.x_max_m - reg.x_min_m), reg.y_min_m + 0.2 * (reg.y_max_m - reg.y_min_m)),
        ]
        for si, src in enumerate(sources):
            for meander in (False, True):
                t0 = time.perf_counter()
                gas = replace(world_params(spec).gas, meander=meander)
                mean = filament_mean(spec, wind, src, gas, 10 + si, args.average_s, pts)
                cells = []
                for v in variants.values():
                    common = dict(
                        meander_std_rad=gas.meander_std_rad, meander_time_s=gas.meander_time_s, speed_mps=speed
                    )
                    if v is None:
                        k = np.full(coarse.shape, eddy_diffusivity_m2ps(gas.diffusivity_m2ps, gas.width_growth_m2ps))
                    else:
                        k = eddy_diffusivity_m2ps(
                            gas.diffusivity_m2ps,
                            gas.width_growth_m2ps,
                            include_meander=True,
                            mixing_length_m=None if v == "taylor" else v,
                            **common,
                        )
                    model = PlumeModel(wind, PlumeParams(), diffusivity_m2ps=k)
                    field = model.forward(src, gas.release_ppm_m2ps)
                    rho, lr = compare(field, mean, fluid)
                    cells.append(f"{rho:.3f} / {lr:.2f}")
                lines.append(
                    f"| {name} | ({src[0]:.1f}, {src[1]:.1f}) | {'on' if meander else 'off'} | "
                    + " | ".join(cells)
                    + " |"
                )
                print(lines[-1], f"({time.perf_counter() - t0:.0f} s)", flush=True)
    return emit(lines, args.out)


if __name__ == "__main__":
    sys.exit(main())
