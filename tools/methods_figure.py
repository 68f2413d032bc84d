"""gsl-report's method comparison figure: every method side by side on the same trials — success
rate with its 95 % Wilson interval, error, team path and mission time — one row per sensor setting,
one group per map (docs/baselines.md)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tools.mission.record import SUCCESS_RADIUS_M
from tools.runs import METHOD_LABEL, Run, styled_boxes, wilson_interval
from tools.runs import groups as _groups

METRICS = (
    ("success", "success rate [95 % CI]"),
    ("error_m", "localization error (m)"),
    ("team_path_m", "team path (m)"),
    ("t_sim_s", "mission time (s)"),
)


def paired_trials(runs: list[Run], methods: list[str]) -> list[Run]:
    """The runs of the trials (map, seed, sensors, robots, plume, tag) that every method completed:
    the comparison is paired, so a method is never shown on trials another lacks."""
    by_trial: dict[tuple, dict[str, Run]] = {}
    for r in runs:
        by_trial.setdefault((r.map, r.seed, r.sensors, r.robots, r.plume, r.tag), {})[r.method] = r
    return [r for trial in by_trial.values() if all(m in trial for m in methods) for r in trial.values()]


def _success_panel(ax, runs: list[Run], maps: list[str], methods: list[str], colours: dict) -> None:
    width = 0.8 / len(methods)
    for j, method in enumerate(methods):
        xs, ys, lo, hi = [], [], [], []
        for i, map_name in enumerate([*maps, "all"]):
            group = [r for r in runs if r.method == method and (map_name == "all" or r.map == map_name)]
            if not group:
                continue
            k, n = sum(r.success for r in group), len(group)
            a, b = wilson_interval(k, n)
            xs.append(i + (j - (len(methods) - 1) / 2) * width)
            ys.append(k / n)
            lo.append(max(k / n - a, 0.0))
            hi.append(max(b - k / n, 0.0))
        ax.bar(xs, ys, width * 0.9, color=colours[method], alpha=0.75)
        ax.errorbar(xs, ys, yerr=[lo, hi], fmt="none", ecolor="black", capsize=2, linewidth=0.8)
    ax.set_ylim(0, 1.05)
    ax.set_xticks(range(len(maps) + 1), [*maps, "all"], rotation=30, fontsize="small")


def _box_panel(ax, runs: list[Run], metric: str, maps: list[str], methods: list[str], colours: dict) -> None:
    width = 0.8 / len(methods)
    for j, method in enumerate(methods):
        data, positions = [], []
        for i, map_name in enumerate(maps):
            values = [getattr(r, metric) for r in runs if r.method == method and r.map == map_name]
            if values:
                data.append(values)
                positions.append(i + (j - (len(methods) - 1) / 2) * width)
        if data:
            styled_boxes(ax, data, positions, width, colours[method])
    ax.set_xticks(range(len(maps)), maps, rotation=30, fontsize="small")


def methods_figure(runs: list[Run], path: Path) -> bool:
    """Write the comparison figure to ``path`` when the runs hold more than two methods (the paper's
    pair has its box plots); returns whether it wrote one."""
    maps, sensors, methods, _, _ = _groups(runs)
    if len(methods) <= 2:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = paired_trials(runs, methods)
    colours = dict(zip(methods, plt.rcParams["axes.prop_cycle"].by_key()["color"]))
    fig, axes = plt.subplots(
        len(sensors), len(METRICS), figsize=(4.2 * len(METRICS), 3.4 * len(sensors)), squeeze=False
    )
    for row, sensor in enumerate(sensors):
        scope = [r for r in runs if r.sensors == sensor]
        for col, (metric, label) in enumerate(METRICS):
            ax = axes[row][col]
            if metric == "success":
                _success_panel(ax, scope, maps, methods, colours)
            else:
                _box_panel(ax, scope, metric, maps, methods, colours)
                if metric == "error_m":
                    ax.axhline(SUCCESS_RADIUS_M, color="tab:red", linestyle="--", linewidth=1)
                    ax.set_yscale("symlog", linthresh=1.0)
            ax.set_title(f"{label}, {sensor}", fontsize="medium")
            ax.grid(axis="y", alpha=0.3)
    handles = [plt.Rectangle((0, 0), 1, 1, facecolor=colours[m], alpha=0.7) for m in methods]
    n_trials = len({(r.map, r.seed, r.sensors) for r in runs})
    fig.legend(
        handles,
        [METHOD_LABEL.get(m, m) for m in methods],
        loc="upper center",
        ncol=len(methods),
        frameon=False,
        title=f"{n_trials} trials, each flown by every method",
    )
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.6 / (3.4 * len(sensors))))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def _cell(group: list[Run]) -> str:
    k, n = sum(r.success for r in group), len(group)
    a, b = wilson_interval(k, n)
    med = lambda attr: float(np.median([getattr(r, attr) for r in group]))  # noqa: E731
    return (
        f"{k}/{n} [{100 * a:.0f}, {100 * b:.0f}] · {med('error_m'):.2f} m · "
        f"{med('team_path_m'):.0f} m · {med('t_sim_s'):.0f} s"
    )


def methods_table(runs: list[Run]) -> list[str]:
    """Markdown: every method side by side on the trials all of them completed, per map and
    sensor setting (none unless there are more than two methods)."""
    maps, sensors, methods, robots, _ = _groups(runs)
    if len(methods) <= 2:
        return []
    paired = paired_trials(runs, methods)
    lines = [
        "## Methods side by side",
        "",
        "On the trials every method completed (same map, seed, sensors, team): success k/n [95 % Wilson "
        "interval, %] · median error · median team path · median mission time.",
        "",
        "| map | sensors | robots | " + " | ".join(METHOD_LABEL.get(m, m) for m in methods) + " |",
        "|---|---|---:|" + "---|" * len(methods),
    ]
    for n_robots in robots:
        for map_name in [*maps, "**all maps**"]:
            for sensor in sensors:
                scope = [
                    r
                    for r in paired
                    if r.sensors == sensor and r.robots == n_robots and (map_name.startswith("**") or r.map == map_name)
                ]
                if scope:
                    cells = [_cell([r for r in scope if r.method == m]) for m in methods]
                    lines.append(f"| {map_name} | {sensor} | {n_robots} | " + " | ".join(cells) + " |")
    lines.append("")
    return lines
