"""Benchmark of the exact plume model (knowledge/plume.py) on the built-in maps.

Times, per map, on the 0.1 m plume grid: assembly of A, the splu factorization, one forward
solve, one adjoint solve, the batched forward table for all candidates of the 0.2 m belief
grid (50 × 20 centres minus those inside obstacles), 1800 adjoint solves (one at a time and as
one batched right-hand side), and 1800 table look-ups. Prints a markdown table.

    .venv/bin/python benchmarks/bench_plume.py [--wind auto|lbm|potential] [--maps a,b] [--repeat N]

``--wind auto`` uses world.wind.load_wind (the real LBM wind, cached on disk) when it is
importable and works, else a divergence-free potential flow (no wakes) — the table says which.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from tables import median_time  # noqa: E402

from knowledge.plume import PlumeModel, PlumeParams  # noqa: E402
from world.geometry import rasterize  # noqa: E402
from world.maps import builtin_map_names, resolve_map  # noqa: E402
from world.wind import potential_flow  # noqa: E402

BELIEF_CELL_M = 0.2
N_POSITIONS = 1800


def get_wind(spec, mode: str):
    if mode in ("auto", "lbm"):
        try:
            from world.wind import load_wind

            t0 = time.perf_counter()
            wind = load_wind(spec)
            return wind, f"LBM (load_wind, {time.perf_counter() - t0:.1f} s)"
        except Exception as exc:  # noqa: BLE001 - a benchmark falls back and says so
            if mode == "lbm":
                raise
            print(
                f"# {spec.name}: load_wind unavailable ({type(exc).__name__}: {exc}); potential flow", file=sys.stderr
            )
    return potential_flow(rasterize(spec)), "potential flow"


def belief_candidates(spec) -> np.ndarray:
    grid = rasterize(spec, BELIEF_CELL_M)
    xc, yc = grid.centers_m()
    xx, yy = np.meshgrid(xc, yc)
    free = ~grid.solid
    return np.column_stack([xx[free], yy[free]])


def bench_map(name: str, wind_mode: str, repeat: int, params: PlumeParams) -> dict:
    spec = resolve_map(name)
    wind, wind_desc = get_wind(spec, wind_mode)
    cands = belief_candidates(spec)
    model = PlumeModel(wind, params)
    asm = []
    fac = []
    for _ in range(repeat):
        m = PlumeModel(wind, params)
        asm.append(m.timings_s["assembly"])
        fac.append(m.timings_s["factorization"])
    lu = model._lu
    nnz_lu = lu.L.nnz + lu.U.nnz
    model.set_candidates(cands)
    rng = np.random.default_rng(0)
    fluid_cells = np.flatnonzero(model.unknown.ravel())
    picked = rng.choice(fluid_cells, N_POSITIONS, replace=True)
    ny, nx = model.shape
    pos = np.column_stack(
        [
            (picked % nx + rng.uniform(0.05, 0.95, N_POSITIONS)) * model.h,
            (picked // nx + rng.uniform(0.05, 0.95, N_POSITIONS)) * model.h,
        ]
    )
    src = cands[len(cands) // 2]
    fwd1 = median_time(lambda: model.forward(src), max(repeat, 20))
    # the floor for adjoint rows needs the candidates' field maxima once (one batched forward pass)
    t0 = time.perf_counter()
    model.candidate_maxima()
    maxima_s = time.perf_counter() - t0
    adj1 = median_time(lambda: model.adjoint(pos[0]), max(repeat, 20))
    table_s = median_time(lambda: model.table(cands), repeat)
    table = model.table(cands)
    t0 = time.perf_counter()
    for p in pos:
        model.adjoint(p)
    adj_loop_s = time.perf_counter() - t0
    adj_batch_s = median_time(lambda: model.adjoint(pos), max(1, repeat // 2))
    look_s = median_time(lambda: model.predict(table, pos), repeat)
    rows_adj = model.adjoint(pos)
    rows_tab = model.predict(table, pos)
    agree = float(np.max(np.abs(rows_adj - rows_tab)) / max(float(rows_tab.max()), 1e-300))
    return {
        "map": name,
        "wind": wind_desc,
        "grid": f"{ny}x{nx}",
        "n": model.n_unknowns,
        "nnz_lu": nnz_lu,
        "n_e": len(cands),
        "assembly_ms": 1e3 * statistics.median(asm),
        "splu_ms": 1e3 * statistics.median(fac),
        "fwd_ms": 1e3 * fwd1,
        "adj_ms": 1e3 * adj1,
        "table_s": table_s,
        "table_mb": table.nbytes / 2**20,
        "maxima_s": maxima_s,
        "adj_loop_s": adj_loop_s,
        "adj_batch_s": adj_batch_s,
        "lookup_ms": 1e3 * look_s,
        "agree": agree,
        "zero_frac": float(np.mean(table[model.unknown.ravel()] == 0)),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--wind", choices=("auto", "lbm", "potential"), default="auto")
    ap.add_argument("--maps", default=",".join(builtin_map_names()))
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--diffusivity", type=float, default=None, help="K in m²/s (default: PlumeParams)")
    ap.add_argument(
        "--batch-columns",
        type=int,
        default=PlumeParams().batch_columns,
        help="right-hand sides per SuperLU solve call (PlumeParams.batch_columns)",
    )
    args = ap.parse_args(argv)
    base = PlumeParams(batch_columns=args.batch_columns)
    params = base if args.diffusivity is None else replace(base, diffusivity_m2ps=args.diffusivity)
    rows = [bench_map(name, args.wind, args.repeat, params) for name in args.maps.split(",")]
    print(
        f"Plume model benchmark: {platform.processor() or platform.machine()}, Python "
        f"{platform.python_version()}, numpy {np.__version__}; plume cell {params.cell_size_m} m, "
        f"K = {params.diffusivity_m2ps:g} m²/s, floor {params.relative_floor:g}, "
        f"batch_columns {params.batch_columns}, OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}, "
        f"{os.cpu_count()} CPUs; medians of {args.repeat}.\n"
    )
    print(
        "| map | wind | plume grid | unknowns | nnz(L+U) | N_e | assembly | splu | 1 forward | 1 adjoint "
        "| table: N_e forward (batched) | table f32 | 1800 adjoint, one by one | 1800 adjoint, batched "
        "| 1800 table look-ups | field maxima (floor, once) | adjoint vs table | zeros in table |"
    )
    print("|" + "---|" * 18)
    for r in rows:
        print(
            f"| {r['map']} | {r['wind']} | {r['grid']} | {r['n']} | {r['nnz_lu'] / 1e3:.0f} k | {r['n_e']} "
            f"| {r['assembly_ms']:.1f} ms | {r['splu_ms']:.1f} ms | {r['fwd_ms']:.2f} ms | {r['adj_ms']:.2f} ms "
            f"| {r['table_s']:.3f} s | {r['table_mb']:.1f} MB | {r['adj_loop_s']:.2f} s | {r['adj_batch_s']:.2f} s "
            f"| {r['lookup_ms']:.1f} ms | {r['maxima_s']:.3f} s | {r['agree']:.1e} | {100 * r['zero_frac']:.0f} % |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
