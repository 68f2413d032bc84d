"""The runs of a gsl-bench CSV as the report tools see them: their fields (a view of the result
record, tools.mission.record), the order and names of methods, sensors and plume models, and the
Wilson interval (tools.report, tools.methods_figure)."""

from __future__ import annotations

import math
import typing
from dataclasses import MISSING, dataclass, fields

from scipy import stats

from swarm.methods import method_class, method_names
from tools.mission.config import SENSOR_SETTINGS
from tools.mission.record import ResultRecord

# the method registry's order (the paper's two first) and names
METHOD_ORDER = method_names()
METHOD_LABEL = {name: method_class(name).label for name in METHOD_ORDER}
METHOD_SHORT = {name: method_class(name).short for name in METHOD_ORDER}
SENSOR_ORDER = SENSOR_SETTINGS
# knowledge.plume_models' names, DEFAULT_PLUME_MODEL first (not imported: 1.2 s of imports for a CSV
# tool); rows written before the plume axis are exact
PLUME_ORDER = ("exact", "ddpm")
Z_95 = float(stats.norm.ppf(0.975))


@dataclass(frozen=True)
class Run:
    """One ok row of the CSV, typed: every field but ``tag`` (the run's, not its record's) is the
    result record's field of that name, read from the CSV column of that name (a test checks both).
    A field with a default is a column an older gsl-bench did not write."""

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
    # the fused belief's credible region (CSVs of an older gsl-bench have neither: None)
    credible_area_m2: float | None = None
    credible_contains_source: bool | None = None
    declared: bool | None = None  # whether the team declared (False: it hit the time budget)


def run_from_record(record: ResultRecord, tag: str = "") -> Run:
    """The run of a result record, as its CSV row reads back (:func:`run_from_row`)."""
    values = {f.name: getattr(record, f.name) for f in fields(Run) if f.name != "tag"}
    if values["plume"] is None:
        values["plume"] = PLUME_ORDER[0]
    return Run(**values, tag=tag)


def run_from_row(row: dict) -> Run:
    """One ok CSV row as a Run, each column parsed as its field's type (KeyError on a missing
    column, ValueError on a bad value); a column of a field with a default may be absent (a file
    of an older gsl-bench) or empty, and reads as the default (the credible region: None, no region)."""
    hints = typing.get_type_hints(Run)
    values: dict[str, typing.Any] = {}
    for f in fields(Run):
        text = row.get(f.name)
        if (text is None or not text.strip()) and f.default is not MISSING:
            continue
        if text is None:
            raise KeyError(f.name)
        values[f.name] = _cell_value(hints[f.name], text)
    return Run(**values)


def _cell_value(hint: object, text: str) -> object:
    kind = next((a for a in typing.get_args(hint) if a is not type(None)), hint)  # X | None: X
    if kind is bool:
        return flag(text)
    if kind is int:
        return _integer(text)
    if kind is float:
        return float(text)
    return text


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        number = float(text)  # "12.0", as a float column once held
        if not number.is_integer():
            raise ValueError(f"{text!r} is not an integer") from None
        return int(number)


def flag(text: str) -> bool:
    """A CSV cell as a bool: true/1 or false/0, any case (ValueError otherwise)."""
    value = text.strip().lower()
    if value not in ("true", "1", "false", "0"):
        raise ValueError(f"{text!r} is not true or false")
    return value in ("true", "1")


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
