"""Benchmark of the rank estimator (swarm/estimator.py): one exact incremental ``add`` against the
memory-bandwidth floor and against a full recomputation, over N_e candidates × N samples.

Layout: ĉ (N_e, N_max) float32 and cnt (N_e, N_max) int32, candidate-major. One add reads ĉ
(4 B) and reads and writes cnt (2 × 4 B) per (i, t): the floor is 12 B · N · N_e at 10 GB/s.
Full recomputation: the numba re-rank RankEstimator uses for big batches (argsort per candidate),
and the numpy reference ``full_log_likelihood`` (sort + searchsorted per column).

    .venv/bin/python benchmarks/bench_estimator.py [--repeat R] [--out docs/benchmarks-estimator.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from swarm.estimator import EstimatorParams, RankEstimator, full_log_likelihood  # noqa: E402

CANDIDATES = (1000, 6000, 24000)
SAMPLES = (100, 500, 2000)
FLOOR_BYTES_PER_SEC = 10e9
BYTES_PER_ENTRY = 4 + 2 * 4
# sizes where the numpy reference is not timed (it would dominate the run); none at present: the
# whole benchmark takes about 25 s on 2 cores
SKIP_REFERENCE: set[tuple[int, int]] = set()


def history(n_e: int, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(n,) measurements and (n, n_e) float32 predictions with 30 % exact zeros (ties, as below the
    plume model's floor)."""
    predictions = rng.random((n, n_e), dtype=np.float32)
    predictions[rng.random((n, n_e)) < 0.3] = 0.0
    return rng.random(n), predictions


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def copy_bandwidth_gbps() -> float:
    """Measured copy bandwidth (read + write bytes per second) on 256 MB arrays, in GB/s."""
    source = np.ones(32 * 2**20)
    target = np.empty_like(source)
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        np.copyto(target, source)
        times.append(time.perf_counter() - t0)
    return 2 * source.nbytes / min(times) / 1e9


def bench_one(n_e: int, n: int, repeat: int, rng: np.random.Generator) -> dict:
    params = EstimatorParams()
    z, predictions = history(n_e, n + repeat, rng)
    estimator = RankEstimator(n_e, params)
    t0 = time.perf_counter()
    estimator.add_many(z[: n - 1], predictions[: n - 1])  # re-rank path (K ≫ log N)
    rerank_s = time.perf_counter() - t0
    adds = []
    for k in range(repeat):
        t0 = time.perf_counter()
        estimator.add(float(z[n - 1 + k]), predictions[n - 1 + k])
        adds.append(time.perf_counter() - t0)
    row = {
        "n_e": n_e,
        "n": n,
        "add_s": statistics.median(adds),
        "add_min_s": min(adds),
        "floor_s": BYTES_PER_ENTRY * n * n_e / FLOOR_BYTES_PER_SEC,
        "rerank_s": rerank_s,
        "reference_s": None,
    }
    if (n_e, n) not in SKIP_REFERENCE:
        t0 = time.perf_counter()
        full_log_likelihood(z[:n], predictions[:n], params)
        row["reference_s"] = time.perf_counter() - t0
    return row


def fmt_ms(seconds: float | None) -> str:
    if seconds is None:
        return "skipped"
    ms = seconds * 1e3
    return f"{ms:.3g} ms" if ms < 1000 else f"{seconds:.2f} s"


def table(rows: list[dict]) -> str:
    lines = [
        "| N_e | N | incremental add (median) | best add | floor (12 B/entry at 10 GB/s) | add / floor "
        "| full re-rank (numba) | full reference (numpy) | add speed-up vs re-rank |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['n_e']} | {r['n']} | **{fmt_ms(r['add_s'])}** | {fmt_ms(r['add_min_s'])} | {fmt_ms(r['floor_s'])} "
            f"| {r['add_s'] / r['floor_s']:.2f} | {fmt_ms(r['rerank_s'])} | {fmt_ms(r['reference_s'])} "
            f"| {r['rerank_s'] / r['add_s']:.0f}× |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=15, help="timed adds per size (median reported)")
    parser.add_argument("--out", type=Path, default=None, help="also write the markdown report here")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    rng = np.random.default_rng(args.seed)
    # compile (or load the numba cache) outside the timings
    warm = RankEstimator(8)
    warm.add_many(*history(8, 200, rng))
    warm.add(0.5, np.zeros(8, dtype=np.float32))

    rows = []
    started = time.perf_counter()
    for n_e in CANDIDATES:
        for n in SAMPLES:
            row = bench_one(n_e, n, args.repeat, rng)
            rows.append(row)
            print(f"# N_e={n_e} N={n}: add {fmt_ms(row['add_s'])}", file=sys.stderr, flush=True)
    total_s = time.perf_counter() - started

    import numba

    command = "benchmarks/bench_estimator.py " + " ".join(argv if argv is not None else sys.argv[1:])
    header = (
        f"Machine: {cpu_name()}, {os.cpu_count()} CPUs, "
        f"numba {numba.__version__} with {numba.get_num_threads()} threads, numpy {np.__version__}; "
        f"measured copy bandwidth {copy_bandwidth_gbps():.1f} GB/s (read + write). "
        f"Predictions uniform with 30 % exact zeros; median and best of {args.repeat} adds; "
        f"total {total_s:.0f} s."
    )
    report = (
        "\n\n".join(
            [
                "# Benchmark: rank estimator",
                f"Command: `.venv/bin/python {command.strip()}`",
                header,
                table(rows),
                "Layout: ĉ (N_e, N_max) float32 and cnt (N_e, N_max) int32, candidate-major; one add reads ĉ "
                "and reads + writes cnt once per (i, t), i.e. 12 B per entry. The re-rank column is "
                "`RankEstimator.add_many` of N−1 samples into an empty estimator (argsort per candidate, "
                "numba prange); the reference column is `full_log_likelihood` (numpy sort + searchsorted).",
                "The floor assumes DRAM at 10 GB/s. A CPU with a large last-level cache holds the smaller "
                "states (12 B · N_max · N_e is 98 MB at N_e = 6000, N_max = 2048) and beats it; on a shared "
                "VM single adds vary by up to 3× between runs, so the best add is shown next to the median.",
            ]
        )
        + "\n"
    )
    print(report)
    if args.out is not None:
        args.out.write_text(report)
        print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
