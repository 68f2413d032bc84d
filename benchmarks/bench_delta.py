"""Delta beliefs (issue 29 item 4): belief bytes of Belief Sharing (uncalibrated, 3 robots) with
``robot.belief_delta`` on against today's whole logkl-zstd beliefs, at the same KL bound, on paired
trials of the held-back test seeds, loss-free and at 30 % loss of every link, in the batch runtime
(whose record is the swarm's, tests/integration/test_delta_swarm.py).

    .venv/bin/python benchmarks/bench_delta.py --seeds 100-109 --out docs/delta

Writes OUT/delta.csv (one row per mission; rows already there are kept, so a run resumes) and
OUT/summary.md, which ``summary`` makes from the CSV alone (tests/tools/test_delta_results.py
checks that the committed one regenerates). A progress bar goes to stderr.
"""

from __future__ import annotations

import argparse
import csv
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tools.batch import run_mission  # noqa: E402
from tools.bench import parse_seeds  # noqa: E402
from tools.mission import MissionConfig, apply_overrides  # noqa: E402
from tools.report import wilson_interval as wilson  # noqa: E402

MAPS = ("office", "warehouse", "wind_tunnel")
LOSSES = (0.0, 0.3)
COMMAND = ".venv/bin/python benchmarks/bench_delta.py --seeds 100-109 --out docs/delta"
FIELDS = (
    "map",
    "seed",
    "link_loss",
    "delta",
    "success",
    "t_sim_s",
    "iterations",
    "belief_bytes",
    "bytes_total",
    "recovery_requests",
    "recovery_bytes",
    "beliefs_shared",
    "deltas_sent",
    "delta_misses",
    "delta_kl_median",
    "delta_kl_max",
    "messages_malformed",
    "wall_s",
)


def fly(map_name: str, seed: int, loss: float, delta: bool, cache_dir: str | None) -> dict:
    """One mission's row: its record's outcome and traffic, and the account of its deltas."""
    config = MissionConfig(map=map_name, seed=seed, link_loss=loss)
    if delta:
        config = apply_overrides(config, {"robot.belief_delta": True})
    t0 = time.perf_counter()
    record, mission = run_mission(config, cache_dir=cache_dir)
    methods = [r.method for r in mission.robots]
    kls = [kl for m in methods for _, _, kl in getattr(m, "delta_log", [])]
    return {
        "map": map_name,
        "seed": seed,
        "link_loss": loss,
        "delta": delta,
        "success": record["success"],
        "t_sim_s": record["t_sim_s"],
        "iterations": record["iterations"],
        "belief_bytes": record["bytes_sent"]["belief"],
        "bytes_total": record["bytes_sent"]["total"],
        "recovery_requests": record["recovery"]["requests"],
        "recovery_bytes": record["recovery"]["bytes"],
        "beliefs_shared": sum(getattr(m, "shares_sent", 0) for m in methods),
        "deltas_sent": len(kls),
        "delta_misses": sum(getattr(m, "delta_misses", 0) for m in methods),
        "delta_kl_median": f"{statistics.median(kls):.3e}" if kls else "",
        "delta_kl_max": f"{max(kls):.3e}" if kls else "",
        "messages_malformed": record["messages_malformed"],
        "wall_s": round(time.perf_counter() - t0, 2),
    }


def read_rows(path: Path) -> list[dict]:
    """The CSV's rows, as written (strings)."""
    if not path.exists():
        return []
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _key(row: dict) -> tuple[str, int, float, bool]:
    return row["map"], int(row["seed"]), float(row["link_loss"]), str(row["delta"]) == "True"


def _progress(done: int, total: int, t0: float, what: str) -> None:
    width = 30
    filled = width * done // max(total, 1)
    eta = (time.perf_counter() - t0) / max(done, 1) * (total - done)
    print(
        f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} eta {eta:4.0f} s {what:<28}",
        end="",
        file=sys.stderr,
    )


def _point(rows: list[dict], loss: float, delta: bool) -> list[dict]:
    return [r for r in rows if float(r["link_loss"]) == loss and (r["delta"] == "True") == delta]


def _bytes(row: dict, what: str) -> float:
    """A row's bytes: one field, or ``a+b`` the sum of two."""
    return sum(float(row[f]) for f in what.split("+"))


def _paired_ratio(rows: list[dict], loss: float, field: str) -> tuple[float, float]:
    """(Σ delta / Σ whole, median of the per-mission ratios) of ``field`` on the paired trials."""
    whole = {(r["map"], r["seed"]): _bytes(r, field) for r in _point(rows, loss, False)}
    delta = {(r["map"], r["seed"]): _bytes(r, field) for r in _point(rows, loss, True)}
    pairs = [(delta[k], whole[k]) for k in sorted(whole) if k in delta and whole[k] > 0]
    if not pairs:
        return float("nan"), float("nan")
    return sum(d for d, _ in pairs) / sum(w for _, w in pairs), statistics.median(d / w for d, w in pairs)


def _row(label: str, sel: list[dict]) -> str:
    k, n = sum(r["success"] == "True" for r in sel), len(sel)
    lo, hi = wilson(k, n)
    med = lambda f: statistics.median(float(r[f]) for r in sel)  # noqa: E731
    shared = sum(int(r["beliefs_shared"]) for r in sel)
    deltas = sum(int(r["deltas_sent"]) for r in sel)
    return (
        f"| {label} | {n} | {k}/{n} ({100 * k / n:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]) | {med('t_sim_s'):.1f} "
        f"| {med('belief_bytes'):.0f} | {sum(int(r['belief_bytes']) for r in sel) / n:.0f} | {med('bytes_total'):.0f} "
        f"| {sum(int(r['recovery_bytes']) for r in sel) / n:.0f} | {deltas}/{shared} "
        f"| {sum(int(r['delta_misses']) for r in sel)} |"
    )


def summary(rows: list[dict]) -> str:
    """The markdown summary of the CSV's rows (nothing else goes in: it regenerates)."""
    maps = sorted({r["map"] for r in rows})
    seeds = sorted({int(r["seed"]) for r in rows})
    kls = [float(r["delta_kl_max"]) for r in rows if r["delta_kl_max"]]
    meds = [float(r["delta_kl_median"]) for r in rows if r["delta_kl_median"]]
    lines = [
        "# Delta beliefs: bytes against whole logkl-zstd beliefs at the same KL bound",
        "",
        f"Command: `{COMMAND}` ({len(rows)} missions, {sum(float(r['wall_s']) for r in rows) / 60:.1f} min of "
        "mission wall time, one process on a 2-core machine shared with other work).",
        "",
        f"Belief Sharing, uncalibrated sensors, 3 robots, the batch runtime, maps {', '.join(maps)}, held-back test "
        f"seeds {seeds[0]}–{seeds[-1]}; each trial flown with whole beliefs (today's `logkl-zstd`) and with "
        "`--set robot.belief_delta=true` (docs/protocol.md §4.1), loss-free and at 30 % loss of every directed link "
        "(`link_loss`, recovery on). Belief bytes are every belief's payload once per receiver (the record's "
        "`bytes_sent.belief`); total bytes add states (and nothing else: recovery is counted apart). Deltas/beliefs: "
        "the shares sent as deltas of all shares; misses: deltas a receiver could not rebuild (it lacked the "
        "reference) and recovered whole.",
        "",
        "| setting | missions | success (95 % CI) | median time (s) | belief bytes per mission, median | mean "
        "| total bytes, median | recovery bytes, mean | deltas / beliefs | misses |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for loss in LOSSES:
        for delta in (False, True):
            sel = _point(rows, loss, delta)
            if sel:
                name = "delta" if delta else "whole (logkl-zstd)"
                lines.append(_row(f"loss {loss:.0%}, {name}", sel))
    lines += ["", "Paired (same map and seed), delta against whole:", ""]
    lines += [
        "| link loss | belief bytes Σ delta / Σ whole | median per-mission ratio "
        "| belief + recovery bytes Σ ratio | total + recovery bytes Σ ratio |"
    ]
    lines += ["|---|---|---|---|---|"]
    for loss in LOSSES:
        b_sum, b_med = _paired_ratio(rows, loss, "belief_bytes")
        r_sum, _ = _paired_ratio(rows, loss, "belief_bytes+recovery_bytes")
        t_sum, _ = _paired_ratio(rows, loss, "bytes_total+recovery_bytes")
        lines.append(f"| {loss:.0%} | {b_sum:.3f} | {b_med:.3f} | {r_sum:.3f} | {t_sum:.3f} |")
    lines += [
        "",
        f"KL(original ‖ rebuilt) of the deltas sent, as every receiver rebuilds them: the largest "
        f"{max(kls):.2e} nats, the median of the missions' medians {statistics.median(meds):.2e} "
        "(the bound is KL_TARGET = 8e-7, the one logkl-zstd keeps)."
        if kls
        else "No delta was sent.",
    ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="100-109", help="trial seeds, e.g. 100-129 (the held-back test seeds)")
    ap.add_argument("--maps", default=",".join(MAPS), help="comma-separated map names")
    ap.add_argument("--out", default="docs/delta", help="folder of delta.csv and summary.md")
    ap.add_argument("--cache-dir", default=None, help="wind and plume cache (default: the tools' own)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "delta.csv"
    rows = read_rows(csv_path)
    have = {_key(r) for r in rows}
    todo = [
        (m, s, loss, d)
        for m in args.maps.split(",")
        for s in parse_seeds(args.seeds)
        for loss in LOSSES
        for d in (False, True)
        if (m, s, loss, d) not in have
    ]
    new = not csv_path.exists()
    t0 = time.perf_counter()
    with csv_path.open("a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=FIELDS)
        if new:
            writer.writeheader()
        for i, (m, s, loss, d) in enumerate(todo):
            _progress(i, len(todo), t0, f"{m} seed {s} loss {loss} delta {d}")
            writer.writerow(fly(m, s, loss, d, args.cache_dir))
            fh.flush()
    _progress(len(todo), len(todo), t0, "done")
    print(file=sys.stderr)
    text = summary(read_rows(csv_path))
    (out / "summary.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
