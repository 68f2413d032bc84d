"""End-to-end world benchmark: per built-in map, the wind from cache, the matched plume model, and
the wall time of a 600 s trial with 3 robots driving and sensing at every gas step (the issue's
"600 s of gas simulation for 3 robots in ≤ 10 s" target). Prints markdown; --out writes it.

    .venv/bin/python benchmarks/bench_world.py --out docs/benchmarks-world.md
"""

from __future__ import annotations

import argparse
import datetime
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from tables import emit  # noqa: E402

from knowledge.mixing import matched_plume_model  # noqa: E402
from tools.mission import assumed_mixing  # noqa: E402
from world.maps import builtin_map_names, resolve_map  # noqa: E402
from world.physics import world_params  # noqa: E402
from world.scenario import draw_source, draw_starts  # noqa: E402
from world.simulation import World  # noqa: E402
from world.wind import load_wind  # noqa: E402


def trial(spec, wind, seed: int, duration_s: float) -> dict:
    rng = np.random.default_rng(seed)
    source = draw_source(spec, rng)
    starts = draw_starts(spec, 3, rng)
    t0 = time.perf_counter()
    world = World(spec, wind, source, starts, rng, world_params(spec))
    t_warm = time.perf_counter() - t0
    # drive a slow circle each so the robots move and sense like a mission would
    cmd = np.array([[0.2, 0.15], [0.2, -0.15], [0.15, 0.1]])
    t0 = time.perf_counter()
    n = 0
    steps = round(duration_s / world.params.gas.dt_s)
    live = []
    for k in range(steps):
        world.step(cmd, world.params.gas.dt_s)
        if (k + 1) % 10 == 0:
            for m in range(3):
                n += len(world.sense(m).sample_t_s)
            live.append(world.gas.n_live)
    return {
        "warm_s": t_warm,
        "trial_s": time.perf_counter() - t0,
        "samples": n,
        "live": (min(live), int(np.mean(live)), max(live)),
        "path_m": float(world.path_length_m.sum()),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=None)
    ap.add_argument("--duration-s", type=float, default=600.0)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    lines = [
        "# World benchmark (600 s trials, 3 robots)",
        "",
        f"Command: `.venv/bin/python benchmarks/bench_world.py{' --out ' + args.out if args.out else ''}`  ",
        f"Machine: {platform.machine()}, Python {platform.python_version()}, numpy {np.__version__}; "
        f"{datetime.date.today()}",
        "",
        "Each trial: source and starts drawn from the seed, 80 s warm-up, then 6000 gas steps of 0.1 s "
        "with the 3 robots driving and their true concentration sampled after every step (18 000 "
        "samples), sensed in 1 s batches.",
        "",
        "| map | wind from cache | plume model build + splu | warm-up | 600 s trial | per gas step | live filaments min–mean–max | samples |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in builtin_map_names():
        spec = resolve_map(name)
        load_wind(spec)  # make sure it is cached
        t0 = time.perf_counter()
        wind = load_wind(spec)
        t_wind = time.perf_counter() - t0
        t0 = time.perf_counter()
        matched_plume_model(wind, assumed_mixing(world_params(spec).gas))
        t_plume = time.perf_counter() - t0
        r = trial(spec, wind, args.seed, args.duration_s)
        lines.append(
            f"| {name} | {t_wind:.3f} s | {t_plume * 1e3:.0f} ms | {r['warm_s']:.2f} s | "
            f"{r['trial_s']:.2f} s | {r['trial_s'] / (args.duration_s / 0.1) * 1e3:.2f} ms | "
            f"{r['live'][0]}–{r['live'][1]}–{r['live'][2]} | {r['samples']} |"
        )
        print(lines[-1], flush=True)
    return emit(lines, args.out)


if __name__ == "__main__":
    sys.exit(main())
