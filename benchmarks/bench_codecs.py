"""Benchmark of the belief codecs (swarm/wire/) on real beliefs: belief message size against
raw float32 (4 B × grid cells), the KL divergence each codec introduces, and encode / decode time,
on the local beliefs robots share during batch missions on every built-in map, at the default 0.2 m
belief cell and at 0.1 m, early (iterations 1–3) and late (each robot's last 3 shares) separately.

Every wire codec of swarm/wire/ is measured; the summary also gives the whole-mission ratio
(every share of every robot, bytes summed).

    .venv/bin/python benchmarks/bench_codecs.py [--seeds 3] [--out docs/benchmarks-codecs.md]
"""

from __future__ import annotations

import argparse
import collections
import math
import statistics
import sys
import time
from pathlib import Path
from typing import NamedTuple

import msgpack
import numpy as np
import zstandard

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from tables import emit  # noqa: E402

from swarm.wire import BELIEF_CODECS, DEFAULT_BELIEF_CODEC, BeliefMessage, Wire, peek_fields  # noqa: E402
from tools.batch import build_mission, run_mission  # noqa: E402
from tools.mission import MissionConfig  # noqa: E402
from world.maps import builtin_map_names  # noqa: E402

CELLS_M = (0.2, 0.1)
EARLY_ITERATIONS = (1, 2, 3)  # iteration 0 is the uniform prior, reported on its own
LATE_SHARES = 3
TARGET_RATIO = 5.0
TARGET_KL = 1e-6


class Shared(NamedTuple):
    """One local belief a robot shared: over the candidates of ``free``."""

    map: str
    cell_m: float
    seed: int
    robot: int
    iteration: int
    share_index: int  # 0, 1, 2, ... in the robot's own order
    shares_of_robot: int
    log_belief: np.ndarray
    free: np.ndarray


# ------------------------------------------------------------------------------ collection
def collect(map_name: str, cell_m: float, seed: int) -> list[Shared]:
    """Fly one batch mission and keep every local belief each robot shares, as its estimator
    computed it (the rank method's _share sends it through the codec, so its message holds the quantized
    version)."""
    config = MissionConfig(map=map_name, seed=seed, belief_cell_m=cell_m)
    mission = build_mission(config)
    raw: dict[int, list[tuple[int, np.ndarray]]] = collections.defaultdict(list)
    for robot in mission.robots:
        share = robot.method._share

        def recording_share(t_s, pose, share=share, robot=robot):
            log_b = np.array(robot.local_belief(), dtype=float)
            out = share(t_s, pose)
            belief = next(m for m in out if isinstance(m, BeliefMessage))
            raw[robot.id].append((belief.iteration, log_b))
            return out

        robot.method._share = recording_share
    run_mission(config, mission=mission)
    free = mission.grid.free.copy()
    return [
        Shared(map_name, cell_m, seed, rid, it, i, len(lst), lb, free)
        for rid, lst in sorted(raw.items())
        for i, (it, lb) in enumerate(lst)
    ]


def phase(s: Shared) -> str:
    if s.iteration == 0:
        return "prior"
    if s.iteration in EARLY_ITERATIONS:
        return "early"
    if s.share_index >= s.shares_of_robot - LATE_SHARES:
        return "late"
    return "mid"


# ------------------------------------------------------------------------------ measuring
def kl(p_log: np.ndarray, q_log: np.ndarray) -> float:
    """KL(p‖q) in nats after normalising both log-beliefs."""
    p = np.exp(p_log - p_log.max())
    p /= p.sum()
    q = np.exp(q_log - q_log.max())
    q /= q.sum()
    m = p > 0
    if np.any(q[m] == 0):
        return float("inf")
    return float(np.sum(p[m] * (np.log(p[m]) - np.log(q[m]))))


def spread(log_b: np.ndarray) -> dict:
    """How broad a belief is: its entropy (nats) and the cells holding 99 % of its mass."""
    p = np.exp(log_b - log_b.max())
    p /= p.sum()
    nz = p[p > 0]
    ordered = np.sort(p)[::-1]
    return {
        "belief_entropy": float(-(nz * np.log(nz)).sum()),
        "mass99": int(np.searchsorted(np.cumsum(ordered), 0.99) + 1),
    }


def differential_entropy_bits(x: np.ndarray, bin_nats: float = 0.05) -> float:
    """h(x) in bits (+ log2 of one nat) from a histogram: quantizing x with a step δ ≪ its spread
    costs h − log2 δ bits per value with an ideal entropy coder."""
    x = x[np.isfinite(x)]
    if x.size < 2 or np.ptp(x) == 0:
        return float("-inf")
    hist, _ = np.histogram(x, bins=max(1, int(np.ceil(np.ptp(x) / bin_nats))))
    p = hist[hist > 0] / hist.sum()
    return float(-(p * np.log2(p)).sum() + np.log2(np.ptp(x) / len(hist)))


def residual_entropy_bits(log_b: np.ndarray, free: np.ndarray) -> float:
    """The smallest of h(log b), h(left difference), h(2-D second difference) over the grid's
    candidate cells: what a predictive coder with one of these simple predictors needs per cell,
    plus log2(1/step)."""
    grid = np.full(free.shape, np.nan)
    grid[free] = np.where(np.isfinite(log_b), log_b, np.nan)
    with np.errstate(invalid="ignore"):
        left = grid[:, 1:] - grid[:, :-1]
        second = grid[1:, 1:] - grid[1:, :-1] - grid[:-1, 1:] + grid[:-1, :-1]
    return min(differential_entropy_bits(v.reshape(-1)) for v in (grid, left, second))


def measure(shared: list[Shared]) -> list[dict]:
    """One row per (belief, codec): bytes, KL and encode / decode time."""
    rows = []
    wires: dict[tuple, Wire] = {}
    for s in shared:
        ph = phase(s)
        msg = BeliefMessage(s.robot, 1, 1.0, s.iteration, np.zeros(3), s.log_belief)
        finite = np.isfinite(s.log_belief)
        base = {
            "map": s.map,
            "cell_m": s.cell_m,
            "phase": ph,
            "cells": s.free.size,
            "candidates": s.log_belief.size,
            "range": float(np.ptp(s.log_belief[finite])),
            "distinct": len(np.unique(s.log_belief)) / s.log_belief.size,
            "entropy_bits": residual_entropy_bits(s.log_belief, s.free),
            **spread(s.log_belief),
        }
        for codec in BELIEF_CODECS:
            key = (s.map, s.cell_m, codec)
            if key not in wires:
                wires[key] = Wire(s.free, s.cell_m, codec)
            wire = wires[key]
            t0 = time.perf_counter_ns()
            payload = wire.encode(msg)
            t1 = time.perf_counter_ns()
            decoded = wire.decode(wire.keys.belief(s.robot), payload).log_belief
            t2 = time.perf_counter_ns()
            header = len(payload) - len(peek_fields(payload)["data"])
            rows.append(
                {
                    **base,
                    "codec": codec,
                    "bytes": len(payload),
                    "header_bytes": header,
                    "kl": kl(s.log_belief, decoded),
                    "max_err": float(np.max(np.abs(decoded[finite] - s.log_belief[finite]))),
                    "encode_us": (t1 - t0) / 1e3,
                    "decode_us": (t2 - t1) / 1e3,
                }
            )
    return rows


# ------------------------------------------------------------------------------- reporting
def fmt_kl(v: float) -> str:
    return "0" if v == 0 else ("inf" if not np.isfinite(v) else f"{v:.1e}")


def detail_table(rows: list[dict]) -> list[str]:
    groups = collections.defaultdict(list)
    for r in rows:
        if r["phase"] in ("early", "late"):
            groups[(r["cell_m"], r["map"], r["phase"], r["codec"])].append(r)
    codecs = list(dict.fromkeys(r["codec"] for r in rows))
    lines = [
        "| cell | map | phase | beliefs | log range (nats, median) | codec | bytes median | bytes max "
        "| raw f32 / encoded (median) | KL median | KL max | max abs log error (nats) "
        "| encode µs | decode µs |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    keys = sorted(groups, key=lambda k: (-k[0], k[1], k[2] != "early", codecs.index(k[3])))
    for key in keys:
        g = groups[key]
        cell, name, ph, codec = key
        b = [r["bytes"] for r in g]
        ratio = g[0]["cells"] * 4 / statistics.median(b)
        lines.append(
            f"| {cell:g} m | {name} | {ph} | {len(g)} | {statistics.median(r['range'] for r in g):.1f} "
            f"| {codec} | {statistics.median(b):.0f} | {max(b)} | **{ratio:.2f}×** "
            f"| {fmt_kl(statistics.median(r['kl'] for r in g))} | {fmt_kl(max(r['kl'] for r in g))} "
            f"| {max(r['max_err'] for r in g):.1e} "
            f"| {statistics.median(r['encode_us'] for r in g):.0f} "
            f"| {statistics.median(r['decode_us'] for r in g):.0f} |"
        )
    return lines


def summary_table(rows: list[dict]) -> list[str]:
    """Per cell size and codec, over every share after the prior: does the issue's target hold?"""
    groups = collections.defaultdict(list)
    for r in rows:
        if r["phase"] != "prior":
            groups[(r["cell_m"], r["codec"])].append(r)
    codecs = list(dict.fromkeys(r["codec"] for r in rows))
    lines = [
        "| cell (grid cells, raw f32 bytes) | codec | whole missions: raw / encoded bytes "
        "| per belief: median (worst) | KL: median (max) | beliefs meeting ≥ 5× and KL < 1e-6 |",
        "|---|---|---|---|---|---|",
    ]
    for key in sorted(groups, key=lambda k: (-k[0], codecs.index(k[1]))):
        g = groups[key]
        cells = g[0]["cells"]
        ratios = [r["cells"] * 4 / r["bytes"] for r in g]
        total = sum(r["cells"] * 4 for r in g) / sum(r["bytes"] for r in g)
        ok = sum(1 for r, x in zip(g, ratios) if x >= TARGET_RATIO and r["kl"] < TARGET_KL)
        lines.append(
            f"| {key[0]:g} m ({cells}, {4 * cells} B) | {key[1]} | **{total:.2f}×** "
            f"| {statistics.median(ratios):.2f}× ({min(ratios):.2f}×) "
            f"| {fmt_kl(statistics.median(r['kl'] for r in g))} ({fmt_kl(max(r['kl'] for r in g))}) "
            f"| {ok}/{len(g)} |"
        )
    return lines


KL_STEP_NATS = math.sqrt(24 * TARGET_KL)  # uniform error in ±δ/2: KL ≈ Var/2 = δ²/24


def ideal_bits(h_bits: float, step_nats: float) -> float:
    return max(h_bits - math.log2(step_nats), 0.0) if math.isfinite(h_bits) else 0.0


def information_table(rows: list[dict]) -> list[str]:
    """What the beliefs hold: range, distinct values, the entropy estimate and what it allows."""
    groups = collections.defaultdict(list)
    for r in rows:
        if r["codec"] == DEFAULT_BELIEF_CODEC and r["phase"] != "mid":
            groups[(r["cell_m"], r["map"], r["phase"])].append(r)
    lines = [
        "| cell | map | phase | beliefs | log range (nats): min / median / max | entropy (nats, median) "
        "| cells holding 99 % (median) | distinct values / candidates "
        f"| {DEFAULT_BELIEF_CODEC} bytes (median) | h of best residual (bits + log2 nats, median) "
        f"| bits / cell at KL 1e-6 (step {KL_STEP_NATS:.1e} nats) | best raw / encoded at KL 1e-6, ideal coder "
        "| KL an ideal coder needs for 5× |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    order = {"prior": 0, "early": 1, "late": 2}
    for key in sorted(groups, key=lambda k: (-k[0], k[1], order[k[2]])):
        g = groups[key]
        rng = [r["range"] for r in g]
        h = statistics.median(r["entropy_bits"] for r in g) if key[2] != "prior" else float("-inf")
        cells, cand, header = g[0]["cells"], g[0]["candidates"], statistics.median(r["header_bytes"] for r in g)
        bits = ideal_bits(h, KL_STEP_NATS)
        best = 4 * cells / (header + bits * cand / 8)
        budget_bits = (4 * cells / TARGET_RATIO - header) * 8 / cand
        kl5 = (2.0 ** (h - budget_bits)) ** 2 / 24 if math.isfinite(h) else 0.0
        tail = f"| {h:.2f} | {bits:.1f} | {best:.1f}× | {fmt_kl(kl5)} |" if math.isfinite(h) else "| — | 0 | — | 0 |"
        lines.append(
            f"| {key[0]:g} m | {key[1]} | {key[2]} | {len(g)} | {min(rng):.1f} / {statistics.median(rng):.1f} "
            f"/ {max(rng):.1f} | {statistics.median(r['belief_entropy'] for r in g):.2f} "
            f"| {statistics.median(r['mass99'] for r in g):.0f} "
            f"| {statistics.median(r['distinct'] for r in g):.2f} "
            f"| {statistics.median(r['bytes'] for r in g):.0f} " + tail
        )
    return lines


def findings(rows: list[dict]) -> list[str]:
    """The conclusions, with the numbers of this run."""

    def sel(codec, cell, phases=("early", "mid", "late")):
        return [r for r in rows if r["codec"] == codec and r["cell_m"] == cell and r["phase"] in phases]

    def total(codec, cell, phases=("early", "mid", "late")):
        g = sel(codec, cell, phases)
        return sum(r["cells"] * 4 for r in g) / sum(r["bytes"] for r in g)

    def med_ratio(codec, cell, phases):
        return statistics.median(r["cells"] * 4 / r["bytes"] for r in sel(codec, cell, phases))

    d, u16, u8 = DEFAULT_BELIEF_CODEC, "logu16-zstd", "logu8-clip"
    worst = min(sel(d, 0.2), key=lambda r: r["cells"] * 4 / r["bytes"])
    kl_max = max(r["kl"] for r in rows if r["codec"] == d)
    err_max = max(r["max_err"] for r in rows if r["codec"] == d)
    t = [
        statistics.median(r[k] for r in rows if r["codec"] == c and r["cell_m"] == 0.2)
        for c in (d, u16)
        for k in ("encode_us", "decode_us")
    ]
    t01 = [
        statistics.median(r[k] for r in rows if r["codec"] == d and r["cell_m"] == 0.1)
        for k in ("encode_us", "decode_us")
    ]
    return [
        "## Findings",
        "",
        f"- **The default {d} meets the target at the default 0.2 m grid**: over whole missions it is "
        f"{total(d, 0.2):.2f}× smaller than raw float32 (every share after the prior, bytes summed; median belief "
        f"{med_ratio(d, 0.2, ('early', 'mid', 'late')):.2f}×), and every message's KL is below 1e-6 by "
        f"construction (max {fmt_kl(kl_max)} here: the encoder measures it and picks the coarsest step that "
        f"keeps it ≤ 8e-7). At 0.1 m: {total(d, 0.1):.2f}×. Early beliefs are the hardest: median "
        f"{med_ratio(d, 0.2, ('early',)):.2f}× at 0.2 m, the worst single belief {worst['cells'] * 4 / worst['bytes']:.2f}× "
        f"({worst['map']}, {worst['phase']}); late beliefs {med_ratio(d, 0.2, ('late',)):.2f}×.",
        f"- **How**: a uniform error bound on every cell needs ~6–8 bits per candidate for KL < 1e-6 (the "
        f"information table: near-lossless {u16} reaches only {total(u16, 0.2):.2f}×). But a cell d nats below "
        "the peak carries at most e^−d of the mass, so its error weighs e^−d in the KL; the optimal step for a "
        f"KL budget grows as e^(d/2). {d} uses that step, capped at 1 nat, so no cell is off by more than 0.5 "
        f"nats (max here {err_max:.2f}) and a product of experts keeps its vetoes and its tails within a factor "
        "e^0.5 — unlike logu8-clip, which moves every cell more than 14 nats below the peak up to it. The "
        "integer levels are then predicted from their neighbours (planar predictor), zigzagged, byte-planed "
        "and zstd-19 compressed.",
        f"- **{u8}** is {total(u8, 0.2):.2f}× at 0.2 m but at KL up to "
        f"{fmt_kl(max(r['kl'] for r in rows if r['codec'] == u8))} and with clipping errors up to "
        f"{max(r['max_err'] for r in rows if r['codec'] == u8):.0f} nats: a thin-link option only.",
        f"- **Cost** at 0.2 m: {d} encodes in {t[0]:.0f} µs and decodes in {t[1]:.0f} µs per belief (median, with "
        f"every check; the encoder tries ~8 steps by bisection and runs zstd at level 19), against "
        f"{t[2]:.0f} / {t[3]:.0f} µs for {u16}; at 0.1 m {t01[0]:.0f} / {t01[1]:.0f} µs. Beliefs are shared once "
        "per iteration (every few seconds of simulated time), so this is small next to the estimator.",
        "- **Effect on localization**: the robots fuse the decoded beliefs in both runtimes; the full experiment "
        "(docs/results/README.md) was rerun with this codec as the default.",
        "",
        'The information estimate ("h of best residual") is the histogram entropy (0.05-nat bins) of the '
        "smallest of: log b, its left difference, its 2-D second difference; h − log2 δ is what an ideal entropy "
        "coder with that predictor needs per candidate at a *uniform* step δ, the bound that a logkl-style "
        "step growing away from the peak gets under.",
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="missions per map and cell size (seeds 0..N-1)")
    parser.add_argument("--maps", nargs="+", default=list(builtin_map_names()))
    parser.add_argument("--out", type=Path, default=None, help="also write the markdown report here")
    args = parser.parse_args(argv)

    started = time.perf_counter()
    shared: list[Shared] = []
    for cell_m in CELLS_M:
        for name in args.maps:
            for seed in range(args.seeds):
                t0 = time.perf_counter()
                got = collect(name, cell_m, seed)
                shared += got
                print(
                    f"# {name} {cell_m:g} m seed {seed}: {len(got)} shared beliefs ({time.perf_counter() - t0:.1f} s)",
                    file=sys.stderr,
                    flush=True,
                )
    # warm the codecs (zstd contexts, numpy paths) outside the timings
    measure(shared[:3])
    rows = measure(shared)
    total_s = time.perf_counter() - started

    command = "benchmarks/bench_codecs.py " + " ".join(argv if argv is not None else sys.argv[1:])
    lines = [
        "# Benchmark: belief codecs on real beliefs",
        "",
        f"Command: `.venv/bin/python {command.strip()}` (total {total_s:.0f} s on a 2-core machine; "
        f"numpy {np.__version__}, zstandard {zstandard.__version__}, msgpack "
        f"{'.'.join(map(str, msgpack.version))}).",
        "",
        f"Beliefs: every local belief the robots shared in batch missions (3 robots, belief sharing, "
        f"uncalibrated sensors, seeds 0–{args.seeds - 1}) on {', '.join(args.maps)}, recorded before the "
        f"wire quantizes them. **early**: iterations {EARLY_ITERATIONS[0]}–{EARLY_ITERATIONS[-1]}; **late**: "
        f"each robot's last {LATE_SHARES} shares; iteration 0 (the uniform prior) is only in the "
        "last table. Bytes are the whole msgpack message (header, pose, grid fields and data) "
        "as published on `gsl/belief/<id>`; raw f32 is 4 B × grid cells (data alone, no header). KL is "
        "KL(p‖q) in nats after decoding and renormalising; max abs log error is over the finite cells. "
        "Times are medians over the beliefs of one call of `Wire.encode` / `Wire.decode` (with all "
        "validation), single-threaded. The summary counts every share after the prior (early, middle "
        "and late); the per-map table shows early and late.",
        "",
        "## Summary: the target (≥ 5× smaller than raw float32 at KL < 1e-6)",
        "",
        *summary_table(rows),
        "",
        "## Per map, cell size and phase",
        "",
        *detail_table(rows),
        "",
        "## What the beliefs hold",
        "",
        *information_table(rows),
        "",
        *findings(rows),
    ]
    return emit(lines, args.out)


if __name__ == "__main__":
    raise SystemExit(main())
