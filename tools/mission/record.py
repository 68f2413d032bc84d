"""The result record of a mission (docs/architecture.md §7): one typed record, :class:`ResultRecord`,
composed the same way by both runtimes from the robots' reports and the world's account, and the
views of it: its JSON object (versioned, ``schema_version``) and gsl-bench's CSV columns
(:data:`CSV_COLUMNS`). Field names are a contract: add fields, never rename."""

from __future__ import annotations

import json
import typing
from collections.abc import Callable, Mapping
from dataclasses import MISSING, asdict, dataclass, field, fields, is_dataclass

import numpy as np

from knowledge.build import belief_grid
from swarm.errors import GslError
from swarm.grids import BeliefGrid
from swarm.wire import LinkLossSpec, ReportMessage
from tools.mission.config import MissionConfig
from world.cache import json_default
from world.maps import resolve_map

RECORD_SCHEMA_VERSION = 1  # the record's "schema_version"; records written before the field existed are version 1
SUCCESS_RADIUS_M = 0.5  # a mission succeeds when its estimate lies within this of the true source


class RecordError(GslError, ValueError):
    """A result record that cannot be read: an unknown schema version, or a field missing or of the
    wrong shape; names the field."""

    def __init__(self, key: str, problem: str):
        self.key = key
        self.problem = problem
        super().__init__(f"result record: {key}: {problem}")


# A field with this metadata is added by one runtime after compose_record (the swarm's world,
# swarm-up) and is absent from the JSON while None. A field with a default may be absent from a
# record of an older gsl-swarm and reads as the default.
_AFTER_COMPOSE = {"after_compose": True}


@dataclass(frozen=True, kw_only=True)
class BytesSent:
    """Encoded bytes each robot published, times its peers (full mesh)."""

    per_robot: tuple[int, ...]
    total: int
    belief: int | None = None  # the beliefs' part of the total (None: a record from before issue 19)


@dataclass(frozen=True, kw_only=True)
class Recovery:
    """Recovery of lost messages (docs/protocol.md §5.1), summed over the robots."""

    requests: int
    replies: int
    bytes: int


@dataclass(frozen=True, kw_only=True)
class RadioCounts:
    """A radio of limited range (swarm.radio), summed over the robots."""

    unheard: int  # peer messages from beyond the range
    relays: int  # relays published
    duplicates: int  # copies of a share heard before (by another path), not fused again
    air_bytes: int  # each robot-to-robot publication once, relays included: what a broadcast radio sends


@dataclass(frozen=True, kw_only=True)
class RecordConfig:
    """The runtime's settings of the mission and the whole ``RobotParams`` as plain values."""

    control_period_s: float
    max_time_s: float
    belief_cell_m: float
    robot: Mapping[str, object]
    # how the truth departed from its map file (tools.mission.config.TruthParams); None in older records
    truth: Mapping[str, object] | None = None


@dataclass(frozen=True, kw_only=True)
class ResultRecord:
    """The result record of one mission (docs/architecture.md §7), typed. Its JSON form
    (:meth:`to_json`, :meth:`from_json`) is what the tools print and write; gsl-bench's CSV row
    (:data:`CSV_COLUMNS`) and the report's ``tools.runs.Run`` are views of its fields."""

    schema_version: int = RECORD_SCHEMA_VERSION
    map: str
    seed: int
    method: str
    sensors: str
    robots: int
    # positions in the map's own frame (an imported map's ROS or GADEN frame; docs/maps.md "Frame")
    true_source_xy_m: tuple[float, float]
    declared_xy_m: tuple[float, float]  # the lead's declared cell centre (its fused MAP if it never declared)
    error_m: float
    success: bool  # error_m <= SUCCESS_RADIUS_M
    declared: bool | None = None  # whether the lead declared (False: the mission hit max_time_s)
    team_path_m: float
    iterations: int
    t_sim_s: float
    wall_s: float
    final_entropy: float
    # the lead's final belief's credible region (swarm.robot.CREDIBLE_MASS); None if it sent none
    credible_area_m2: float | None = None
    credible_contains_source: bool | None = None
    bytes_sent: BytesSent
    messages_dropped: int
    messages_malformed: int | None = None
    measurements: tuple[int, ...] = ()
    link_loss: float | None = None
    link_links: str | None = None
    link_partition: str | None = None
    link_burst: str | None = None
    # a radio of limited range (swarm.radio): its range and wall factor; None: every robot heard every other
    link_range_m: float | None = None
    link_wall_factor: float | None = None
    radio: RadioCounts | None = None
    # per robot id, [[t_sim, specification], ...] as the link-loss tool's specifications were applied
    link_loss_tool: Mapping[str, list] = field(default_factory=dict)
    share_timeouts: int | None = None
    recovery: Recovery | None = None
    belief_codec: str | None = None
    plume: str | None = None
    faults: str | None = None
    # the map the robots believed ("" or None: the truth's map), and whether the true source lies
    # in a cell that map calls solid (no candidate there: the trial counts, with the nearest candidate)
    model_map: str | None = None
    source_in_model_solid: bool | None = None
    # the mean over the robots of their model fit (ReportMessage.model_fit: the rank correlation of
    # a robot's readings with its best candidate's predictions); None for a method without one
    model_fit: float | None = None
    # the mean over the robots of their wind fit (ReportMessage.wind_fit: their anemometers' readings
    # against the wind of their most likely plume model); None without anemometers weighing the models
    wind_fit: float | None = None
    bumps: int | None = None  # obstacles the robots' map lacked that they bumped into, summed
    # the map frame's position of the world frame's (0, 0) (MapSpec.frame_origin_m): the world frame
    # (the simulation's, the area's lower-left corner) is the map frame minus it; (0, 0) for a
    # rectangle map
    frame_origin_m: tuple[float, float] | None = None
    runtime: str | None = None
    config: RecordConfig | None = None
    loop_wall_s: float | None = field(default=None, metadata=_AFTER_COMPOSE)
    robots_reported: tuple[int, ...] | None = field(default=None, metadata=_AFTER_COMPOSE)  # swarm only
    belief_latency_ms: Mapping[str, list] | None = field(default=None, metadata=_AFTER_COMPOSE)  # swarm only
    messages_late: int | None = field(default=None, metadata=_AFTER_COMPOSE)  # swarm only
    launcher_wall_s: float | None = field(default=None, metadata=_AFTER_COMPOSE)  # swarm-up only

    def to_json(self) -> dict:
        """The record as the JSON object the tools print and write (plain values, lists for tuples)."""
        return _to_plain(self)

    @classmethod
    def from_json(cls, record: Mapping[str, object]) -> ResultRecord:
        """The typed record of a JSON object; RecordError on an unknown schema version, an unknown
        or missing field, or a part of the wrong shape."""
        version = record.get("schema_version", RECORD_SCHEMA_VERSION)
        if type(version) is not int or version != RECORD_SCHEMA_VERSION:
            raise RecordError(
                "schema_version",
                f"{version!r} is not a version this gsl-swarm reads (it reads {RECORD_SCHEMA_VERSION}); "
                "the record was written by another version of the tools",
            )
        return _from_plain(cls, record, "")


def _to_plain(part: object) -> dict:
    """A record or one of its parts as a JSON object, in field order."""
    out: dict = {}
    for f in fields(part):  # type: ignore[arg-type]
        value = getattr(part, f.name)
        if value is None and f.metadata.get("after_compose"):
            continue
        if is_dataclass(value):
            value = _to_plain(value)
        elif isinstance(value, tuple):
            value = list(value)
        elif isinstance(value, Mapping):
            value = dict(value)
        out[f.name] = value
    return out


def _from_plain(cls: type, data: Mapping[str, object], prefix: str):
    """``cls`` (the record or one of its parts) from a JSON object; ``prefix`` names the part."""
    if not isinstance(data, Mapping):
        raise RecordError(prefix.rstrip(".") or "<record>", f"expects an object, got {data!r}")
    hints = typing.get_type_hints(cls)
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise RecordError(prefix + unknown[0], f"is not a field of the record (fields: {', '.join(sorted(known))})")
    values = {}
    for f in fields(cls):
        if f.name not in data:
            if f.default is MISSING and f.default_factory is MISSING:
                raise RecordError(prefix + f.name, "is missing")
            continue
        values[f.name] = _value(hints[f.name], data[f.name], prefix + f.name)
    return cls(**values)


# a scalar field's JSON types (a float field takes an integer; a bool is no number here)
_SCALARS: dict[object, tuple[type, ...]] = {int: (int,), float: (int, float), str: (str,), bool: (bool,)}


def _value(hint: object, value: object, key: str) -> object:
    """One field's JSON value as the type ``hint`` names (RecordError when its shape differs)."""
    args = typing.get_args(hint)
    if value is None:
        if type(None) not in args:
            raise RecordError(key, "is null")
        return None
    if type(None) in args:  # X | None
        (hint,) = (a for a in args if a is not type(None))
    if is_dataclass(hint):
        return _from_plain(hint, value, key + ".")  # type: ignore[arg-type]
    if typing.get_origin(hint) is tuple:
        if not isinstance(value, (list, tuple)):
            raise RecordError(key, f"expects a list, got {value!r}")
        return tuple(value)
    expected = _SCALARS.get(hint)
    if expected is not None and (not isinstance(value, expected) or (hint is not bool and isinstance(value, bool))):
        raise RecordError(key, f"expects {getattr(hint, '__name__', hint)}, got {value!r}")
    return value


@dataclass(frozen=True)
class CsvColumn:
    """One column of gsl-bench's CSV row: its name, the record field it shows (dotted into a part;
    None for a column of the run, not of its record: status, tag, overrides, failure) and how the
    cell is made from the record (default: the field's value, None as an empty cell)."""

    name: str
    field: str | None
    cell: Callable[[ResultRecord], object] | None = None

    def value(self, record: ResultRecord) -> object:
        """The cell of this column for ``record``."""
        if self.cell is not None:
            return self.cell(record)
        if self.field is None:
            raise ValueError(f"{self.name} is a column of the run, not of its record")
        value: object = record
        for part in self.field.split("."):
            value = None if value is None else getattr(value, part)
        return "" if value is None else value


# gsl-bench's CSV, in its column order; columns are appended only, so a file of an older gsl-bench
# holds a subset of them (and is still read)
CSV_COLUMNS = (
    CsvColumn("status", None),
    CsvColumn("tag", None),
    CsvColumn("map", "map"),
    CsvColumn("seed", "seed"),
    CsvColumn("method", "method"),
    CsvColumn("sensors", "sensors"),
    CsvColumn("robots", "robots"),
    CsvColumn("link_loss", "link_loss"),
    CsvColumn("true_x_m", "true_source_xy_m", lambda r: r.true_source_xy_m[0]),
    CsvColumn("true_y_m", "true_source_xy_m", lambda r: r.true_source_xy_m[1]),
    CsvColumn("declared_x_m", "declared_xy_m", lambda r: r.declared_xy_m[0]),
    CsvColumn("declared_y_m", "declared_xy_m", lambda r: r.declared_xy_m[1]),
    CsvColumn("error_m", "error_m"),
    CsvColumn("success", "success"),
    CsvColumn("declared", "declared"),
    CsvColumn("team_path_m", "team_path_m"),
    CsvColumn("iterations", "iterations"),
    CsvColumn("t_sim_s", "t_sim_s"),
    CsvColumn("wall_s", "wall_s"),
    CsvColumn("final_entropy", "final_entropy"),
    CsvColumn("bytes_sent_total", "bytes_sent.total"),
    CsvColumn("bytes_sent_per_robot", "bytes_sent.per_robot", lambda r: json.dumps(list(r.bytes_sent.per_robot))),
    CsvColumn("messages_dropped", "messages_dropped"),
    CsvColumn("measurements_total", "measurements", lambda r: sum(r.measurements)),
    CsvColumn("overrides", None),
    CsvColumn("failure", None),
    CsvColumn("plume", "plume"),
    # appended after plume, so the columns of older files keep their order
    CsvColumn("credible_area_m2", "credible_area_m2"),
    CsvColumn("credible_contains_source", "credible_contains_source"),
    # recovery of lost messages (docs/protocol.md §5.1)
    CsvColumn("recovery_requests", "recovery.requests"),
    CsvColumn("recovery_replies", "recovery.replies"),
    CsvColumn("recovery_bytes", "recovery.bytes"),
    CsvColumn("share_timeouts", "share_timeouts"),
    CsvColumn("belief_bytes", "bytes_sent.belief"),
    # model mismatch (docs/mismatch.md)
    CsvColumn("mismatch", None),
    CsvColumn("model_map", "model_map"),
    CsvColumn("source_in_model_solid", "source_in_model_solid"),
    CsvColumn("model_fit", "model_fit"),
    CsvColumn("wind_fit", "wind_fit"),
    # a radio of limited range (docs/radio.md); empty without one
    CsvColumn("link_range_m", "link_range_m"),
    CsvColumn("radio_unheard", "radio", lambda r: "" if r.radio is None else r.radio.unheard),
    CsvColumn("radio_relays", "radio", lambda r: "" if r.radio is None else r.radio.relays),
    CsvColumn("radio_air_bytes", "radio", lambda r: "" if r.radio is None else r.radio.air_bytes),
)
COLUMNS = tuple(c.name for c in CSV_COLUMNS)


def csv_cells(record: ResultRecord) -> dict[str, object]:
    """The cells of gsl-bench's CSV row that come from the record (every column with a field)."""
    return {c.name: c.value(record) for c in CSV_COLUMNS if c.field is not None}


# what the tools print of a record, in this order (gsl-run; swarm-up adds its own)
SUMMARY_KEYS = (
    "map",
    "seed",
    "method",
    "sensors",
    "robots",
    "true_source_xy_m",
    "declared_xy_m",
    "error_m",
    "success",
    "declared",
    "iterations",
    "team_path_m",
    "t_sim_s",
    "wall_s",
    "final_entropy",
    "credible_area_m2",
    "credible_contains_source",
    "model_fit",
    "wind_fit",
    "bytes_sent",
    "messages_dropped",
)


def summary_lines(record: dict, keys: tuple[str, ...] = SUMMARY_KEYS) -> list[str]:
    """One aligned ``key value`` line per key of the record (a missing key prints None)."""
    return [f"{key:18s} {record.get(key)}" for key in keys]


def _link_fields(cfg: MissionConfig, reports: list[ReportMessage]) -> dict:
    """The record's link fields: the mission's loss and radio, what the robots' radios counted, and
    the link-loss tool's specifications as each robot applied them."""
    return {
        "link_loss": cfg.link_loss,
        "link_links": cfg.link_links,
        "link_partition": cfg.link_partition,
        "link_burst": cfg.link_burst,
        "link_range_m": cfg.link_range_m or None,
        "link_wall_factor": cfg.link_wall_factor if cfg.link_range_m else None,
        "radio": _radio_counts(reports),
        "link_loss_tool": {
            str(r.sender): [[round(float(t), 3), _spec_fields(sp)] for t, sp in r.linkloss_applied]
            for r in reports
            if r.linkloss_applied
        },
    }


def _radio_counts(reports: list[ReportMessage]) -> RadioCounts | None:
    """The robots' radio counters summed (None when none had a radio of limited range)."""
    counts = [r.radio for r in reports if r.radio]
    if not counts:
        return None
    unheard, relays, duplicates, air = (int(sum(c[k] for c in counts)) for k in range(4))
    return RadioCounts(unheard=unheard, relays=relays, duplicates=duplicates, air_bytes=air)


def _spec_fields(spec: LinkLossSpec) -> dict:
    """A link-loss specification as plain values (without the radio's fields when it has no range,
    as records wrote it before the radio existed)."""
    out = plain(asdict(spec))
    if spec.range_m is None:
        out.pop("range_m", None)
        out.pop("wall_factor", None)
    return out


def compose_record(
    cfg: MissionConfig,
    source_xy,
    reports: list[ReportMessage],
    path_m,
    t_sim_s: float,
    messages_dropped: int,
    wall_s: float,
    runtime: str,
) -> dict:
    """The result record (its JSON object) from the robots' reports and the world's account; shared
    by the batch and the swarm runtime, so with the same inputs the two records are the same."""
    return result_record(cfg, source_xy, reports, path_m, t_sim_s, messages_dropped, wall_s, runtime).to_json()


def result_record(
    cfg: MissionConfig,
    source_xy,
    reports: list[ReportMessage],
    path_m,
    t_sim_s: float,
    messages_dropped: int,
    wall_s: float,
    runtime: str,
) -> ResultRecord:
    """The typed result record (:func:`compose_record`'s arguments)."""
    reports = sorted(reports, key=lambda r: r.sender)
    lead = next((r for r in reports if r.declared), reports[0])
    declared = np.asarray(lead.estimate_xy, dtype=float)
    error = float(np.hypot(*(declared - np.asarray(source_xy, dtype=float))))
    per_robot = tuple(int(r.bytes_sent) for r in reports)
    area, covers = credible_region(cfg, lead, source_xy)
    truth = resolve_map(cfg.map)  # positions are reported in its own frame
    tx, ty = truth.to_map_frame(source_xy)
    dx, dy = truth.to_map_frame(declared)
    return ResultRecord(
        map=cfg.map,
        seed=cfg.seed,
        method=cfg.method,
        sensors=cfg.sensors,
        robots=cfg.robots,
        true_source_xy_m=(tx, ty),
        declared_xy_m=(dx, dy),
        error_m=round(error, 4),
        success=bool(error <= SUCCESS_RADIUS_M),
        declared=bool(lead.declared),
        team_path_m=round(float(np.sum(path_m)), 3),
        iterations=int(max(r.iteration for r in reports)),
        t_sim_s=round(float(t_sim_s), 3),
        wall_s=round(wall_s, 3),
        final_entropy=round(float(lead.final_entropy), 4),
        credible_area_m2=area,
        credible_contains_source=covers,
        bytes_sent=BytesSent(
            per_robot=per_robot, total=int(sum(per_robot)), belief=int(sum(r.belief_bytes for r in reports))
        ),
        messages_dropped=int(messages_dropped),
        messages_malformed=int(sum(r.messages_malformed for r in reports)),
        measurements=tuple(int(r.measurements) for r in reports),
        **_link_fields(cfg, reports),
        share_timeouts=int(sum(r.share_timeouts for r in reports)),
        recovery=Recovery(
            requests=int(sum(r.recovery_requests for r in reports)),
            replies=int(sum(r.recovery_replies for r in reports)),
            bytes=int(sum(r.recovery_bytes for r in reports)),
        ),
        belief_codec=cfg.belief_codec,
        plume=cfg.plume,
        faults=cfg.faults,
        model_map=cfg.model_map,
        source_in_model_solid=source_in_solid(cfg, source_xy) if cfg.model_map else None,
        model_fit=team_fit(reports, "model_fit"),
        wind_fit=team_fit(reports, "wind_fit"),
        bumps=int(sum(r.bumps for r in reports)),
        frame_origin_m=truth.frame_origin_m,
        runtime=runtime,
        config=RecordConfig(
            control_period_s=cfg.control_period_s,
            max_time_s=cfg.max_time_s,
            belief_cell_m=cfg.belief_cell_m,
            truth=plain(asdict(cfg.truth)),
            # with the method the robots flew (RobotParams itself has no method: the mission names it)
            robot={**plain(asdict(cfg.robot)), "method": cfg.method},  # type: ignore[dict-item]
        ),
    )


def credible_fields(cfg: MissionConfig, report: ReportMessage, source_xy) -> dict:
    """The record's two credible-region fields (:func:`credible_region`) by name."""
    area, covers = credible_region(cfg, report, source_xy)
    return {"credible_area_m2": area, "credible_contains_source": covers}


def credible_region(cfg: MissionConfig, report: ReportMessage, source_xy) -> tuple[float | None, bool | None]:
    """The credible region (``CREDIBLE_MASS``) of the estimate's belief: its area and whether the
    source lies in one of its cells (a report with no region, or one naming cells the grid lacks,
    gives None, None)."""
    grid = belief_grid(resolve_map(cfg.believed_map), cfg.belief_cell_m)
    cells = np.asarray(report.credible_cells, dtype=np.int64)
    if cells.size == 0 or cells.max() >= grid.n_candidates:
        return None, None
    return round(float(cells.size * grid.cell_size_m**2), 4), bool(source_cell(grid, source_xy) in set(cells.tolist()))


# below this model fit the readings' order is barely explained by any candidate of any plume model
# the robots hold: near the best of many chance correlations (docs/mismatch.md). On the dev seeds
# and kinds no run fell below 0.37, so the warning flags gross disagreement only.
MODEL_FIT_WARN = 0.3


# below this wind fit the robots' anemometers read a wind that none of their plume models' winds
# explains (swarm/wind_weighting.py). Chosen on the dev seeds and kinds (docs/mismatch.md §6): no
# mission without a mismatch fell below 0.95, none whose models spanned the truth below 0.67, and
# half of those with the inlet on another wall did.
WIND_FIT_WARN = 0.6


def model_fit_warning(record: Mapping[str, object]) -> str | None:
    """One line for the user when the record's model fit or wind fit says the belief is not to be
    trusted (None when neither does)."""
    fit, wind = record.get("model_fit"), record.get("wind_fit")
    if isinstance(fit, (int, float)) and fit < MODEL_FIT_WARN:
        return (
            f"warning: model fit {fit:.2f} < {MODEL_FIT_WARN}: the readings disagree with every plume model the "
            "robots hold; do not trust the estimate or its credible region (docs/mismatch.md)"
        )
    if isinstance(wind, (int, float)) and wind < WIND_FIT_WARN:
        return (
            f"warning: wind fit {wind:.2f} < {WIND_FIT_WARN}: the anemometers read a wind that none of the robots' "
            "plume models explains; do not trust the estimate or its credible region (docs/mismatch.md)"
        )
    return None


def map_notice(record: Mapping[str, object]) -> str | None:
    """One line for the user when the robots bumped into obstacles their map lacks (the record's
    ``bumps``): the map they plan on, and the plume model built on it, are out of date there
    (docs/mismatch.md §1). None without a bump."""
    bumps = record.get("bumps")
    if not isinstance(bumps, int) or isinstance(bumps, bool) or bumps <= 0:
        return None
    times = "once" if bumps == 1 else f"{bumps} times"
    return (
        f"note: the robots bumped {times} into obstacles their map lacks: the map, and the plume model "
        "built on it, are out of date there (docs/mismatch.md §1)"
    )


def record_notices(record: Mapping[str, object]) -> list[str]:
    """The lines a tool prints after a mission's record: the fit warning and the map notice, those
    that apply."""
    return [line for line in (model_fit_warning(record), map_notice(record)) if line]


def team_fit(reports: list[ReportMessage], name: str = "model_fit") -> float | None:
    """The mean of the robots' fits ``name`` (model_fit or wind_fit; those that have one), rounded;
    None when none has."""
    fits = [getattr(r, name) for r in reports if getattr(r, name) is not None]
    return round(float(np.mean(fits)), 4) if fits else None


def source_in_solid(cfg: MissionConfig, source_xy) -> bool:
    """Whether the true source lies in a cell of the robots' belief grid that is no candidate
    (the map the robots believe calls it solid)."""
    grid = belief_grid(resolve_map(cfg.believed_map), cfg.belief_cell_m)
    j, i = _grid_cell(grid, source_xy)
    return bool(grid.index_grid()[j, i] < 0)


def source_cell(grid: BeliefGrid, source_xy) -> int:
    """The candidate whose cell holds the point ``source_xy`` (the nearest candidate centre when
    that cell is not a candidate)."""
    j, i = _grid_cell(grid, source_xy)
    index = int(grid.index_grid()[j, i])
    if index >= 0:
        return index
    return int(np.argmin(np.hypot(*(grid.centers_m() - np.asarray(source_xy, dtype=float)).T)))


def _grid_cell(grid: BeliefGrid, xy) -> tuple[int, int]:
    """(row, column) of the belief-grid cell holding the point ``xy`` (clipped to the grid)."""
    x, y = (float(v) for v in xy)
    h = grid.cell_size_m
    return min(max(int(y // h), 0), grid.shape[0] - 1), min(max(int(x // h), 0), grid.shape[1] - 1)


def plain(value: object) -> object:
    """``value`` as plain JSON values (numpy scalars and arrays as Python numbers and lists,
    tuples as lists), the way the record is written."""
    return json.loads(json.dumps(value, default=json_default))
