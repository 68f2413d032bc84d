"""gsl-report: box plots, summary table and paired method statistics from a gsl-bench CSV alone."""

from __future__ import annotations

import argparse
import csv
import math
import sys
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats

from swarm.errors import GslError

SUCCESS_RADIUS_M = 0.5
METHOD_ORDER = ("belief-sharing", "measurement-aggregation")
METHOD_LABEL = {"belief-sharing": "Belief Sharing", "measurement-aggregation": "Measurement Aggregation"}
SENSOR_ORDER = ("uncalibrated", "calibrated")
# world.plume_models' names, DEFAULT_PLUME_MODEL first (not imported: 1.2 s of imports for a CSV
# tool); rows written before the plume axis are exact
PLUME_ORDER = ("exact", "ddpm")
Z_95 = float(stats.norm.ppf(0.975))


@dataclass(frozen=True)
class Run:
    """One ok row of the CSV, typed."""

    map: str
    seed: int
    method: str
    sensors: str
    robots: int
    error_m: float
    success: bool
    team_path_m: float
    iterations: int
    t_sim_s: float
    plume: str = PLUME_ORDER[0]


class ReportError(GslError, ValueError):
    """The CSV cannot be reported on; carries the file (or files) and what is wrong."""

    def __init__(self, path: str | Path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


def wilson_interval(successes: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion; (nan, nan) for n = 0."""
    if n == 0:
        return math.nan, math.nan
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def read_runs(paths: Path | list[Path], tag: str | None) -> tuple[list[Run], int]:
    """The ok rows of one CSV or several read in turn (the last row of each identity wins, so a
    retried run replaces its failure) and the number of failed runs left after that."""
    paths = [paths] if isinstance(paths, Path) else list(paths)
    path = paths[0] if len(paths) == 1 else Path(" + ".join(str(p) for p in paths))  # for messages
    rows = []
    for p in paths:
        with p.open(newline="") as fh:
            rows += list(csv.DictReader(fh))
    tags = sorted({row.get("tag", "") or "" for row in rows})
    if tag is None:
        if len(tags) > 1:
            raise ReportError(
                path, f"rows carry several tags ({', '.join(repr(t) for t in tags)}); pick one with --tag"
            )
    else:
        rows = [row for row in rows if (row.get("tag", "") or "") == tag]
    latest: dict[tuple, dict] = {}
    for row in rows:
        row["plume"] = row.get("plume") or PLUME_ORDER[0]
        key = (row["map"], row["seed"], row["method"], row["sensors"], row["robots"], row.get("tag", ""), row["plume"])
        latest[key] = row
    runs, failed = [], 0
    for key, row in latest.items():
        if (row.get("status") or "ok") != "ok":
            failed += 1
            continue
        try:
            runs.append(
                Run(
                    map=row["map"],
                    seed=int(row["seed"]),
                    method=row["method"],
                    sensors=row["sensors"],
                    robots=int(row["robots"]),
                    error_m=float(row["error_m"]),
                    success=row["success"].strip().lower() in ("true", "1"),
                    team_path_m=float(row["team_path_m"]),
                    iterations=int(float(row["iterations"])),
                    t_sim_s=float(row["t_sim_s"]),
                    plume=row["plume"],
                )
            )
        except (KeyError, ValueError) as exc:
            raise ReportError(path, f"bad row {key}: {exc}") from None
    return runs, failed


def _ordered(values, preferred) -> list:
    present = set(values)
    return [v for v in preferred if v in present] + sorted(present - set(preferred))


def _fmt(value: float, digits: int = 2) -> str:
    return "–" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _pvalue(value: float) -> str:
    if value is None or not math.isfinite(value):
        return "–"
    return f"{value:.3g}" if value >= 1e-3 else f"{value:.1e}"


def group_summary(runs: list[Run]) -> dict:
    """n, error median/IQR, success with its Wilson interval, and medians of path, iterations, time."""
    n = len(runs)
    errors = np.array([r.error_m for r in runs])
    k = sum(r.success for r in runs)
    lo, hi = wilson_interval(k, n)
    q1, q3 = np.percentile(errors, [25, 75]) if n else (math.nan, math.nan)
    med = lambda xs: float(np.median(xs)) if len(xs) else math.nan  # noqa: E731
    return {
        "n": n,
        "error_median_m": med(errors),
        "error_q1_m": float(q1),
        "error_q3_m": float(q3),
        "successes": k,
        "success_rate": k / n if n else math.nan,
        "wilson_lo": lo,
        "wilson_hi": hi,
        "path_median_m": med([r.team_path_m for r in runs]),
        "iterations_median": med([r.iterations for r in runs]),
        "t_sim_median_s": med([r.t_sim_s for r in runs]),
    }


def paired_statistics(runs: list[Run], a: str = METHOD_ORDER[0], b: str = METHOD_ORDER[1], by: str = "method") -> dict:
    """a minus b over trials that both completed: ``by`` is the field they differ in (``method``,
    or ``plume``), every other field of the configuration (map, seed, sensors, robots, and the
    method or plume) is the same within a pair.

    Error: the median paired difference, a Wilcoxon signed-rank p-value and a sign-test p-value.
    Success: the discordant pairs (a only, b only) with McNemar's exact test, a binomial test on them.
    """
    if by not in ("method", "plume"):
        raise ValueError(f"paired by {by!r}: only 'method' or 'plume'")
    other = "plume" if by == "method" else "method"
    by_trial: dict[tuple, dict[str, Run]] = defaultdict(dict)
    for r in runs:
        by_trial[(r.map, r.seed, r.sensors, r.robots, getattr(r, other))][getattr(r, by)] = r
    pairs = [(t[a], t[b]) for t in by_trial.values() if a in t and b in t]
    diffs = np.array([x.error_m - y.error_m for x, y in pairs])
    a_only = sum(x.success and not y.success for x, y in pairs)
    b_only = sum(y.success and not x.success for x, y in pairs)
    out = {
        "pairs": len(pairs),
        "error_diff_median_m": float(np.median(diffs)) if len(pairs) else math.nan,
        "wilcoxon_p": math.nan,
        "sign_p": math.nan,
        "a_lower": int(np.sum(diffs < 0)),
        "b_lower": int(np.sum(diffs > 0)),
        "success_a": sum(x.success for x, _ in pairs),
        "success_b": sum(y.success for _, y in pairs),
        "a_only": a_only,
        "b_only": b_only,
        "both": sum(x.success and y.success for x, y in pairs),
        "neither": sum(not x.success and not y.success for x, y in pairs),
        "mcnemar_p": math.nan,
    }
    nonzero = diffs[diffs != 0]
    if len(pairs) and not len(nonzero):
        out["wilcoxon_p"] = out["sign_p"] = 1.0
    elif len(nonzero):
        out["wilcoxon_p"] = float(stats.wilcoxon(nonzero).pvalue)
        out["sign_p"] = float(stats.binomtest(int(np.sum(nonzero < 0)), len(nonzero), 0.5).pvalue)
    if a_only + b_only:
        out["mcnemar_p"] = float(stats.binomtest(a_only, a_only + b_only, 0.5).pvalue)
    elif pairs:
        out["mcnemar_p"] = 1.0
    return out


# (maps, sensors, methods, team sizes, plume models) of some runs, each in report order
_Groups = tuple[list[str], list[str], list[str], list[int], list[str]]


def _groups(runs: list[Run]) -> _Groups:
    maps = _ordered([r.map for r in runs], ())
    sensors = _ordered([r.sensors for r in runs], SENSOR_ORDER)
    methods = _ordered([r.method for r in runs], METHOD_ORDER)
    robots = sorted({r.robots for r in runs})
    plumes = _ordered([r.plume for r in runs], PLUME_ORDER)
    return maps, sensors, methods, robots, plumes


def _scopes(team: list[Run], maps: list[str]):
    """(row label, runs) for each map, then for all maps together."""
    for map_name in maps:
        yield map_name, [r for r in team if r.map == map_name]
    yield "**all maps**", team


def _tests_note(what: str) -> str:
    return (
        "Wilcoxon signed-rank and sign-test p-values on Δ error (zero differences dropped); success counts are "
        f"McNemar-style: discordant pairs where only one {what} succeeded, with the exact (binomial) McNemar "
        "p-value."
    )


def _paired_row(label: str, cells: list[str], p: dict) -> str:
    return (
        f"| {label} | "
        + "".join(f"{c} | " for c in cells)
        + f"{p['pairs']} | {_fmt(p['error_diff_median_m'], 3)} | {p['a_lower']} / {p['b_lower']} | "
        f"{_pvalue(p['wilcoxon_p'])} | {_pvalue(p['sign_p'])} | {p['success_a']} / {p['success_b']} | "
        f"{p['a_only']} | {p['b_only']} | {p['both']} | {p['neither']} | {_pvalue(p['mcnemar_p'])} |"
    )


def _summary_header(runs: list[Run], failed: int, sources: list[Path], tag: str | None, plumes: list[str]) -> list[str]:
    several = len(plumes) > 1
    return [
        f"# Results: {' + '.join(p.name for p in sources)}" + (f" (tag {tag!r})" if tag else ""),
        "",
        f"Generated by `gsl-report {' '.join(str(p) for p in sources)}` from the "
        f"CSV{'s' if len(sources) > 1 else ''} alone; {len(runs)} completed runs"
        + (f", {failed} failed runs excluded" if failed else "")
        + f". Success: error ≤ {SUCCESS_RADIUS_M} m; "
        "intervals are 95 % Wilson score intervals." + (f" Plume models: {', '.join(plumes)}." if several else ""),
        "",
    ]


def _configuration_section(team: list[Run], n_robots: int, groups: _Groups) -> list[str]:
    """The per-configuration table of one team size (``groups`` as :func:`_groups` gives them)."""
    maps, sensors, methods, _, plumes = groups
    several = len(plumes) > 1
    lines = [
        f"## Per configuration, {n_robots} robots",
        "",
        "| map | sensors | method | " + ("plume | " if several else "") + "n | median error (m) | "
        "IQR error (m) | success | success rate [95 % CI] | median team path (m) | median iterations | "
        "median t_sim (s) |",
        "|---|---|---|" + ("---|" if several else "") + "---:|---:|---:|---:|---|---:|---:|---:|",
    ]
    for label, scope in _scopes(team, maps):
        for sensor in sensors:
            for method in methods:
                for plume in plumes:
                    group = [r for r in scope if r.sensors == sensor and r.method == method and r.plume == plume]
                    if not group:
                        continue
                    s = group_summary(group)
                    lines.append(
                        f"| {label} | {sensor} | {METHOD_LABEL.get(method, method)} | "
                        + (f"{plume} | " if several else "")
                        + f"{s['n']} | "
                        f"{_fmt(s['error_median_m'])} | {_fmt(s['error_q1_m'])}–{_fmt(s['error_q3_m'])} | "
                        f"{s['successes']}/{s['n']} | {_fmt(100 * s['success_rate'], 0)} % "
                        f"[{_fmt(100 * s['wilson_lo'], 0)}, {_fmt(100 * s['wilson_hi'], 0)}] | "
                        f"{_fmt(s['path_median_m'], 1)} | {_fmt(s['iterations_median'], 1)} | "
                        f"{_fmt(s['t_sim_median_s'], 1)} |"
                    )
    lines.append("")
    return lines


def _method_pair_sections(team: list[Run], n_robots: int, groups: _Groups) -> list[str]:
    """Belief Sharing − Measurement Aggregation per trial, one table per plume model (none unless
    both methods are present)."""
    maps, sensors, methods, _, plumes = groups
    several = len(plumes) > 1
    lines: list[str] = []
    if not all(m in methods for m in METHOD_ORDER):
        return lines
    a, b = (METHOD_LABEL[m] for m in METHOD_ORDER)
    for plume in plumes:
        rows = [
            _paired_row(label, [sensor], p)
            for label, scope in _scopes(team, maps)
            for sensor in sensors
            if (p := paired_statistics([r for r in scope if r.sensors == sensor and r.plume == plume]))["pairs"]
        ]
        if not rows:
            continue
        lines += [
            f"## Paired: {a} − {b}, {n_robots} robots" + (f", plume {plume}" if several else ""),
            "",
            f"Per trial (same map, seed and sensors). Δ error < 0 favours {a}. {_tests_note('method')}",
            "",
            "| map | sensors | pairs | median Δ error (m) | BS lower / MA lower | Wilcoxon p | sign p | "
            "success BS / MA | BS only | MA only | both | neither | McNemar p |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
            *rows,
            "",
        ]
    return lines


def _plume_pair_sections(team: list[Run], n_robots: int, groups: _Groups) -> list[str]:
    """The first plume model − each other one per trial (none with a single plume model)."""
    maps, sensors, methods, _, plumes = groups
    several = len(plumes) > 1
    lines: list[str] = []
    for other in plumes[1:] if several else ():
        base = plumes[0]
        rows = [
            _paired_row(label, [sensor, METHOD_LABEL.get(method, method)], p)
            for label, scope in _scopes(team, maps)
            for sensor in sensors
            for method in methods
            if (
                p := paired_statistics(
                    [r for r in scope if r.sensors == sensor and r.method == method], base, other, by="plume"
                )
            )["pairs"]
        ]
        if not rows:
            continue
        lines += [
            f"## Paired: plume {base} − {other}, {n_robots} robots",
            "",
            f"Per trial (same map, seed, sensors and method), the plume model the robots predict with "
            f"being the only difference. Δ error < 0 favours {base}. {_tests_note('model')}",
            "",
            f"| map | sensors | method | pairs | median Δ error (m) | {base} lower / {other} lower | "
            f"Wilcoxon p | sign p | success {base} / {other} | {base} only | {other} only | both | "
            f"neither | McNemar p |",
            "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
            *rows,
            "",
        ]
    return lines


def summary_markdown(runs: list[Run], failed: int, source: Path | list[Path], tag: str | None) -> str:
    groups = _groups(runs)  # several plume models: a plume column, and a plume-vs-plume comparison
    _, _, _, robots, plumes = groups
    sources = [source] if isinstance(source, Path) else list(source)
    lines = _summary_header(runs, failed, sources, tag, plumes)
    for n_robots in robots:
        team = [r for r in runs if r.robots == n_robots]
        lines += _configuration_section(team, n_robots, groups)
        lines += _method_pair_sections(team, n_robots, groups)
        lines += _plume_pair_sections(team, n_robots, groups)
    return "\n".join(lines)


def boxplot(runs: list[Run], metric: str, ylabel: str, path: Path, success_line: bool) -> None:
    """One panel per map (×team size); within it, a group of boxes (one per method, and per plume
    model when there are several) per sensor setting, in the manner of the paper's Fig. 5."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    maps, sensors, methods, robots, plumes = _groups(runs)
    present = {(r.method, r.plume) for r in runs}
    series = [(m, p) for m in methods for p in plumes if (m, p) in present]
    name = lambda m, p: METHOD_LABEL.get(m, m) + (f" ({p})" if len(plumes) > 1 else "")  # noqa: E731
    panels = [(m, n) for n in robots for m in maps]
    colours = dict(zip(series, plt.rcParams["axes.prop_cycle"].by_key()["color"] * 4))
    fig, axes = plt.subplots(
        1, len(panels), figsize=(max(3.6 * len(panels) + 0.8, 7.5), 3.8), squeeze=False, sharey=True
    )
    width = 0.8 / max(len(series), 1)
    for ax, (map_name, n_robots) in zip(axes[0], panels):
        for j, (method, plume) in enumerate(series):
            data, positions = [], []
            for i, sensor in enumerate(sensors):
                values = [
                    getattr(r, metric)
                    for r in runs
                    if (r.map, r.robots, r.sensors, r.method, r.plume) == (map_name, n_robots, sensor, method, plume)
                ]
                if values:
                    data.append(values)
                    positions.append(i + (j - (len(series) - 1) / 2) * width)
            if data:
                parts = ax.boxplot(
                    data,
                    positions=positions,
                    widths=width * 0.85,
                    patch_artist=True,
                    showfliers=True,
                    manage_ticks=False,
                )
                for box in parts["boxes"]:
                    box.set(facecolor=colours[(method, plume)], alpha=0.6)
                for median in parts["medians"]:
                    median.set(color="black")
        if success_line:
            ax.axhline(SUCCESS_RADIUS_M, color="tab:red", linestyle="--", linewidth=1)
        ax.set_xticks(range(len(sensors)), sensors)
        ax.set_title(map_name if len(robots) == 1 else f"{map_name}, {n_robots} robots")
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel(ylabel)
    handles = [plt.Rectangle((0, 0), 1, 1, facecolor=colours[k], alpha=0.6) for k in series]
    labels = [name(*k) for k in series]
    if success_line:
        handles.append(plt.Line2D([], [], color="tab:red", linestyle="--"))
        labels.append(f"success radius {SUCCESS_RADIUS_M} m")
    fig.legend(handles, labels, loc="upper center", ncol=min(len(labels), 3), frameon=False, fontsize="small")
    fig.tight_layout(rect=(0, 0, 1, 0.9 if len(labels) <= 3 else 0.84))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="gsl-report", description=__doc__)
    parser.add_argument(
        "csv", nargs="+", help="results CSV(s) written by gsl-bench, read in turn (e.g. one per plume model)"
    )
    parser.add_argument("--out", default="docs/results", help="output folder (default docs/results)")
    parser.add_argument("--tag", default=None, help="report only rows with this tag ('' for untagged rows)")
    args = parser.parse_args(argv)
    sources = [Path(c) for c in args.csv]
    try:
        for source in sources:
            if not source.exists():
                raise ReportError(source, "no such file")
        runs, failed = read_runs(sources, args.tag)
        if not runs:
            raise ReportError(
                " + ".join(args.csv), "no completed runs" + (f" with tag {args.tag!r}" if args.tag is not None else "")
            )
    except GslError as exc:
        print(f"gsl-report: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "error_boxplot.png", out / "path_boxplot.png", out / "summary.md"]
    boxplot(runs, "error_m", "localization error (m)", written[0], success_line=True)
    boxplot(runs, "team_path_m", "team trajectory length (m)", written[1], success_line=False)
    written[2].write_text(summary_markdown(runs, failed, sources if len(sources) > 1 else sources[0], args.tag))
    for path in written:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
