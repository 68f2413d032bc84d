"""The runs of a gsl-bench CSV as the report tools see them: their fields, the order and names of
methods, sensors and plume models, and the Wilson interval (tools.report, tools.methods_figure)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from scipy import stats

SUCCESS_RADIUS_M = 0.5
# swarm.robot's METHODS (not imported: a CSV tool), the paper's two first
METHOD_ORDER = ("belief-sharing", "measurement-aggregation", "surge-cast", "infotaxis")
METHOD_LABEL = {
    "belief-sharing": "Belief Sharing",
    "measurement-aggregation": "Measurement Aggregation",
    "surge-cast": "Surge-cast",
    "infotaxis": "Infotaxis",
}
METHOD_SHORT = {"belief-sharing": "BS", "measurement-aggregation": "MA", "surge-cast": "SC", "infotaxis": "IT"}
SENSOR_ORDER = ("uncalibrated", "calibrated")
# knowledge.plume_models' names, DEFAULT_PLUME_MODEL first (not imported: 1.2 s of imports for a CSV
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
    tag: str = ""
    # the fused belief's 90 % credible region (CSVs of an older gsl-bench have neither: None)
    credible_area_m2: float | None = None
    credible_contains_source: bool | None = None
    declared: bool | None = None  # whether the team declared (False: it hit the time budget)


def wilson_interval(successes: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion; (nan, nan) for n = 0."""
    if n == 0:
        return math.nan, math.nan
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def _ordered(values, preferred) -> list:
    present = set(values)
    return [v for v in preferred if v in present] + sorted(present - set(preferred))


# (maps, sensors, methods, team sizes, plume models) of some runs, each in report order
_Groups = tuple[list[str], list[str], list[str], list[int], list[str]]


def groups(runs: list[Run]) -> _Groups:
    maps = _ordered([r.map for r in runs], ())
    sensors = _ordered([r.sensors for r in runs], SENSOR_ORDER)
    methods = _ordered([r.method for r in runs], METHOD_ORDER)
    robots = sorted({r.robots for r in runs})
    plumes = _ordered([r.plume for r in runs], PLUME_ORDER)
    return maps, sensors, methods, robots, plumes


def styled_boxes(ax, data: list, positions: list, width: float, colour) -> None:
    """One series of box plots in the report's style (gsl-report's box plots and method figure)."""
    parts = ax.boxplot(
        data, positions=positions, widths=width * 0.85, patch_artist=True, showfliers=True, manage_ticks=False
    )
    for box in parts["boxes"]:
        box.set(facecolor=colour, alpha=0.6)
    for median in parts["medians"]:
        median.set(color="black")
