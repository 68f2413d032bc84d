"""The typed result record (tools/mission/record.py, docs/architecture.md §7) and its views: the
JSON object round-trips through it, gsl-bench's CSV row made from it is the row gsl-bench wrote
before it existed, a record of an unknown schema version is refused, and every CSV column, every
report field and every documented field names a field of the one record."""

from __future__ import annotations

import ast
import csv
import json
import typing
from dataclasses import fields, is_dataclass
from pathlib import Path

import pytest

from swarm.methods import method_names
from tools import bench, report, runs
from tools.batch import run_mission
from tools.mission import MissionConfig
from tools.mission.record import (
    COLUMNS,
    CSV_COLUMNS,
    RECORD_SCHEMA_VERSION,
    SUMMARY_KEYS,
    BytesSent,
    RecordError,
    ResultRecord,
    csv_cells,
)

pytestmark = pytest.mark.slow  # one real mission, shared by the module

ROOT = Path(__file__).resolve().parents[2]
SPEC = bench.RunSpec(
    map="office", seed=3, method="belief-sharing", sensors="uncalibrated", robots=3, tag="t", overrides=(("a", 1),)
)


@pytest.fixture(scope="module")
def flown(wind_cache_dir) -> dict:
    """The JSON record of one short real mission (batch runtime)."""
    record, _ = run_mission(MissionConfig(map="office", seed=3, max_time_s=20.0), cache_dir=wind_cache_dir)
    return record


def _row_before_the_typed_record(spec: bench.RunSpec, record: dict) -> dict:
    """gsl-bench's row_from_record as it was before the typed record (commit 249c87d), the
    reference the typed record's row must equal."""

    def blank(value):
        return "" if value is None else value

    true_xy, declared_xy = record["true_source_xy_m"], record["declared_xy_m"]
    return {
        "status": "ok",
        "tag": spec.tag,
        "map": record["map"],
        "seed": record["seed"],
        "method": record["method"],
        "sensors": record["sensors"],
        "robots": record["robots"],
        "link_loss": record.get("link_loss", ""),
        "true_x_m": true_xy[0],
        "true_y_m": true_xy[1],
        "declared_x_m": declared_xy[0],
        "declared_y_m": declared_xy[1],
        "error_m": record["error_m"],
        "success": record["success"],
        "declared": record.get("declared", ""),
        "team_path_m": record["team_path_m"],
        "iterations": record["iterations"],
        "t_sim_s": record["t_sim_s"],
        "wall_s": record["wall_s"],
        "final_entropy": record["final_entropy"],
        "bytes_sent_total": record["bytes_sent"]["total"],
        "bytes_sent_per_robot": json.dumps(record["bytes_sent"]["per_robot"]),
        "messages_dropped": record["messages_dropped"],
        "measurements_total": sum(record.get("measurements", [])),
        "overrides": json.dumps(dict(spec.overrides), sort_keys=True),
        "failure": "",
        "plume": record.get("plume", spec.plume),
        "credible_area_m2": blank(record.get("credible_area_m2")),
        "credible_contains_source": blank(record.get("credible_contains_source")),
        **{f"recovery_{k}": blank(record.get("recovery", {}).get(k)) for k in ("requests", "replies", "bytes")},
        "share_timeouts": blank(record.get("share_timeouts")),
        "belief_bytes": blank(record["bytes_sent"].get("belief")),
        # model mismatch: the sweep's kind, the record's model map and its solid-source flag
        "mismatch": spec.mismatch,
        "model_map": blank(record.get("model_map")),
        "source_in_model_solid": blank(record.get("source_in_model_solid")),
        "model_fit": blank(record.get("model_fit")),
        "wind_fit": blank(record.get("wind_fit")),
        # a radio of limited range: its range and the robots' counters (docs/radio.md)
        "link_range_m": blank(record.get("link_range_m")),
        **{f"radio_{k}": blank((record.get("radio") or {}).get(k)) for k in ("unheard", "relays", "air_bytes")},
    }


# ------------------------------------------------------------------------------------------ round trip


def test_the_json_record_round_trips_through_the_typed_record(flown):
    assert flown["schema_version"] == RECORD_SCHEMA_VERSION
    typed = ResultRecord.from_json(flown)
    assert typed.to_json() == flown
    assert list(typed.to_json()) == list(flown)  # the keys keep their order, too
    # through the JSON text the tools print and write
    assert ResultRecord.from_json(json.loads(json.dumps(flown))) == typed
    assert isinstance(typed.bytes_sent, BytesSent) and typed.bytes_sent.total == sum(typed.bytes_sent.per_robot)


def test_fields_a_runtime_adds_after_compose_record_round_trip_and_are_absent_when_unset(flown):
    swarm = {
        **flown,
        "runtime": "swarm",
        "loop_wall_s": 1.5,
        "robots_reported": [0, 1, 2],
        "belief_latency_ms": {"0": [1.0, 2.0, 3.0]},
        "messages_late": 0,
        "launcher_wall_s": 4.0,
    }
    assert ResultRecord.from_json(swarm).to_json() == swarm
    bare = {k: v for k, v in flown.items() if k != "loop_wall_s"}
    assert "loop_wall_s" not in ResultRecord.from_json(bare).to_json()


# ------------------------------------------------------------------------------------------ the CSV row


def test_the_csv_row_from_the_typed_record_is_todays_row(flown):
    row = bench.row_from_record(SPEC, flown)
    before = _row_before_the_typed_record(SPEC, flown)
    assert list(row) == list(bench.COLUMNS) == list(before)
    # the CSV holds str(value): that is what must not change
    assert {k: str(v) for k, v in row.items()} == {k: str(v) for k, v in before.items()}


def test_an_older_record_without_the_later_fields_gives_todays_row(flown):
    later = ("declared", "link_loss", "credible_area_m2", "credible_contains_source", "recovery", "share_timeouts")
    old = {k: v for k, v in flown.items() if k not in (*later, "schema_version", "plume", "measurements")}
    old["bytes_sent"] = {k: v for k, v in flown["bytes_sent"].items() if k != "belief"}
    row = bench.row_from_record(SPEC, old)
    assert {k: str(v) for k, v in row.items()} == {
        k: str(v) for k, v in _row_before_the_typed_record(SPEC, old).items()
    }
    assert row["plume"] == SPEC.plume and row["recovery_bytes"] == "" and row["measurements_total"] == 0


def test_a_csv_row_reads_back_as_the_records_run(flown, tmp_path):
    path = tmp_path / "r.csv"
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerow(bench.row_from_record(SPEC, flown))
    (run,), failed = report.read_runs(path, tag="t")
    assert failed == 0
    assert run == runs.run_from_record(ResultRecord.from_json(flown), tag="t")


# ------------------------------------------------------------------------------------------ versions


@pytest.mark.parametrize("version", [0, 2, "1", None])
def test_a_record_of_an_unknown_schema_version_is_refused(flown, version):
    record = {**flown, "schema_version": version}
    with pytest.raises(RecordError, match=r"schema_version: .* not a version this gsl-swarm reads \(it reads 1\)"):
        ResultRecord.from_json(record)
    with pytest.raises(RecordError):
        bench.row_from_record(SPEC, record)


def test_a_record_with_an_unknown_or_a_missing_field_is_refused(flown):
    with pytest.raises(RecordError, match="new_field: is not a field of the record"):
        ResultRecord.from_json({**flown, "new_field": 1})
    with pytest.raises(RecordError, match="bytes_sent.extra: is not a field"):
        ResultRecord.from_json({**flown, "bytes_sent": {**flown["bytes_sent"], "extra": 1}})
    with pytest.raises(RecordError, match="error_m: expects float, got '0.1'"):
        ResultRecord.from_json({**flown, "error_m": "0.1"})
    with pytest.raises(RecordError, match="success: expects bool"):
        ResultRecord.from_json({**flown, "success": 1})
    with pytest.raises(RecordError, match="error_m: is missing"):
        ResultRecord.from_json({k: v for k, v in flown.items() if k != "error_m"})


def test_a_csv_with_a_column_of_a_newer_gsl_bench_is_refused(tmp_path):
    path = tmp_path / "new.csv"
    path.write_text(",".join((*COLUMNS, "novel_column")) + "\n")
    with pytest.raises(report.ReportError, match="unknown column novel_column"):
        report.read_runs(path, tag=None)


def test_every_committed_csv_is_read():
    paths = sorted((ROOT / "docs" / "results").rglob("*.csv"))
    assert paths
    for path in paths:
        with path.open(newline="") as fh:
            header = next(csv.reader(fh))
        report.check_header(path, header)
        tags = sorted({row.get("tag", "") or "" for row in csv.DictReader(path.open(newline=""))})
        found, _ = report.read_runs(path, tag=None, tags=tuple(tags))
        assert found, path


# ------------------------------------------------------------------------------------------ one record, many views


def _record_field_hint(path: str) -> object:
    """The type of the record field at a dotted path (through the nested parts)."""
    cls: object = ResultRecord
    hint: object = None
    for part in path.split("."):
        hints = typing.get_type_hints(cls)
        assert part in hints, f"{path}: {part} is not a field of {getattr(cls, '__name__', cls)}"
        hint = hints[part]
        cls = next((a for a in typing.get_args(hint) if is_dataclass(a)), hint)
    return hint


def test_every_csv_column_names_a_record_field():
    assert len(set(COLUMNS)) == len(COLUMNS)
    run_columns = {c.name for c in CSV_COLUMNS if c.field is None}
    assert run_columns == {"status", "tag", "overrides", "failure", "mismatch"}  # the run's, not its record's
    for column in CSV_COLUMNS:
        if column.field is not None:
            _record_field_hint(column.field)


def test_every_printed_key_is_a_record_field():
    assert set(SUMMARY_KEYS) <= {f.name for f in fields(ResultRecord)}


def test_every_row_has_every_column_and_only_those(flown):
    assert set(csv_cells(ResultRecord.from_json(flown))) == {c.name for c in CSV_COLUMNS if c.field}
    assert list(bench.failed_row(SPEC, "boom")) == list(COLUMNS)
    assert list(bench.row_from_record(SPEC, flown)) == list(COLUMNS)


def test_every_report_field_is_the_record_field_and_the_csv_column_of_its_name():
    by_name = {c.name: c for c in CSV_COLUMNS}
    run_hints = typing.get_type_hints(runs.Run)
    for f in fields(runs.Run):
        assert f.name in by_name, f"Run.{f.name} has no CSV column"
        if f.name == "tag":
            continue
        assert by_name[f.name].field == f.name, f"Run.{f.name} reads a column that is not the record's {f.name}"
        strip = lambda h: next((a for a in typing.get_args(h) if a is not type(None)), h)  # noqa: E731
        assert strip(run_hints[f.name]) == strip(_record_field_hint(f.name)), f.name


def test_every_record_field_is_documented_in_the_architecture():
    doc = (ROOT / "docs" / "architecture.md").read_text()
    section = doc[doc.index("## 7. The result record") : doc.index("## 8.")]
    for f in fields(ResultRecord):
        assert f"`{f.name}`" in section, f"docs/architecture.md §7 does not name the record's {f.name}"
    for name in COLUMNS:
        assert f"`{name}`" in section, f"docs/architecture.md §7 does not name the CSV column {name}"


def test_the_report_orders_methods_as_the_registry_does():
    assert method_names() == runs.METHOD_ORDER
    assert set(runs.METHOD_LABEL) == set(runs.METHOD_SHORT) == set(method_names())


@pytest.mark.parametrize(
    "name", ["SUCCESS_RADIUS_M", "CREDIBLE_MASS", "RECORD_SCHEMA_VERSION", "COLUMNS", "METHOD_ORDER"]
)
def test_a_record_constant_is_defined_once(name):
    defined = []
    for package in ("swarm", "world", "tools", "knowledge"):
        for path in sorted((ROOT / package).rglob("*.py")):
            tree = ast.parse(path.read_text())
            for node in tree.body:
                targets = node.targets if isinstance(node, ast.Assign) else [getattr(node, "target", None)]
                if any(isinstance(t, ast.Name) and t.id == name for t in targets):
                    defined.append(path.relative_to(ROOT).as_posix())
    assert len(defined) == 1, defined
