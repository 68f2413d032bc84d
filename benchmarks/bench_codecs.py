"""Benchmark of the belief codecs (swarm/protocol.py) on real beliefs: belief message size against
raw float32 (4 B × grid cells), the KL divergence each codec introduces, and encode / decode time,
on the local beliefs robots share during batch missions on every built-in map, at the default 0.2 m
belief cell and at 0.1 m, early (iterations 1–3) and late (each robot's last 3 shares) separately.

Besides the three wire codecs it measures two experimental variants that are NOT wire codecs (no
decoder in swarm/protocol.py understands them), to show what a better near-lossless codec could
gain: the default's levels with zstd level 19, and a fixed-step log quantizer (2^-9 nats, so at
most 1e-3 nats of error on every cell, no clipping) with 2-D prediction of the levels before zstd.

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
from scipy import ndimage

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from tables import emit  # noqa: E402

from swarm.protocol import BELIEF_CODECS, DEFAULT_BELIEF_CODEC, BeliefMessage, Wire  # noqa: E402
from tools.batch import MissionConfig, build_mission, run_mission  # noqa: E402
from world.maps import builtin_map_names  # noqa: E402

CELLS_M = (0.2, 0.1)
EARLY_ITERATIONS = (1, 2, 3)     # iteration 0 is the uniform prior, reported on its own
LATE_SHARES = 3
TARGET_RATIO = 5.0
TARGET_KL = 1e-6
STEP_NATS = 2.0 ** -9            # the fixed-step variant: |error| ≤ 2^-10 nats ≈ 1e-3 on every cell


class Shared(NamedTuple):
    """One local belief a robot shared: over the candidates of ``free``."""

    map: str
    cell_m: float
    seed: int
    robot: int
    iteration: int
    share_index: int           # 0, 1, 2, ... in the robot's own order
    shares_of_robot: int
    log_belief: np.ndarray
    free: np.ndarray


# ------------------------------------------------------------------------------ collection
def collect(map_name: str, cell_m: float, seed: int) -> list[Shared]:
    """Fly one batch mission and keep every local belief each robot shares, as its estimator
    computed it (Robot._share sends it through the codec, so its message holds the quantized
    version)."""
    config = MissionConfig(map=map_name, seed=seed, belief_cell_m=cell_m)
    mission = build_mission(config)
    raw: dict[int, list[tuple[int, np.ndarray]]] = collections.defaultdict(list)
    for robot in mission.robots:
        share = robot._share

        def recording_share(t_s, pose, share=share, robot=robot):
            log_b = np.array(robot.estimator.log_belief(), dtype=float)
            out = share(t_s, pose)
            belief = next(m for m in out if isinstance(m, BeliefMessage))
            raw[robot.id].append((belief.iteration, log_b))
            return out

        robot._share = recording_share
    run_mission(config, mission=mission)
    free = mission.grid.free.copy()
    return [Shared(map_name, cell_m, seed, rid, it, i, len(lst), lb, free)
            for rid, lst in sorted(raw.items()) for i, (it, lb) in enumerate(lst)]


def phase(s: Shared) -> str | None:
    if s.iteration == 0:
        return "prior"
    if s.iteration in EARLY_ITERATIONS:
        return "early"
    if s.share_index >= s.shares_of_robot - LATE_SHARES:
        return "late"
    return None


# -------------------------------------------------------------------- experimental variants
def _header(msg: BeliefMessage, free: np.ndarray, cell_m: float) -> dict:
    return {"v": 1, "type": "belief", "sender": msg.sender, "seq": msg.seq, "stamp_ns": time.time_ns(),
            "t_sim": float(msg.t_sim), "iteration": msg.iteration, "pose": [float(v) for v in msg.pose[:3]],
            "shape": list(free.shape), "cell_m": cell_m}


def encode_zstd19(msg: BeliefMessage, free: np.ndarray, cell_m: float) -> bytes:
    """logu16-zstd's exact levels, compressed with zstd level 19 instead of 3 (lossless change)."""
    full = np.full(free.size, -np.inf)
    full[free.reshape(-1)] = msg.log_belief
    finite = np.isfinite(full)
    lmax, lmin = float(full[finite].max()), float(full[finite].min())
    span = lmax - lmin
    q = np.full(full.size, 65535.0)
    q[finite] = np.rint((full[finite] - lmin) / span * 65534) if span > 0 else 0.0
    data = zstandard.ZstdCompressor(level=19).compress(q.astype("<u2").tobytes())
    return msgpack.packb({**_header(msg, free, cell_m), "enc": "x-logu16-zstd19", "lmin": lmin, "lmax": lmax,
                          "data": data}, use_bin_type=True)


def decode_zstd19(payload: bytes) -> np.ndarray:
    m = msgpack.unpackb(payload, raw=False)
    q = np.frombuffer(zstandard.ZstdDecompressor().decompress(m["data"]), dtype="<u2")
    out = m["lmin"] + q.astype(np.float64) * ((m["lmax"] - m["lmin"]) / 65534)
    out[q == 65535] = -np.inf
    return out


def encode_step_pred(msg: BeliefMessage, free: np.ndarray, cell_m: float) -> bytes:
    """Fixed-step log levels k = rint((l − lmax) / step) over the full grid; cells with no finite
    value are filled with their nearest finite neighbour's level (any fill works: they are masked
    on decoding); the 2-D second difference of the levels, zigzag, byte-shuffled uint16 (uint32
    when a residual does not fit), after a bit mask of the −inf cells, in one zstd-3 frame."""
    full = np.full(free.size, -np.inf)
    full[free.reshape(-1)] = msg.log_belief
    grid = full.reshape(free.shape)
    finite = np.isfinite(grid)
    lmax = float(grid[finite].max())
    k = np.zeros(grid.shape)
    k[finite] = np.rint((grid[finite] - lmax) / STEP_NATS)
    nearest = ndimage.distance_transform_edt(~finite, return_distances=False, return_indices=True)
    k = k[tuple(nearest)].astype(np.int64)
    e = np.diff(np.diff(k, axis=0, prepend=0), axis=1, prepend=0).reshape(-1)
    z = ((e << 1) ^ (e >> 63)).astype(np.uint64)
    width = 2 if z.max() < 1 << 16 else 4
    shuffled = np.ascontiguousarray(z.astype(f"<u{width}").view(np.uint8).reshape(-1, width).T).tobytes()
    data = zstandard.ZstdCompressor(level=3).compress(np.packbits(~finite.reshape(-1)).tobytes() + shuffled)
    return msgpack.packb({**_header(msg, free, cell_m), "enc": "x-logstep-pred-zstd", "lmax": lmax,
                          "step": STEP_NATS, "width": width, "data": data}, use_bin_type=True)


def decode_step_pred(payload: bytes) -> np.ndarray:
    m = msgpack.unpackb(payload, raw=False)
    ny, nx = m["shape"]
    n, width = ny * nx, m["width"]
    raw = zstandard.ZstdDecompressor().decompress(m["data"])
    mask_bytes = (n + 7) // 8
    masked = np.unpackbits(np.frombuffer(raw[:mask_bytes], dtype=np.uint8))[:n].astype(bool)
    z = np.frombuffer(raw[mask_bytes:], dtype=np.uint8).reshape(width, n).T.copy().view(f"<u{width}").reshape(-1)
    z = z.astype(np.int64)
    e = (z >> 1) ^ -(z & 1)
    k = np.cumsum(np.cumsum(e.reshape(ny, nx), axis=0), axis=1).reshape(-1)
    out = m["lmax"] + k * m["step"]
    out[masked] = -np.inf
    return out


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
    return {"belief_entropy": float(-(nz * np.log(nz)).sum()),
            "mass99": int(np.searchsorted(np.cumsum(ordered), 0.99) + 1)}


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
        if ph is None:
            continue
        free_flat = s.free.reshape(-1)
        msg = BeliefMessage(s.robot, 1, 1.0, s.iteration, np.zeros(3), s.log_belief)
        finite = np.isfinite(s.log_belief)
        base = {"map": s.map, "cell_m": s.cell_m, "phase": ph, "cells": s.free.size, "candidates": s.log_belief.size,
                "range": float(np.ptp(s.log_belief[finite])),
                "distinct": len(np.unique(s.log_belief)) / s.log_belief.size,
                "entropy_bits": residual_entropy_bits(s.log_belief, s.free), **spread(s.log_belief)}
        for codec in (*BELIEF_CODECS, "x-logu16-zstd19", "x-logstep-pred-zstd"):
            t0 = time.perf_counter_ns()
            if codec in BELIEF_CODECS:
                key = (s.map, s.cell_m, codec)
                if key not in wires:
                    wires[key] = Wire(s.free, s.cell_m, codec)
                wire = wires[key]
                t0 = time.perf_counter_ns()
                payload = wire.encode(msg)
                t1 = time.perf_counter_ns()
                decoded = wire.decode(wire.keys.belief(s.robot), payload).log_belief
            else:
                enc, dec = ((encode_zstd19, decode_zstd19) if codec == "x-logu16-zstd19"
                            else (encode_step_pred, decode_step_pred))
                payload = enc(msg, s.free, s.cell_m)
                t1 = time.perf_counter_ns()
                decoded = dec(payload)[free_flat]
            t2 = time.perf_counter_ns()
            header = len(payload) - len(msgpack.unpackb(payload, raw=False)["data"])
            rows.append({**base, "codec": codec, "bytes": len(payload), "header_bytes": header,
                         "kl": kl(s.log_belief, decoded),
                         "max_err": float(np.max(np.abs(decoded[finite] - s.log_belief[finite]))),
                         "encode_us": (t1 - t0) / 1e3, "decode_us": (t2 - t1) / 1e3})
    return rows


# ------------------------------------------------------------------------------- reporting
def fmt_kl(v: float) -> str:
    return "0" if v == 0 else ("inf" if not np.isfinite(v) else f"{v:.1e}")


def detail_table(rows: list[dict]) -> list[str]:
    groups = collections.defaultdict(list)
    for r in rows:
        if r["phase"] != "prior":
            groups[(r["cell_m"], r["map"], r["phase"], r["codec"])].append(r)
    codecs = list(dict.fromkeys(r["codec"] for r in rows))
    lines = ["| cell | map | phase | beliefs | log range (nats, median) | codec | bytes median | bytes max "
             "| raw f32 / encoded (median) | KL median | KL max | max abs log error (nats) "
             "| encode µs | decode µs |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    keys = sorted(groups, key=lambda k: (-k[0], k[1], k[2] != "early", codecs.index(k[3])))
    for key in keys:
        g = groups[key]
        cell, name, ph, codec = key
        b = [r["bytes"] for r in g]
        ratio = g[0]["cells"] * 4 / statistics.median(b)
        lines.append(f"| {cell:g} m | {name} | {ph} | {len(g)} | {statistics.median(r['range'] for r in g):.1f} "
                     f"| {codec} | {statistics.median(b):.0f} | {max(b)} | **{ratio:.2f}×** "
                     f"| {fmt_kl(statistics.median(r['kl'] for r in g))} | {fmt_kl(max(r['kl'] for r in g))} "
                     f"| {max(r['max_err'] for r in g):.1e} "
                     f"| {statistics.median(r['encode_us'] for r in g):.0f} "
                     f"| {statistics.median(r['decode_us'] for r in g):.0f} |")
    return lines


def summary_table(rows: list[dict]) -> list[str]:
    """Per cell size and codec, over every map and both phases: does the issue's target hold?"""
    groups = collections.defaultdict(list)
    for r in rows:
        if r["phase"] != "prior":
            groups[(r["cell_m"], r["codec"])].append(r)
    codecs = list(dict.fromkeys(r["codec"] for r in rows))
    lines = ["| cell (grid cells, raw f32 bytes) | codec | raw / encoded: median (worst) | KL: median (max) "
             "| beliefs meeting ≥ 5× and KL < 1e-6 |",
             "|---|---|---|---|---|"]
    for key in sorted(groups, key=lambda k: (-k[0], codecs.index(k[1]))):
        g = groups[key]
        cells = g[0]["cells"]
        ratios = [r["cells"] * 4 / r["bytes"] for r in g]
        ok = sum(1 for r, x in zip(g, ratios) if x >= TARGET_RATIO and r["kl"] < TARGET_KL)
        lines.append(f"| {key[0]:g} m ({cells}, {4 * cells} B) | {key[1]} | {statistics.median(ratios):.2f}× "
                     f"({min(ratios):.2f}×) | {fmt_kl(statistics.median(r['kl'] for r in g))} "
                     f"({fmt_kl(max(r['kl'] for r in g))}) | {ok}/{len(g)} |")
    return lines


KL_STEP_NATS = math.sqrt(24 * TARGET_KL)   # uniform error in ±δ/2: KL ≈ Var/2 = δ²/24


def ideal_bits(h_bits: float, step_nats: float) -> float:
    return max(h_bits - math.log2(step_nats), 0.0) if math.isfinite(h_bits) else 0.0


def information_table(rows: list[dict]) -> list[str]:
    """What the beliefs hold: range, distinct values, the entropy estimate and what it allows."""
    groups = collections.defaultdict(list)
    for r in rows:
        if r["codec"] == DEFAULT_BELIEF_CODEC:
            groups[(r["cell_m"], r["map"], r["phase"])].append(r)
    lines = ["| cell | map | phase | beliefs | log range (nats): min / median / max | entropy (nats, median) "
             "| cells holding 99 % (median) | distinct values / candidates "
             f"| {DEFAULT_BELIEF_CODEC} bytes (median) | h of best residual (bits + log2 nats, median) "
             f"| bits / cell at KL 1e-6 (step {KL_STEP_NATS:.1e} nats) | best raw / encoded at KL 1e-6, ideal coder "
             "| KL an ideal coder needs for 5× |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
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
        tail = (f"| {h:.2f} | {bits:.1f} | {best:.1f}× | {fmt_kl(kl5)} |" if math.isfinite(h)
                else "| — | 0 | — | 0 |")
        lines.append(f"| {key[0]:g} m | {key[1]} | {key[2]} | {len(g)} | {min(rng):.1f} / {statistics.median(rng):.1f} "
                     f"/ {max(rng):.1f} | {statistics.median(r['belief_entropy'] for r in g):.2f} "
                     f"| {statistics.median(r['mass99'] for r in g):.0f} "
                     f"| {statistics.median(r['distinct'] for r in g):.2f} "
                     f"| {statistics.median(r['bytes'] for r in g):.0f} " + tail)
    return lines


def findings(rows: list[dict]) -> list[str]:
    """The conclusions, with the numbers of this run."""
    def group(codec, cell, ph):
        by_map = collections.defaultdict(list)
        for r in rows:
            if r["codec"] == codec and r["cell_m"] == cell and r["phase"] == ph:
                by_map[r["map"]].append(r)
        return by_map

    def span_text(lo, hi, fmt="{:.1f}", unit="×"):
        a, b = fmt.format(lo), fmt.format(hi)
        return f"{a}{unit}" if a == b else f"{a}–{b}{unit}"

    def ratios(codec, cell, ph):
        meds = [statistics.median(r["cells"] * 4 / r["bytes"] for r in g) for g in group(codec, cell, ph).values()]
        return span_text(min(meds), max(meds)) if meds else "–"

    def meeting(codec, cell):
        """(map, phase) groups whose median belief meets the target."""
        out = []
        for ph in ("early", "late"):
            for m, g in sorted(group(codec, cell, ph).items()):
                if (statistics.median(r["cells"] * 4 / r["bytes"] for r in g) >= TARGET_RATIO
                        and statistics.median(r["kl"] for r in g) < TARGET_KL):
                    out.append(f"{m} {ph}")
        return out

    def change(lo, hi):
        """A ratio range of sizes as 'a–b % smaller' (or larger)."""
        def one(x):
            return f"{abs(1 - x):.0%} {'smaller' if x <= 1 else 'larger'}"
        return one(hi) if f"{lo:.2f}" == f"{hi:.2f}" else f"from {one(hi)} to {one(lo)}"

    def kl_max(codec, cells=CELLS_M):
        return fmt_kl(max(r["kl"] for r in rows if r["codec"] == codec and r["cell_m"] in cells
                          and r["phase"] != "prior"))

    def ideal(cell, ph):
        out = []
        for g in group(DEFAULT_BELIEF_CODEC, cell, ph).values():
            h = statistics.median(r["entropy_bits"] for r in g)
            header = statistics.median(r["header_bytes"] for r in g)
            out.append(4 * g[0]["cells"] / (header + ideal_bits(h, KL_STEP_NATS) * g[0]["candidates"] / 8))
        return span_text(min(out), max(out))

    def med(key, codec, cell, ph):
        return statistics.median(r[key] for g in group(codec, cell, ph).values() for r in g)

    def vs_default(codec, key):
        """(min, max) over map × cell × phase of the median of codec's ``key`` over the default's."""
        out = []
        for cell in CELLS_M:
            for ph in ("early", "late"):
                base, other = group(DEFAULT_BELIEF_CODEC, cell, ph), group(codec, cell, ph)
                out += [statistics.median(r[key] for r in other[m]) / statistics.median(r[key] for r in base[m])
                        for m in base]
        return min(out), max(out)

    def span_of(key, codecs, cells=CELLS_M, phases=("early", "late")):
        v = [statistics.median(r[key] for r in g) for c in codecs for cell in cells for ph in phases
             for g in group(c, cell, ph).values()]
        return min(v), max(v)

    prior = [r["cells"] * 4 / r["bytes"] for r in rows if r["codec"] == DEFAULT_BELIEF_CODEC and r["phase"] == "prior"]
    d, u8, step = DEFAULT_BELIEF_CODEC, "logu8-clip", "x-logstep-pred-zstd"
    cand = med("candidates", d, 0.2, "late")
    header = med("header_bytes", d, 0.2, "late")
    budget = (4 * med("cells", d, 0.2, "late") / TARGET_RATIO - header) * 8 / cand

    def mass_text(cell, ph):
        meds = [statistics.median(r["mass99"] for r in g) for g in group(d, cell, ph).values()]
        return span_text(min(meds), max(meds), "{:.0f}", "")

    def bits_text(cell):
        meds = [ideal_bits(statistics.median(r["entropy_bits"] for r in g), KL_STEP_NATS)
                for ph in ("early", "late") for g in group(d, cell, ph).values()]
        return span_text(min(meds), max(meds), "{:.0f}", "")
    late_range = span_of("range", [d], (0.2,), ("late",))
    step_size, step_time = vs_default(step, "bytes"), vs_default(step, "encode_us")
    z19_size, z19_time = vs_default("x-logu16-zstd19", "bytes"), vs_default("x-logu16-zstd19", "encode_us")
    t_enc, t_dec = span_of("encode_us", [d, u8]), span_of("decode_us", [d, u8])
    gap = statistics.median((r["bytes"] - r["header_bytes"]) * 8 / r["candidates"] - ideal_bits(r["entropy_bits"],
                                                                                               STEP_NATS)
                            for r in rows if r["codec"] == step and r["phase"] != "prior"
                            and math.isfinite(r["entropy_bits"]))
    return [
        "## Findings", "",
        f"- **At the default 0.2 m grid the target does not hold.** {d} is {ratios(d, 0.2, 'early')} smaller than "
        f"raw float32 early in a mission and {ratios(d, 0.2, 'late')} late (medians per map), at KL ≤ "
        f"{kl_max(d, (0.2,))}: near-lossless, as intended (at most {med('max_err', d, 0.2, 'late'):.1e} nats of "
        "error per cell late), but less than half the 5× asked for. The only beliefs that reach 5× are the "
        f"uniform prior (iteration 0, {min(prior):.0f}–{max(prior):.0f}× because all its levels are equal) and "
        "early beliefs with hardly any readings yet.",
        f"- **At 0.1 m (4000 cells) it holds "
        f"{'for ' + ', '.join(meeting(d, 0.1)) if meeting(d, 0.1) else 'for no map and phase'}** (median belief): "
        f"{ratios(d, 0.1, 'early')} early, {ratios(d, 0.1, 'late')} late. A finer grid compresses better because "
        "neighbouring cells are more alike and more of them tie, but late beliefs stay near 3×.",
        "- **Why: the beliefs are broad, rough from cell to cell, and no cell may be coarsened.** Early "
        f"beliefs spread 99 % of their mass over {mass_text(0.2, 'early')} of the ~{cand:.0f} candidates, late ones "
        f"over {mass_text(0.2, 'late')} (0.2 m, medians per map), and the cells outside that set still matter: with "
        "product-of-experts fusion a cell's log value adds to the other robots', so a cell far below one robot's "
        "peak can be another's MAP. The codec therefore keeps one absolute error bound on every cell instead of "
        "coarsening the tail as a KL-only codec would. And the log values are rough: the rank likelihood "
        "−ssq/(2σ²n²) of each candidate depends on the plume model's predictions along the robot's path, "
        "which change sharply across the wake and near obstacles; "
        f"{med('distinct', d, 0.2, 'late'):.0%} of the late candidates have a value no other cell has, and 2-D "
        "prediction barely shrinks the residuals (h of the best residual ≈ 0 bits + log2 nats, i.e. a spread of "
        "about a nat per cell after prediction). Uniform quantization with error ±δ/2 gives KL ≈ δ²/24, so "
        f"KL < 1e-6 needs δ ≤ {KL_STEP_NATS:.1e} nats, i.e. h − log2 δ ≈ {bits_text(0.2)} bits per candidate even "
        f"with an ideal entropy coder: at most {ideal(0.2, 'late')} at 0.2 m late ({ideal(0.2, 'early')} early), "
        f"against the ≈ {budget:.1f} bits per candidate that 5× leaves once the ~{header:.0f} B message header is "
        "paid. Reaching 5× at 0.2 m needs KL of 1e-5 or more (last column of the table above), or an error that "
        f"grows away from the peak. At 0.1 m an ideal coder could just reach it ({ideal(0.1, 'late')} late).",
        f"- **logu8-clip reaches the size** ({ratios(u8, 0.2, 'early')} early, {ratios(u8, 0.2, 'late')} late at "
        f"0.2 m) **but not the KL** (up to {kl_max(u8)}), and it does so by clipping: late beliefs span "
        f"{late_range[0]:.0f}–{late_range[1]:.0f} nats (medians per map), "
        f"so cells more than 14 nats below the peak are moved up to it (errors up to "
        f"{max(r['max_err'] for r in rows if r['codec'] == u8):.0f} nats). Those cells can still decide a product "
        "of experts (a cell at −20 nats for one robot and at the peak for two others), so it stays a thin-link "
        "option, not the default.",
        f"- **The best near-lossless variant found, {step}** (not a wire codec: fixed step 2^-9 nats on log b, "
        "so |error| ≤ 1e-3 nats on every finite cell, no clipping, no zero; the 2-D second difference of the "
        "integer levels with the non-finite cells filled from their nearest neighbour, zigzag, byte-shuffled "
        "uint16, a bit mask of the −inf cells, one zstd-3 frame), reaches "
        f"{ratios(step, 0.2, 'early')} early and {ratios(step, 0.2, 'late')} late at 0.2 m, "
        f"{ratios(step, 0.1, 'early')} and {ratios(step, 0.1, 'late')} at 0.1 m, KL ≤ {kl_max(step)}: "
        f"per map and phase, {change(*step_size)} "
        f"than {d}, at {step_time[0]:.1f}–{step_time[1]:.1f}× its encode time, still far from 5× at "
        f"0.2 m. zstd level 19 on the default's levels is {change(*z19_size)} "
        f"for {z19_time[0]:.0f}–{z19_time[1]:.0f}× the encode time. An entropy coder closer to the bound (arithmetic "
        "coding of the residuals) could gain the "
        f"≈ {gap:.1f} bits per candidate between {step} and the ideal coder at the same step, which still "
        "leaves 5× out of reach at 0.2 m for any codec with a uniform error "
        "bound that meets KL < 1e-6.",
        f"- The zstd codecs cost {t_enc[0]:.0f}–{t_enc[1]:.0f} µs to encode and {t_dec[0]:.0f}–{t_dec[1]:.0f} µs "
        "to decode per belief (medians, with every check), small next to the 1 s sensing period and "
        "comparable to a Zenoh round trip; raw-f32 is the fastest and the largest.",
        "",
        "The information estimate (\"h of best residual\") is the histogram entropy (0.05-nat bins) of the "
        "smallest of: log b, its left difference, its 2-D second difference; h − log2 δ is what an ideal entropy "
        "coder with that predictor needs per candidate at step δ. A smarter predictor could need less, so the "
        "\"best\" columns are estimates, not proofs.",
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
                print(f"# {name} {cell_m:g} m seed {seed}: {len(got)} shared beliefs "
                      f"({time.perf_counter() - t0:.1f} s)", file=sys.stderr, flush=True)
    # warm the codecs (zstd contexts, numpy paths) outside the timings
    measure(shared[:3])
    rows = measure(shared)
    total_s = time.perf_counter() - started

    command = "benchmarks/bench_codecs.py " + " ".join(argv if argv is not None else sys.argv[1:])
    lines = [
        "# Benchmark: belief codecs on real beliefs", "",
        f"Command: `.venv/bin/python {command.strip()}` (total {total_s:.0f} s on a shared 2-core machine; "
        f"numpy {np.__version__}, zstandard {zstandard.__version__}, msgpack "
        f"{'.'.join(map(str, msgpack.version))}).", "",
        f"Beliefs: every local belief the robots shared in batch missions (3 robots, belief sharing, "
        f"uncalibrated sensors, seeds 0–{args.seeds - 1}) on {', '.join(args.maps)}, recorded before the "
        f"wire quantizes them. **early**: iterations {EARLY_ITERATIONS[0]}–{EARLY_ITERATIONS[-1]}; **late**: "
        f"each robot's last {LATE_SHARES} shares; iteration 0 (the uniform prior) is only in the "
        "last table. Bytes are the whole msgpack message (header, pose, grid fields and data) "
        "as published on `gsl/belief/<id>`; raw f32 is 4 B × grid cells (data alone, no header). KL is "
        "KL(p‖q) in nats after decoding and renormalising; max abs log error is over the finite cells. "
        "Times are medians over the beliefs of one call of `Wire.encode` / `Wire.decode` (with all "
        "validation), single-threaded. Codecs starting with `x-` are experimental variants measured "
        "here only; they are not wire codecs.", "",
        "## Summary: the target (≥ 5× smaller than raw float32 at KL < 1e-6)", "",
        *summary_table(rows), "",
        "## Per map, cell size and phase", "",
        *detail_table(rows), "",
        "## What the beliefs hold", "",
        *information_table(rows), "",
        *findings(rows),
    ]
    return emit(lines, args.out)


if __name__ == "__main__":
    raise SystemExit(main())
