"""Scalability sweep (paper §4.3): all-to-all belief sharing costs O(M²·N_e) bytes per iteration,
fusion O(M·N_e) per robot. Measures, for M robots and N_e belief cells:

1. in one process, the per-iteration work of one robot: bytes of one encoded belief (default
   codec) and the full mesh's M·(M−1) copies, fusion time of M beliefs, allocation time, encode and
   decode time — on realistic log-beliefs (smooth, 20–45 nats of range, like the robots' own);
2. in the Zenoh swarm (one process per robot), the wall time and CPU per iteration and the bytes
   per iteration actually sent, for the peer mesh and the router, on a fixed span of simulated time.

    .venv/bin/python benchmarks/bench_scalability.py --out docs/scalability.md --plot docs/img/scalability.png
"""

from __future__ import annotations

import argparse
import datetime
import os
import shlex
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_swarm import swarm_up  # noqa: E402
from tables import emit, median_time  # noqa: E402

from knowledge.build import belief_grid  # noqa: E402
from swarm import fusion  # noqa: E402
from swarm.allocation import allocate  # noqa: E402
from swarm.wire import BeliefMessage, Wire  # noqa: E402
from world.maps import resolve_map  # noqa: E402

CELLS = {1000: 0.2, 4000: 0.1, 16000: 0.05}  # N_e (grid cells of the 10 m × 4 m map) → cell size


def realistic_log_belief(grid, rng: np.random.Generator, span_nats: float = 30.0) -> np.ndarray:
    """A smooth log-belief over the candidates: a few broad bumps, ``span_nats`` from top to bottom."""
    xy = grid.centers_m()
    log_b = np.zeros(len(xy))
    for _ in range(3):
        c = rng.uniform([0, 0], [10, 4])
        log_b -= rng.uniform(0.5, 2.0) * np.sum((xy - c) ** 2, axis=1) / rng.uniform(1.0, 4.0)
    log_b += 0.05 * rng.standard_normal(len(xy))
    log_b = (log_b - log_b.max()) * (span_nats / np.ptp(log_b))
    return fusion.normalize_log(log_b)


def component_rows(teams: list[int], cells: list[int], repeat: int) -> tuple[list[str], dict]:
    spec = resolve_map("wind_tunnel")
    rng = np.random.default_rng(0)
    rows, data = [], {}
    for n_cells in cells:
        grid = belief_grid(spec, CELLS[n_cells])
        wire = Wire(grid.free, grid.cell_size_m)
        beliefs = [realistic_log_belief(grid, rng) for _ in range(max(teams))]
        msgs = [BeliefMessage(0, 1, 0.0, 1, np.zeros(3), b) for b in beliefs]
        payloads = [wire.encode(m) for m in msgs]
        size = statistics.mean(len(p) for p in payloads)
        enc = median_time(lambda: wire.encode(msgs[0]), repeat)
        dec = median_time(lambda: wire.decode("gsl/belief/0", payloads[0]), repeat)
        xy_all = rng.uniform([0.5, 0.5], [2.0, 3.5], size=(max(teams), 2))
        for m in teams:
            fuse = median_time(lambda: fusion.fuse(beliefs[:m]), repeat)
            p = fusion.probabilities(fusion.fuse(beliefs[:m]))
            alloc = median_time(lambda: allocate(p, grid, xy_all[:m]), max(3, repeat // 5))
            mesh = m * (m - 1) * size
            data[(n_cells, m)] = dict(size=size, mesh=mesh, fuse=fuse, alloc=alloc, enc=enc, dec=dec)
            rows.append(
                f"| {n_cells} | {grid.n_candidates} | {m} | {size:.0f} | {4 * n_cells} | {mesh / 1e3:.1f} | "
                f"{1e3 * fuse:.2f} | {1e3 * alloc:.1f} | {1e6 * enc:.0f} / {1e6 * dec:.0f} | "
                f"{1e3 * ((m - 1) * dec + fuse + alloc + enc):.1f} |"
            )
            print(rows[-1], flush=True)
    return rows, data


def swarm_rows(teams: list[int], sim_s: float, map_name: str) -> tuple[list[str], dict]:
    rows, data = [], {}
    for m in teams:
        for topology in ("peer", "router"):
            base = ["--map", map_name, "--seed", "0", "--robots", str(m), "--topology", topology]
            _, start_wall, start_cpu = swarm_up(base + ["--max-time-s", "0.2"])
            record, _, cpu = swarm_up(base + ["--max-time-s", str(sim_s)])
            its = max(record["iterations"], 1)
            loop_cpu = max(cpu - start_cpu, 0.0)
            belief_per_it = record["bytes_sent"]["total"] / its
            data[(m, topology)] = dict(
                wall_it=record["loop_wall_s"] / its, cpu_it=loop_cpu / its, bytes_it=belief_per_it, start=start_wall
            )
            rows.append(
                f"| {m} | {topology} | {its} | {record['loop_wall_s']:.1f} | "
                f"{record['loop_wall_s'] / its:.2f} | {loop_cpu / its:.2f} | "
                f"{100 * loop_cpu / max(record['loop_wall_s'], 1e-9):.0f} | {belief_per_it / 1e3:.1f} | "
                f"{start_wall:.1f} |"
            )
            print(rows[-1], flush=True)
    return rows, data


def plot(comp: dict, swarm: dict, teams: list[int], cells: list[int], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    ms = np.array(teams, dtype=float)
    for n_cells in cells:
        mesh = [comp[(n_cells, m)]["mesh"] / 1e3 for m in teams]
        (line,) = axes[0].loglog(ms, mesh, "o", label=f"N_e = {n_cells} (measured sizes)")
        s = comp[(n_cells, teams[0])]["size"]
        axes[0].loglog(ms, ms * (ms - 1) * s / 1e3, "-", color=line.get_color(), lw=0.8)
        fuse = [1e3 * comp[(n_cells, m)]["fuse"] for m in teams]
        (line,) = axes[1].loglog(ms, fuse, "o", label=f"N_e = {n_cells}")
        k = fuse[-1] / (teams[-1] * n_cells)
        axes[1].loglog(ms, k * ms * n_cells, "-", color=line.get_color(), lw=0.8)
    axes[0].set(xlabel="robots M", ylabel="kB per iteration (full mesh)", title="M·(M−1)·S (lines) vs measured")
    axes[1].set(xlabel="robots M", ylabel="fusion ms per robot", title="fusion: O(M·N_e) (lines)")
    for topology, marker in (("peer", "o"), ("router", "s")):
        pts = [(m, swarm[(m, topology)]) for m in teams if (m, topology) in swarm]
        if pts:
            axes[2].plot([m for m, _ in pts], [d["wall_it"] for _, d in pts], marker + "-", label=f"{topology}: wall")
            axes[2].plot([m for m, _ in pts], [d["cpu_it"] for _, d in pts], marker + "--", label=f"{topology}: CPU")
    axes[2].set(xlabel="robots M", ylabel="s per iteration", title="swarm, N_e = 1000, 2 cores")
    for ax in axes:
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--teams", default="2,3,4,6,8,12,16")
    ap.add_argument("--cells", default="1000,4000,16000")
    ap.add_argument("--swarm-teams", default="2,3,4,6,8,12,16")
    ap.add_argument("--swarm-sim-s", type=float, default=60.0)
    ap.add_argument("--swarm-map", default="wind_tunnel")
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--out", default=None)
    ap.add_argument("--plot", default=None)
    args = ap.parse_args(argv)
    teams = [int(v) for v in args.teams.split(",")]
    cells = [int(v) for v in args.cells.split(",")]
    swarm_teams = [int(v) for v in args.swarm_teams.split(",") if v]
    cmd = shlex.join(["benchmarks/bench_scalability.py"] + (argv if argv is not None else sys.argv[1:]))
    lines = [
        "# Scalability: robots M and belief cells N_e",
        "",
        f"Command: `.venv/bin/python {cmd}` ({datetime.date.today()}, 2-core machine).",
        "",
        "## Per-iteration work of one robot (one process)",
        "",
        "Realistic log-beliefs (smooth, 30 nats of range) on the wind_tunnel map at 0.2 / 0.1 / 0.05 m "
        "cells. *Mesh kB* is what a full mesh carries per iteration, M·(M−1) copies of one belief of S "
        "bytes (paper §4.3: O(M²·N_e)). *Robot ms* is one robot's share of an iteration: decode M−1 "
        "beliefs, fuse M, allocate, encode its own.",
        "",
        f"| N_e (cells) | candidates | M | S (B, {Wire().belief_codec}) | raw f32 (B) | mesh kB per iteration | fusion (ms) "
        "| allocation (ms) | encode / decode (µs) | robot ms per iteration |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    rows, comp = component_rows(teams, cells, args.repeat)
    lines += rows
    swarm = {}
    if swarm_teams:
        lines += [
            "",
            "## The swarm, one process per robot",
            "",
            f"{args.swarm_map}, seed 0, Belief Sharing, N_e = 1000, {args.swarm_sim_s:.0f} s of simulated time in "
            "lockstep. CPU summed over every process, start-up subtracted (the same run stopped after one "
            "tick). *kB per iteration* is the result record's bytes_sent (encoded bytes × peers, beliefs and "
            "states) divided by iterations.",
            "",
            "| M | topology | iterations | loop wall (s) | wall s per iteration | CPU s per iteration "
            "| CPU (% of one core) | kB per iteration | start-up wall (s) |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        rows, swarm = swarm_rows(swarm_teams, args.swarm_sim_s, args.swarm_map)
        lines += rows
    if args.plot:
        plot(comp, swarm, teams, cells, args.plot)
        lines += ["", f"![scalability]({os.path.relpath(args.plot, Path(args.out).parent) if args.out else args.plot})"]
    return emit(lines, args.out)


if __name__ == "__main__":
    sys.exit(main())
