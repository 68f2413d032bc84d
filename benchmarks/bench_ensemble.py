"""The plume-model ensemble's cost (docs/mismatch.md) against the single model, per built-in map:
the knowledge build from an empty cache (wind solves and plume tables), the prediction table's
memory, a robot's estimator update (one reading: predictions looked up, ranked, the belief
marginalized), the bytes of one shared belief (the marginal over cells, as with one model), and
the wind weighting's share (docs/mismatch.md §6): the models' winds in memory and one counted
anemometer reading weighed against every model. The ensembles: --preset ensemble (ensemble-wind
has the same models) and ensemble-walls (§7: the inlets on the other walls too).

    .venv/bin/python benchmarks/bench_ensemble.py --out docs/benchmarks-ensemble.md

Each map's build runs in a fresh temporary cache; the update is timed over the readings of a
seeded random walk (the same for both).
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tables import emit  # noqa: E402

from knowledge.build import build_knowledge  # noqa: E402
from swarm.estimator import EnsembleEstimator, RankEstimator  # noqa: E402
from swarm.wind_weighting import WindWeighting, WindWeightParams  # noqa: E402
from swarm.wire import Wire  # noqa: E402
from tools.mission import PRESETS, MissionConfig, apply_overrides, model_description  # noqa: E402

MAPS = ("lab", "office", "warehouse", "wind_tunnel")
READINGS = 400


def _walk(spec, n: int, rng: np.random.Generator) -> np.ndarray:
    pts = [np.array([spec.width_m / 2, spec.height_m / 2])]
    while len(pts) < n:
        step = pts[-1] + rng.normal(0.0, 0.15, 2)
        if spec.is_free(*step, clearance_m=0.1):
            pts.append(step)
    return np.array(pts)


def measure(map_name: str, preset: str | None) -> dict:
    config = MissionConfig(map=map_name)
    if preset is not None:
        config = apply_overrides(config, PRESETS[preset])
    description = model_description(config)
    with tempfile.TemporaryDirectory() as cache:
        t0 = time.perf_counter()
        knowledge = build_knowledge(description, cache)
        build_s = time.perf_counter() - t0
    table, grid = knowledge.table, knowledge.grid
    n = grid.n_candidates
    est = EnsembleEstimator(n, np.array(table.model_log_prior)) if table.n_models > 1 else RankEstimator(n)
    rng = np.random.default_rng(7)
    pts = _walk(description.spec, READINGS, rng)
    z = rng.gamma(2.0, 1.0, READINGS)
    t0 = time.perf_counter()
    for p, v in zip(pts, z):
        est.add(float(v), table.predict(p[None])[0])
        log_b = est.log_belief()
    update_ms = 1e3 * (time.perf_counter() - t0) / READINGS
    # the anemometer's readings along the same walk, every one counted (spacing 0), against the K models
    weighting = WindWeighting(table, WindWeightParams(on=True, spacing_m=0.0), np.random.default_rng(8))
    winds = table.model_wind_mps[0, table.rows_at(pts)].astype(np.float64)
    t0 = time.perf_counter()
    weighting.update(0.5 * np.arange(1, READINGS + 1), winds, pts)
    wind_us = 1e6 * (time.perf_counter() - t0) / max(1, weighting.n_counted)
    wire = Wire(grid.free, grid.cell_size_m, config.belief_codec)
    from swarm.wire import BeliefMessage

    msg = BeliefMessage(0, 1, 1.0, 1, np.zeros(3), log_b)
    return {
        "models": table.n_models,
        "build_s": build_s,
        "table_mb": table.values.nbytes / 1e6,
        "update_ms": update_ms,
        "belief_bytes": len(wire.encode(msg, stamp_ns=0)),
        "wind_mb": table.model_wind_mps.nbytes / 1e6,
        "wind_us": wind_us,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--maps", default=",".join(MAPS))
    parser.add_argument(
        "--presets", default="ensemble,ensemble-walls", help="the ensembles measured beside the single model"
    )
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    lines = [
        "# Benchmark: the plume-model ensemble's cost",
        "",
        f"`.venv/bin/python benchmarks/bench_ensemble.py --out docs/benchmarks-ensemble.md` — "
        f"{datetime.date.today()}, {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}.",
        "",
        f"Build: the robots' knowledge from an empty cache (every wind solved, every plume table built). "
        f"Update: one reading into a robot's estimator and its belief over cells, the mean over {READINGS} "
        "readings of a random walk. Belief: the bytes of one shared belief (the default codec). Wind: the "
        "models' winds on the plume grid (`PredictionTable.model_wind_mps`) and the time of one counted "
        "anemometer reading weighed against every model (`swarm.wind_weighting`), over the same walk.",
        "",
        "| map | models | build s | table MB | update ms | belief bytes | wind MB | wind µs |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in args.maps.split(","):
        for preset in (None, *args.presets.split(",")):
            m = measure(name, preset)
            label = f"{name}, {preset}" if preset else name
            lines.append(
                f"| {label} | {m['models']} | {m['build_s']:.1f} | {m['table_mb']:.1f} | {m['update_ms']:.2f} | "
                f"{m['belief_bytes']} | {m['wind_mb']:.2f} | {m['wind_us']:.0f} |"
            )
            print(lines[-1], file=sys.stderr, flush=True)
    return emit(lines, args.out)


if __name__ == "__main__":
    sys.exit(main())
