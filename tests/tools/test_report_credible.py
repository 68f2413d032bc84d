"""The credible-region columns (gsl-bench writes them, gsl-report tables them; older CSVs report as
before), gsl-report --compare-tags (settings paired trial by trial, McNemar's exact test) and
gsl-bench --preset (its overrides recorded, its name the rows' tag)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from swarm.errors import ConfigError
from tools import bench, report
from tools.batch import run_mission
from tools.mission import PRESETS

OLD_COLUMNS = tuple(c for c in bench.COLUMNS if c not in ("credible_area_m2", "credible_contains_source", "plume"))


def _row(seed, method="belief-sharing", error_m=0.1, success=True, tag="", area="", covers="", map_name="office"):
    row = {name: "" for name in bench.COLUMNS}
    row.update(
        status="ok",
        tag=tag,
        map=map_name,
        seed=seed,
        method=method,
        sensors="uncalibrated",
        robots=3,
        error_m=error_m,
        success=success,
        team_path_m=10.0 + seed,
        iterations=5,
        t_sim_s=100.0,
        overrides="{}",
        credible_area_m2=area,
        credible_contains_source=covers,
    )
    return row


def _write(path: Path, rows: list[dict], columns=bench.COLUMNS) -> Path:
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    return path


def _line(summary: str, start: str) -> str:
    found = [line for line in summary.splitlines() if line.startswith(start)]
    assert len(found) == 1, (start, summary)
    return found[0]


# ---------------------------------------------------------------------------------------------- credible columns


@pytest.fixture
def credible_csv(tmp_path):
    """BS on seeds 0–4: regions holding the source on 0, 1, 4, not on 2, none on 3 (cover 3/4);
    areas 1, 2, 3, –, 5 m² (median 2.5). MA: no region on any run."""
    covers = ["True", "True", "False", "", "True"]
    areas = [1.0, 2.0, 3.0, "", 5.0]
    rows = [_row(s, area=areas[s], covers=covers[s]) for s in range(5)]
    for s, row in enumerate(rows):
        row["declared"] = s != 1  # seed 1 succeeded on the MAP of a team that never declared
    rows += [_row(s, "measurement-aggregation", 0.7, False) for s in range(5)]
    return _write(tmp_path / "credible.csv", rows)


def test_credible_columns_are_read(credible_csv):
    runs, failed = report.read_runs(credible_csv, tag=None)
    bs = sorted((r for r in runs if r.method == "belief-sharing"), key=lambda r: r.seed)
    assert failed == 0
    assert [r.credible_contains_source for r in bs] == [True, True, False, None, True]
    assert [r.credible_area_m2 for r in bs] == [1.0, 2.0, 3.0, None, 5.0]
    s = report.group_summary(bs)
    assert (s["credible_k"], s["credible_n"], s["credible_area_median_m2"]) == (3, 4, 2.5)


def test_configuration_table_has_credible_cover_and_median_area(credible_csv, tmp_path):
    out = tmp_path / "docs"
    assert report.main([str(credible_csv), "--out", str(out)]) == 0
    summary = (out / "summary.md").read_text()
    assert "| median t_sim (s) | credible cover | median credible area (m²) | declared within 0.5 m |" in summary
    bs = _line(summary, "| office | uncalibrated | Belief Sharing | 5 |")
    assert bs.endswith("| 100.0 | 3/4 (75 %) | 2.50 | 4/5 |")  # all 5 succeed, 4 of them declared
    # a configuration with no region at all: no coverage to give, no area
    ma = _line(summary, "| office | uncalibrated | Measurement Aggregation | 5 |")
    assert ma.endswith("| 100.0 | – | – | 0/5 |")
    assert _line(summary, "| **all maps** | uncalibrated | Belief Sharing |").endswith("| 3/4 (75 %) | 2.50 | 4/5 |")


def test_an_old_csv_without_the_columns_reports_as_before(tmp_path):
    rows = [_row(s, error_m=0.1 * s, success=s < 3) for s in range(4)]
    path = _write(tmp_path / "old.csv", rows, OLD_COLUMNS)
    assert "credible_area_m2" not in path.read_text().splitlines()[0]
    runs, _ = report.read_runs(path, tag=None)
    assert all(r.credible_area_m2 is None and r.credible_contains_source is None for r in runs)
    out = tmp_path / "docs"
    assert report.main([str(path), "--out", str(out)]) == 0
    summary = (out / "summary.md").read_text()
    assert "credible" not in summary
    row = _line(summary, "| office | uncalibrated | Belief Sharing | 4 |")
    assert row == (
        "| office | uncalibrated | Belief Sharing | 4 | 0.15 | 0.08–0.23 | 3/4 | 75 % [30, 95] | 11.5 | 5.0 | 100.0 |"
    )
    # the same rows with the columns present but empty give the same table
    new = _write(tmp_path / "empty.csv", rows)
    assert report.main([str(new), "--out", str(tmp_path / "docs2")]) == 0
    assert _line((tmp_path / "docs2" / "summary.md").read_text(), "| office | uncalibrated | Belief Sharing |") == row


def test_a_bad_credible_flag_is_a_report_error(tmp_path, capsys):
    path = _write(tmp_path / "bad.csv", [_row(0, area=1.0, covers="maybe")])
    assert report.main([str(path), "--out", str(tmp_path / "docs")]) == 2
    assert "maybe" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------- --compare-tags


@pytest.fixture
def tagged_csv(tmp_path):
    """office/uncalibrated, seeds 0–9, both settings: BS under 'paper' succeeds on 0–7 (error 0.1),
    untagged on 0–1 (error 0.1 + 0.1·(s+1)): discordant pairs paper-only {2..7}, default-only none,
    so McNemar's exact p = 2 · 2^-6. MA fails everywhere under both (error 1.0, every Δ zero). A
    paper run of seed 10 has no untagged partner; an 'ablation' row is left out."""
    rows = []
    for s in range(10):
        rows.append(_row(s, error_m=0.1, success=s <= 7, tag="paper", area=2.0, covers="True"))
        rows.append(_row(s, error_m=round(0.1 + 0.1 * (s + 1), 4), success=s <= 1))
        rows += [_row(s, "measurement-aggregation", 1.0, False, tag=t) for t in ("paper", "")]
    rows.append(_row(10, error_m=0.1, success=True, tag="paper"))
    rows.append(_row(0, error_m=9.0, success=False, tag="ablation"))
    return _write(tmp_path / "tagged.csv", rows)


def test_paired_by_tag_statistics(tagged_csv):
    runs, failed = report.read_runs(tagged_csv, tag=None, tags=("paper", ""))
    assert failed == 0 and len(runs) == 41 and {r.tag for r in runs} == {"paper", ""}
    bs = [r for r in runs if r.method == "belief-sharing"]
    p = report.paired_statistics(bs, "paper", "", by="tag")
    assert p["pairs"] == 10
    assert (p["success_a"], p["success_b"], p["a_only"], p["b_only"], p["both"], p["neither"]) == (8, 2, 6, 0, 2, 2)
    assert p["mcnemar_p"] == pytest.approx(2 / 64)
    assert p["error_diff_median_m"] == pytest.approx(-0.55)
    # pairing by method stays within one setting: ten pairs per setting, twenty in all
    assert report.paired_statistics(runs)["pairs"] == 20


def test_compare_tags_tables_and_mcnemar(tagged_csv, tmp_path):
    out = tmp_path / "cmp"
    assert report.main([str(tagged_csv), "--out", str(out), "--compare-tags", "paper,"]) == 0
    summary = (out / "summary.md").read_text()
    assert "(settings 'paper' vs 'default')" in summary
    assert "| map | sensors | method | setting | n | median error (m) |" in summary
    assert _line(summary, "| office | uncalibrated | Belief Sharing | paper | 11 |").endswith(
        "| 10/10 (100 %) | 2.00 | 0/11 |"
    )
    assert _line(summary, "| office | uncalibrated | Belief Sharing | default | 10 |").endswith("| – | – | 0/10 |")
    assert "ablation" not in summary and "9.00" not in summary
    assert "## Settings compared, paired by trial: paper − default, 3 robots" in summary
    assert (
        "| office | uncalibrated | Belief Sharing | 10 | -0.550 | 10 / 0 | 0.00195 | 0.00195 | 8 / 2 | 6 | 0 | 2 | 2 "
        "| 0.0312 |" in summary
    )
    assert (
        "| office | uncalibrated | Measurement Aggregation | 10 | 0.000 | 0 / 0 | 1 | 1 | 0 / 0 | 0 | 0 | 0 | 10 | 1 |"
        in (summary)
    )
    assert "| **all maps** | uncalibrated | Belief Sharing | 10 | -0.550 |" in summary
    # the method comparison is made within each setting
    assert "## Paired: Belief Sharing − Measurement Aggregation, 3 robots, setting paper" in summary
    assert "## Paired: Belief Sharing − Measurement Aggregation, 3 robots, setting default" in summary
    for name in ("error_boxplot.png", "path_boxplot.png"):
        assert (out / name).stat().st_size > 0


@pytest.mark.parametrize(
    "argv, says",
    [
        (["--compare-tags", "paper"], "--compare-tags"),
        (["--compare-tags", "paper,paper"], "--compare-tags"),
        (["--compare-tags", "a,b,c"], "--compare-tags"),
        (["--compare-tags", "paper,", "--tag", "paper"], "--tag"),
        (["--compare-tags", "nosuch,"], "'nosuch'"),
    ],
)
def test_bad_compare_tags_exit_2(tagged_csv, tmp_path, capsys, argv, says):
    assert report.main([str(tagged_csv), "--out", str(tmp_path / "x"), *argv]) == 2
    err = capsys.readouterr().err
    assert says in err and len(err.strip().splitlines()) == 1


def test_parse_compare_tags():
    assert report.parse_compare_tags("paper,") == ("paper", "")
    assert report.parse_compare_tags(",paper") == ("", "paper")
    assert report.parse_compare_tags(" a , b ") == ("a", "b")
    with pytest.raises(ConfigError):
        report.parse_compare_tags("")


# ---------------------------------------------------------------------------------------------- gsl-bench


def _plan(tmp_path, *argv):
    args = bench.build_parser().parse_args(
        ["--maps", "warehouse", "--seeds", "0", "--methods", "belief-sharing", "--sensors", "uncalibrated"]
        + ["--out", str(tmp_path / "r.csv"), *argv]
    )
    return bench._plan(args)


def test_preset_overrides_are_applied_before_set_and_tag_the_rows(tmp_path):
    (spec,) = _plan(tmp_path, "--preset", "paper", "--set", "robot.max_iterations=12")
    assert spec.tag == "paper"
    overrides = dict(spec.overrides)
    assert overrides == {**PRESETS["paper"], "robot.max_iterations": 12}
    config = bench.mission_config(spec)
    assert config.robot.max_iterations == 12 and config.robot.stop_rule == "entropy"
    # an explicit --tag wins, '' included; the default preset tags nothing and overrides nothing
    assert _plan(tmp_path, "--preset", "paper", "--tag", "")[0].tag == ""
    assert _plan(tmp_path, "--preset", "paper", "--tag", "mine")[0].tag == "mine"
    (plain,) = _plan(tmp_path)
    assert (plain.tag, plain.overrides) == ("", ())
    assert plain.key() != spec.key()


def _fake_record(config, cache_dir=None):
    record = {
        "map": config.map,
        "seed": config.seed,
        "method": config.method,
        "sensors": config.sensors,
        "robots": config.robots,
        "true_source_xy_m": [1.0, 2.0],
        "declared_xy_m": [1.1, 2.0],
        "error_m": 0.1,
        "success": True,
        "declared": True,
        "team_path_m": 12.0,
        "iterations": config.robot.max_iterations,
        "t_sim_s": 50.0,
        "wall_s": 1.0,
        "final_entropy": 0.5,
        "credible_area_m2": 2.25 if config.seed == 0 else None,
        "credible_contains_source": True if config.seed == 0 else None,
        "bytes_sent": {"per_robot": [1, 2, 3], "total": 6},
        "messages_dropped": 0,
        "measurements": [4, 5, 6],
        "plume": config.plume,
    }
    return record, None


def _bench(out: Path, *argv) -> int:
    return bench.main(
        ["--maps", "warehouse", "--seeds", "0,1", "--methods", "belief-sharing", "--sensors", "uncalibrated"]
        + ["--jobs", "1", "--out", str(out), *argv]
    )


def test_preset_rows_and_default_rows_live_in_one_csv(tmp_path, monkeypatch):
    monkeypatch.setattr(bench, "run_mission", _fake_record)
    out = tmp_path / "r.csv"
    assert _bench(out, "--preset", "paper", "--set", "robot.max_iterations=12") == 0
    assert _bench(out) == 0
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 4
    assert list(rows[0])[-16:] == [
        "credible_area_m2",
        "credible_contains_source",
        "recovery_requests",
        "recovery_replies",
        "recovery_bytes",
        "share_timeouts",
        "belief_bytes",
        "mismatch",
        "model_map",
        "source_in_model_solid",
        "model_fit",
        "wind_fit",
        "link_range_m",
        "radio_unheard",
        "radio_relays",
        "radio_air_bytes",
    ]
    assert rows[0]["recovery_bytes"] == rows[0]["belief_bytes"] == ""  # the fake record has none
    paper = [r for r in rows if r["tag"] == "paper"]
    default = [r for r in rows if r["tag"] == ""]
    assert len(paper) == len(default) == 2
    assert json.loads(paper[0]["overrides"]) == {**PRESETS["paper"], "robot.max_iterations": 12}
    assert paper[0]["iterations"] == "12"
    assert json.loads(default[0]["overrides"]) == {}
    by_seed = {r["seed"]: r for r in default}
    assert (by_seed["0"]["credible_area_m2"], by_seed["0"]["credible_contains_source"]) == ("2.25", "True")
    assert (by_seed["1"]["credible_area_m2"], by_seed["1"]["credible_contains_source"]) == ("", "")
    # and gsl-report compares them
    docs = tmp_path / "docs"
    assert report.main([str(out), "--out", str(docs), "--compare-tags", "paper,"]) == 0
    assert "| warehouse | uncalibrated | Belief Sharing | 2 | 0.000 |" in (docs / "summary.md").read_text()


def test_appending_to_a_csv_without_the_new_columns_is_refused(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(bench, "run_mission", _fake_record)
    out = _write(tmp_path / "old.csv", [_row(0, map_name="warehouse")], OLD_COLUMNS + ("plume",))
    before = out.read_text()
    assert _bench(out) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "credible_area_m2, credible_contains_source" in err and "new file" in err
    assert len(err.strip().splitlines()) == 1
    assert out.read_text() == before
    with pytest.raises(ConfigError, match="credible_area_m2"):
        bench.RowWriter(out)
    # a sweep whose rows are all there appends nothing, so it still resumes (to nothing) in the old file
    _write(out, [_row(s, map_name="warehouse") for s in (0, 1)], OLD_COLUMNS + ("plume",))
    assert _bench(out) == 0


@pytest.mark.slow
def test_a_real_mission_fills_the_credible_columns(tmp_path, wind_cache_dir, builtin_winds, monkeypatch):
    flown = []

    def run_and_keep(config, cache_dir=None):
        record, mission = run_mission(config, cache_dir=cache_dir)
        flown.append(mission)
        return record, mission

    monkeypatch.setattr(bench, "run_mission", run_and_keep)
    out = tmp_path / "r.csv"
    argv = ["--seeds", "0", "--set", "max_time_s=30", "--preset", "paper", "--cache-dir", str(wind_cache_dir)]
    assert _bench(out, *argv) == 0
    (row,) = list(csv.DictReader(out.open()))
    assert row["status"] == "ok" and row["tag"] == "paper"
    assert json.loads(row["overrides"])["max_time_s"] == 30
    assert json.loads(row["overrides"])["robot.fusion.mode"] == PRESETS["paper"]["robot.fusion.mode"]
    # the columns are those of the lead robot's 90 % region, worked out here from the flown mission:
    # its cell count times the cell area, and whether the source's cell (floor of x/h, y/h) is one
    (mission,) = flown
    lead = next((r for r in mission.robots if r.estimate()[1]), mission.robots[0])
    cells = set(lead.credible_cells().tolist())
    h = mission.grid.cell_size_m
    x, y = (float(v) for v in mission.world.source_xy)
    source = int(mission.grid.index_grid()[int(y // h), int(x // h)])
    assert cells and source >= 0  # the source lies in a candidate cell
    assert float(row["credible_area_m2"]) == pytest.approx(len(cells) * h * h, abs=1e-4)
    assert row["credible_contains_source"] == str(source in cells)
    # the recovery columns of a real record (the paper preset: recovery off, nothing asked)
    assert (row["recovery_requests"], row["recovery_bytes"], row["share_timeouts"]) == ("0", "0", "0")
    assert int(row["belief_bytes"]) > 0
