"""gsl-report: box plots, summary table and paired method statistics from a gsl-bench CSV alone."""

from __future__ import annotations

import argparse
import csv
import math
import sys
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy import stats

from swarm.errors import ConfigError, GslError
from tools.cli import ArgumentParser
from tools.mission.record import COLUMNS, SUCCESS_RADIUS_M
from tools.runs import (  # noqa: F401 (re-exported: the report's names)
    METHOD_LABEL,
    METHOD_ORDER,
    METHOD_SHORT,
    PLUME_ORDER,
    SENSOR_ORDER,
    Z_95,
    Run,
    _Groups,
    _ordered,
    run_from_row,
    styled_boxes,
    wilson_interval,
)
from tools.runs import groups as _groups

# a clone's committed docs/results stay as they are unless a command names them
DEFAULT_OUT = "out/report"


class ReportError(GslError, ValueError):
    """The CSV cannot be reported on; carries the file (or files) and what is wrong."""

    def __init__(self, path: str | Path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


def read_runs(paths: Path | list[Path], tag: str | None, tags: tuple[str, ...] | None = None) -> tuple[list[Run], int]:
    """The ok rows of one CSV or several read in turn (the last row of each identity wins, so a
    retried run replaces its failure) and the number of failed runs left after that. ``tag`` keeps
    the rows of one tag (None: all, which must then share one); ``tags`` the rows of those tags
    (the settings a report compares; it overrides ``tag``)."""
    paths = [paths] if isinstance(paths, Path) else list(paths)
    path = paths[0] if len(paths) == 1 else Path(" + ".join(str(p) for p in paths))  # for messages
    rows = []
    for p in paths:
        with p.open(newline="") as fh:
            reader = csv.DictReader(fh)
            rows += list(reader)
        check_header(p, reader.fieldnames or [])
    present = sorted({row.get("tag", "") or "" for row in rows})
    if tags is not None:
        rows = [row for row in rows if (row.get("tag", "") or "") in tags]
    elif tag is None:
        if len(present) > 1:
            raise ReportError(
                path,
                f"rows carry several tags ({', '.join(repr(t) for t in present)}); pick one with --tag "
                "or compare two with --compare-tags",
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
            runs.append(run_from_row(row))
        except (KeyError, ValueError) as exc:
            raise ReportError(path, f"bad row {key}: {exc}") from None
    return runs, failed


def check_header(path: Path, header: Sequence[str]) -> None:
    """Refuse a CSV with a column this gsl-report does not know: a file of a newer gsl-bench, whose
    record this version cannot read. Columns are appended only, so every older file's are known."""
    unknown = [name for name in header if name not in COLUMNS]
    if unknown:
        raise ReportError(
            path,
            f"unknown column{'s' if len(unknown) > 1 else ''} {', '.join(unknown)} (not a column of this "
            "gsl-bench's result record, tools.mission.record.CSV_COLUMNS: a file of a newer version?)",
        )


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
    covers = [r.credible_contains_source for r in runs if r.credible_contains_source is not None]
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
        # n of the coverage: the runs that have a credible region at all
        "credible_n": len(covers),
        "credible_k": sum(covers),
        "credible_area_median_m2": med([r.credible_area_m2 for r in runs if r.credible_area_m2 is not None]),
        # declared within the success radius: a team that ran out of time has localized nothing
        "localized": sum(bool(r.declared) and r.success for r in runs),
    }


# the fields of a run's configuration; a pair of paired_statistics shares all but its ``by``
_PAIR_FIELDS = ("map", "seed", "sensors", "robots", "method", "plume", "tag")


def paired_statistics(runs: list[Run], a: str = METHOD_ORDER[0], b: str = METHOD_ORDER[1], by: str = "method") -> dict:
    """a minus b over trials that both completed: ``by`` is the field they differ in (``method``,
    ``plume``, or ``tag``: the setting), every other field of the configuration (map, seed,
    sensors, robots, and the two of method, plume and tag that are not ``by``) is the same within a pair.

    Error: the median paired difference, a Wilcoxon signed-rank p-value and a sign-test p-value.
    Success: the discordant pairs (a only, b only) with McNemar's exact test, a binomial test on them.
    """
    if by not in ("method", "plume", "tag"):
        raise ValueError(f"paired by {by!r}: only 'method', 'plume' or 'tag'")
    by_trial: dict[tuple, dict[str, Run]] = defaultdict(dict)
    for r in runs:
        by_trial[tuple(getattr(r, name) for name in _PAIR_FIELDS if name != by)][getattr(r, by)] = r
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


def setting_label(tag: str) -> str:
    """A compared setting's name in the tables: its tag, the untagged rows being ``default``."""
    return tag or "default"


def _summary_header(
    runs: list[Run],
    failed: int,
    sources: list[Path],
    tag: str | None,
    plumes: list[str],
    settings: tuple[str, ...] | None = None,
    seeds: str | None = None,
) -> list[str]:
    several = len(plumes) > 1
    if settings:
        which = f" (settings {' vs '.join(repr(setting_label(t)) for t in settings)})"
    else:
        which = f" (tag {tag!r})" if tag else ""
    return [
        f"# Results: {' + '.join(p.name for p in sources)}" + which,
        "",
        f"Generated by `gsl-report {' '.join(str(p) for p in sources)}"
        + (f" --seeds {seeds}" if seeds else "")
        + "` from the "
        f"CSV{'s' if len(sources) > 1 else ''} alone; {len(runs)} completed runs"
        + (f", {failed} failed runs excluded" if failed else "")
        + f". Success: error ≤ {SUCCESS_RADIUS_M} m; "
        "intervals are 95 % Wilson score intervals." + (f" Plume models: {', '.join(plumes)}." if several else ""),
        "",
    ]


def has_credible(runs: list[Run]) -> bool:
    """Whether any run carries a credible-region value (CSVs of an older gsl-bench have none)."""
    return any(r.credible_area_m2 is not None or r.credible_contains_source is not None for r in runs)


def _configuration_row(label: str, cells: list[str], s: dict, credible: bool) -> str:
    """One row of the per-configuration table: ``cells`` are the identifying columns after the map."""
    row = (
        f"| {label} | " + "".join(f"{c} | " for c in cells) + f"{s['n']} | "
        f"{_fmt(s['error_median_m'])} | {_fmt(s['error_q1_m'])}–{_fmt(s['error_q3_m'])} | "
        f"{s['successes']}/{s['n']} | {_fmt(100 * s['success_rate'], 0)} % "
        f"[{_fmt(100 * s['wilson_lo'], 0)}, {_fmt(100 * s['wilson_hi'], 0)}] | "
        f"{_fmt(s['path_median_m'], 1)} | {_fmt(s['iterations_median'], 1)} | "
        f"{_fmt(s['t_sim_median_s'], 1)} |"
    )
    if credible:
        k, n = s["credible_k"], s["credible_n"]
        cover = f"{k}/{n} ({_fmt(100 * k / n, 0)} %)" if n else "–"
        row += f" {cover} | {_fmt(s['credible_area_median_m2'])} | {s['localized']}/{s['n']} |"
    return row


def _configuration_section(
    team: list[Run],
    n_robots: int,
    groups: _Groups,
    settings: tuple[str, ...] | None = None,
    credible: bool = False,
) -> list[str]:
    """The per-configuration table of one team size (``groups`` as :func:`_groups` gives them); a
    setting column when ``settings`` (tags) are compared, the credible-region columns with ``credible``."""
    maps, sensors, methods, _, plumes = groups
    several = len(plumes) > 1
    extra = (["setting"] if settings else []) + (["plume"] if several else [])
    lines = [
        f"## Per configuration, {n_robots} robots",
        "",
        "| map | sensors | method | " + "".join(f"{c} | " for c in extra) + "n | median error (m) | "
        "IQR error (m) | success | success rate [95 % CI] | median team path (m) | median iterations | "
        "median t_sim (s) |"
        + (f" credible cover | median credible area (m²) | declared within {SUCCESS_RADIUS_M} m |" if credible else ""),
        "|---|---|---|"
        + "---|" * len(extra)
        + "---:|---:|---:|---:|---|---:|---:|---:|"
        + ("---:|---:|---:|" if credible else ""),
    ]
    for label, scope in _scopes(team, maps):
        for sensor in sensors:
            for method in methods:
                for setting in settings or (None,):
                    for plume in plumes:
                        group = [
                            r
                            for r in scope
                            if (r.sensors, r.method, r.plume) == (sensor, method, plume)
                            and (setting is None or r.tag == setting)
                        ]
                        if not group:
                            continue
                        shown = [setting_label(setting)] if setting is not None else []
                        cells = [sensor, METHOD_LABEL.get(method, method), *shown, *([plume] if several else [])]
                        lines.append(_configuration_row(label, cells, group_summary(group), credible))
    lines.append("")
    return lines


def _method_pair_sections(team: list[Run], n_robots: int, groups: _Groups, suffix: str = "") -> list[str]:
    """Belief Sharing − each other method present, per trial, one table per plume model (none
    unless Belief Sharing and another method are present); ``suffix`` ends the titles (the setting,
    when settings are compared)."""
    maps, sensors, methods, _, plumes = groups
    several = len(plumes) > 1
    lines: list[str] = []
    first = METHOD_ORDER[0]
    if first not in methods:
        return lines
    for other in [m for m in methods if m != first]:
        a, b = METHOD_LABEL.get(first, first), METHOD_LABEL.get(other, other)
        sa, sb = METHOD_SHORT.get(first, first), METHOD_SHORT.get(other, other)
        for plume in plumes:
            rows = [
                _paired_row(label, [sensor], p)
                for label, scope in _scopes(team, maps)
                for sensor in sensors
                if (
                    p := paired_statistics([r for r in scope if r.sensors == sensor and r.plume == plume], first, other)
                )["pairs"]
            ]
            if not rows:
                continue
            lines += [
                f"## Paired: {a} − {b}, {n_robots} robots" + (f", plume {plume}" if several else "") + suffix,
                "",
                f"Per trial (same map, seed and sensors). Δ error < 0 favours {a}. {_tests_note('method')}",
                "",
                f"| map | sensors | pairs | median Δ error (m) | {sa} lower / {sb} lower | Wilcoxon p | sign p | "
                f"success {sa} / {sb} | {sa} only | {sb} only | both | neither | McNemar p |",
                "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
                *rows,
                "",
            ]
    return lines


def _plume_pair_sections(team: list[Run], n_robots: int, groups: _Groups, suffix: str = "") -> list[str]:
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
            f"## Paired: plume {base} − {other}, {n_robots} robots{suffix}",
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


def _setting_pair_sections(team: list[Run], n_robots: int, groups: _Groups, settings: tuple[str, ...]) -> list[str]:
    """The first compared setting (tag) − the second per trial: same map, seed, method, sensors,
    team size (and plume model), one table per plume model."""
    maps, sensors, methods, _, plumes = groups
    several = len(plumes) > 1
    a, b = settings
    na, nb = setting_label(a), setting_label(b)
    lines: list[str] = []
    for plume in plumes:
        rows = [
            _paired_row(label, [sensor, METHOD_LABEL.get(method, method)], p)
            for label, scope in _scopes(team, maps)
            for sensor in sensors
            for method in methods
            if (
                p := paired_statistics(
                    [r for r in scope if (r.sensors, r.method, r.plume) == (sensor, method, plume)], a, b, by="tag"
                )
            )["pairs"]
        ]
        if not rows:
            continue
        lines += [
            f"## Settings compared, paired by trial: {na} − {nb}, {n_robots} robots"
            + (f", plume {plume}" if several else ""),
            "",
            f"Per trial (same map, seed, method, sensors and team size), the setting being the only "
            f"difference. Δ error < 0 favours {na}. {_tests_note('setting')}",
            "",
            f"| map | sensors | method | pairs | median Δ error (m) | {na} lower / {nb} lower | "
            f"Wilcoxon p | sign p | success {na} / {nb} | {na} only | {nb} only | both | neither | McNemar p |",
            "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
            *rows,
            "",
        ]
    return lines


def summary_markdown(
    runs: list[Run],
    failed: int,
    source: Path | list[Path],
    tag: str | None,
    settings: tuple[str, ...] | None = None,
    seeds: str | None = None,
) -> str:
    """The report's markdown; ``settings`` (two tags) compares them: a setting column, the paired
    method and plume tables per setting, and the settings paired trial by trial; ``seeds``: the
    --seeds filter, named in the header."""
    groups = _groups(runs)  # several plume models: a plume column, and a plume-vs-plume comparison
    _, _, _, robots, plumes = groups
    sources = [source] if isinstance(source, Path) else list(source)
    credible = has_credible(runs)
    lines = _summary_header(runs, failed, sources, tag, plumes, settings, seeds)
    from tools.methods_figure import methods_table

    lines += methods_table(runs)
    for n_robots in robots:
        team = [r for r in runs if r.robots == n_robots]
        lines += _configuration_section(team, n_robots, groups, settings, credible)
        for setting in settings or (None,):
            own = team if setting is None else [r for r in team if r.tag == setting]
            suffix = "" if setting is None else f", setting {setting_label(setting)}"
            lines += _method_pair_sections(own, n_robots, groups, suffix)
            lines += _plume_pair_sections(own, n_robots, groups, suffix)
        if settings:
            lines += _setting_pair_sections(team, n_robots, groups, settings)
    return "\n".join(lines)


# one box series of a plot: (method, plume model, setting); the setting is None unless tags are compared
_Series = tuple[str, str, str | None]


def _series_of(run: Run, settings: tuple[str, ...] | None) -> _Series:
    return run.method, run.plume, run.tag if settings else None


def _draw_panel(ax, runs: list[Run], metric: str, sensors: list[str], series: list[_Series], settings, colours) -> None:
    """One panel's boxes: per sensor setting, one box per series side by side."""
    width = 0.8 / max(len(series), 1)
    for j, key in enumerate(series):
        data, positions = [], []
        for i, sensor in enumerate(sensors):
            values = [getattr(r, metric) for r in runs if r.sensors == sensor and _series_of(r, settings) == key]
            if values:
                data.append(values)
                positions.append(i + (j - (len(series) - 1) / 2) * width)
        if data:
            styled_boxes(ax, data, positions, width, colours[key])


def boxplot(
    runs: list[Run], metric: str, ylabel: str, path: Path, success_line: bool, settings: tuple[str, ...] | None = None
) -> None:
    """One panel per map (×team size); within it, a group of boxes (one per method, and per plume
    model when there are several, and per setting when ``settings`` are compared) per sensor
    setting, in the manner of the paper's Fig. 5."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    maps, sensors, methods, robots, plumes = _groups(runs)
    present = {_series_of(r, settings) for r in runs}
    series = [(m, p, t) for m in methods for t in settings or (None,) for p in plumes if (m, p, t) in present]

    def name(key: _Series) -> str:
        method, plume, setting = key
        return (
            METHOD_LABEL.get(method, method)
            + (f" ({plume})" if len(plumes) > 1 else "")
            + (f" [{setting_label(setting)}]" if setting is not None else "")
        )

    panels = [(m, n) for n in robots for m in maps]
    colours = dict(zip(series, plt.rcParams["axes.prop_cycle"].by_key()["color"] * 4))
    fig, axes = plt.subplots(
        1, len(panels), figsize=(max(3.6 * len(panels) + 0.8, 7.5), 3.8), squeeze=False, sharey=True
    )
    for ax, (map_name, n_robots) in zip(axes[0], panels):
        panel = [r for r in runs if (r.map, r.robots) == (map_name, n_robots)]
        _draw_panel(ax, panel, metric, sensors, series, settings, colours)
        if success_line:
            ax.axhline(SUCCESS_RADIUS_M, color="tab:red", linestyle="--", linewidth=1)
        ax.set_xticks(range(len(sensors)), sensors)
        ax.set_title(map_name if len(robots) == 1 else f"{map_name}, {n_robots} robots")
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel(ylabel)
    handles = [plt.Rectangle((0, 0), 1, 1, facecolor=colours[k], alpha=0.6) for k in series]
    labels = [name(k) for k in series]
    if success_line:
        handles.append(plt.Line2D([], [], color="tab:red", linestyle="--"))
        labels.append(f"success radius {SUCCESS_RADIUS_M} m")
    fig.legend(handles, labels, loc="upper center", ncol=min(len(labels), 3), frameon=False, fontsize="small")
    rows = math.ceil(len(labels) / 3)
    fig.tight_layout(rect=(0, 0, 1, {1: 0.9, 2: 0.84}.get(rows, 0.78)))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def parse_compare_tags(text: str) -> tuple[str, str]:
    """``--compare-tags paper,`` → ``("paper", "")``: two different tags, '' the untagged rows."""
    tags = tuple(t.strip() for t in text.split(","))
    if len(tags) != 2 or tags[0] == tags[1]:
        raise ConfigError(
            "<command line>", "--compare-tags", f"expects two different tags TAG1,TAG2 ('' untagged), got {text!r}"
        )
    return tags[0], tags[1]


def parse_seed_filter(text: str) -> set[int]:
    """``--seeds 100-114,120`` → {100, …, 114, 120}; a ConfigError naming the flag otherwise."""
    seeds: set[int] = set()
    try:
        for part in text.split(","):
            lo, _, hi = part.strip().partition("-")
            a, b = int(lo), int(hi) if hi else int(lo)
            if b < a:
                raise ValueError(part)
            seeds.update(range(a, b + 1))
    except ValueError:
        raise ConfigError("<command line>", "--seeds", f"expects ranges like 100-114,120, got {text!r}") from None
    return seeds


def _load(args: argparse.Namespace, sources: list[Path]) -> tuple[list[Run], int, tuple[str, str] | None]:
    """The runs the command line asks for, the failed count and the compared settings; GslError when
    there is nothing to report."""
    settings = parse_compare_tags(args.compare_tags) if args.compare_tags is not None else None
    if settings and args.tag is not None:
        raise ConfigError("<command line>", "--compare-tags", "comes with --tag; give one or the other")
    for source in sources:
        if not source.exists():
            raise ReportError(source, "no such file")
    runs, failed = read_runs(sources, args.tag, settings)
    if args.seeds is not None:
        wanted = parse_seed_filter(args.seeds)
        runs = [r for r in runs if r.seed in wanted]
    if not runs:
        raise ReportError(
            " + ".join(args.csv), "no completed runs" + (f" with tag {args.tag!r}" if args.tag is not None else "")
        )
    for tag in settings or ():
        if not any(r.tag == tag for r in runs):
            raise ReportError(" + ".join(args.csv), f"no completed runs with tag {tag!r} to compare")
    return runs, failed, settings


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="gsl-report", description=__doc__)
    parser.add_argument(
        "csv", nargs="+", help="results CSV(s) written by gsl-bench, read in turn (e.g. one per plume model)"
    )
    parser.add_argument(
        "--out",
        default=DEFAULT_OUT,
        help="folder for summary.md and the PNGs (regenerate the committed ones with --out docs/results/...)",
    )
    parser.add_argument("--tag", default=None, help="report only rows with this tag ('' for untagged rows)")
    parser.add_argument(
        "--compare-tags",
        default=None,
        metavar="TAG1,TAG2",
        help="compare the rows of two tags ('' for untagged rows, e.g. 'paper,' for gsl-bench --preset paper "
        "against the default): a setting column in the tables, and the settings paired trial by trial "
        "(map, seed, method, sensors, robots) with McNemar's exact test; the box plots show both",
    )
    parser.add_argument(
        "--seeds", default=None, help="report only these seeds, e.g. 100-114 (default: every seed in the CSVs)"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    sources = [Path(c) for c in args.csv]
    try:
        runs, failed, settings = _load(args, sources)
    except GslError as exc:
        print(f"gsl-report: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "error_boxplot.png", out / "path_boxplot.png", out / "summary.md"]
    boxplot(runs, "error_m", "localization error (m)", written[0], success_line=True, settings=settings)
    boxplot(runs, "team_path_m", "team trajectory length (m)", written[1], success_line=False, settings=settings)
    source = sources if len(sources) > 1 else sources[0]
    written[2].write_text(summary_markdown(runs, failed, source, args.tag, settings, args.seeds))
    from tools.methods_figure import methods_figure

    if methods_figure(runs, out / "methods.png"):
        written.append(out / "methods.png")
    for path in written:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
