"""gsl-bench and gsl-report: argument parsing, resume, failed runs, and the report's statistics."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from swarm.errors import ConfigError
from tools import bench, report
from tools.mission import MissionConfig, apply_overrides, parse_set

# ---------------------------------------------------------------------------------------------- --set


def test_set_parses_nested_keys_bools_and_numbers():
    overrides = parse_set(
        [
            "robot.estimator.lag_aware=true",
            "robot.allocation.alpha=2.0",
            "max_time_s=600",
            "robot.min_iterations=3",
            "sensor_file=some/file.toml",
        ]
    )
    assert overrides == {
        "robot.estimator.lag_aware": True,
        "robot.allocation.alpha": 2.0,
        "max_time_s": 600,
        "robot.min_iterations": 3,
        "sensor_file": "some/file.toml",
    }
    config = apply_overrides(MissionConfig(), overrides)
    assert config.robot.estimator.lag_aware is True
    assert config.robot.allocation.alpha == 2.0
    assert config.max_time_s == 600.0 and isinstance(config.max_time_s, float)
    assert config.robot.min_iterations == 3
    assert config.sensor_file == "some/file.toml"
    # untouched siblings keep their defaults
    assert config.robot.allocation.epsilon == MissionConfig().robot.allocation.epsilon


def test_set_changes_related_fields_together():
    # share_timeout_s must exceed goal_timeout_s: applying them one at a time would fail on the first
    config = apply_overrides(MissionConfig(), {"robot.goal_timeout_s": 100, "robot.share_timeout_s": 200})
    assert (config.robot.goal_timeout_s, config.robot.share_timeout_s) == (100.0, 200.0)


@pytest.mark.parametrize(
    "item, key",
    [
        ("robot.estimator.no_such_thing=1", "robot.estimator.no_such_thing"),
        ("nonsense=1", "nonsense"),
        ("max_time_s=abc", "max_time_s"),
        ("robot.estimator.lag_aware=3", "robot.estimator.lag_aware"),
        ("robot.min_iterations=2.5", "robot.min_iterations"),
        ("robot.allocation.alpha=0.5", "robot.allocation.alpha"),
        ("link_loss=2", "link_loss"),
        ("robot.allocation=1", "robot.allocation"),
        ("seed=4", "seed"),
    ],
)
def test_set_bad_key_or_value_exits_2_naming_the_key(item, key, tmp_path, capsys):
    rc = bench.main(["--maps", "warehouse", "--seeds", "0", "--set", item, "--out", str(tmp_path / "r.csv")])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1
    assert f"{key}:" in err
    assert not (tmp_path / "r.csv").exists()


def test_set_rejects_item_without_equals():
    with pytest.raises(ConfigError, match="key=value"):
        parse_set(["max_time_s"])


# ---------------------------------------------------------------------------------------------- lists


def test_seed_and_map_lists():
    assert bench.parse_int_list("0-4,7") == [0, 1, 2, 3, 4, 7]
    assert bench.parse_int_list("3") == [3]
    assert bench.parse_int_list("2,3,5,3") == [2, 3, 5]
    # the evaluation protocol's named sets: tuned on dev, reported on test, and they never overlap
    assert bench.parse_seeds("dev") == list(range(10))
    assert bench.parse_seeds("test") == list(range(100, 130))
    assert bench.parse_seeds("1-2") == [1, 2]
    for bad in ("", "a", "4-2", "1-x"):
        with pytest.raises(ConfigError, match="--seeds"):
            bench.parse_int_list(bad)
    assert bench.parse_name_list("office, warehouse", ["office", "warehouse", "wind_tunnel"], "--maps") == [
        "office",
        "warehouse",
    ]
    with pytest.raises(ConfigError, match="--methods"):
        bench.parse_name_list("belief-sharing,voting", ["belief-sharing"], "--methods")


def test_unknown_map_exits_2(tmp_path, capsys):
    assert bench.main(["--maps", "warehouse,atlantis", "--out", str(tmp_path / "r.csv")]) == 2
    assert "atlantis" in capsys.readouterr().err


def test_design_keeps_a_trials_configurations_together():
    specs = bench.design(
        ["office", "warehouse"],
        [0, 1],
        ["belief-sharing", "measurement-aggregation"],
        ["uncalibrated", "calibrated"],
        [3],
        "",
        {},
    )
    assert len(specs) == 16
    for start in range(0, 16, 4):
        trial = specs[start : start + 4]
        assert len({(s.map, s.seed) for s in trial}) == 1
        assert len({(s.method, s.sensors) for s in trial}) == 4


def test_a_failing_run_is_recorded_not_dropped(tmp_path, monkeypatch, capsys):
    def explode(config, cache_dir=None):
        raise RuntimeError("solver diverged")

    monkeypatch.setattr(bench, "run_mission", explode)
    out = tmp_path / "r.csv"
    rc = bench.main(
        [
            "--maps",
            "warehouse",
            "--seeds",
            "4",
            "--methods",
            "belief-sharing",
            "--sensors",
            "calibrated",
            "--jobs",
            "1",
            "--out",
            str(out),
        ]
    )
    assert rc == 1
    err = capsys.readouterr().err
    assert "seed=4" in err and "solver diverged" in err
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 1
    assert rows[0]["status"] == "failed" and "solver diverged" in rows[0]["failure"]
    assert (rows[0]["map"], rows[0]["seed"], rows[0]["sensors"]) == ("warehouse", "4", "calibrated")


# ---------------------------------------------------------------------------------------------- a real run


@pytest.mark.slow
def test_tiny_run_resumes_and_reports(tmp_path, wind_cache_dir, builtin_winds, monkeypatch):
    out = tmp_path / "results.csv"
    argv = [
        "--maps",
        "warehouse",
        "--seeds",
        "0",
        "--methods",
        "belief-sharing",
        "--sensors",
        "uncalibrated",
        "--jobs",
        "1",
        "--set",
        "max_time_s=60",
        "--tag",
        "tiny",
        "--out",
        str(out),
        "--cache-dir",
        str(wind_cache_dir),
    ]
    assert bench.main(argv) == 0
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 1
    row = rows[0]
    assert row["status"] == "ok" and row["tag"] == "tiny"
    assert (row["map"], row["seed"], row["method"], row["sensors"], row["robots"]) == (
        "warehouse",
        "0",
        "belief-sharing",
        "uncalibrated",
        "3",
    )
    assert json.loads(row["overrides"]) == {"max_time_s": 60}
    assert float(row["t_sim_s"]) <= 60.0 + 1e-9
    assert row["success"] in ("True", "False")
    assert int(row["bytes_sent_total"]) == sum(json.loads(row["bytes_sent_per_robot"]))
    for column in ("true_x_m", "true_y_m", "declared_x_m", "declared_y_m", "error_m", "team_path_m"):
        float(row[column])

    def must_not_run(config, cache_dir=None):
        raise AssertionError(f"resumed sweep re-ran {config.map} seed {config.seed}")

    monkeypatch.setattr(bench, "run_mission", must_not_run)
    assert bench.main(argv) == 0
    assert len(list(csv.DictReader(out.open()))) == 1

    docs = tmp_path / "docs"
    assert report.main([str(out), "--out", str(docs), "--tag", "tiny"]) == 0
    for name in ("error_boxplot.png", "path_boxplot.png", "summary.md"):
        assert (docs / name).stat().st_size > 0
    assert "| warehouse | uncalibrated | Belief Sharing | 1 |" in (docs / "summary.md").read_text()


# ---------------------------------------------------------------------------------------------- report


def _row(seed, method, error_m, success, tag="", status="ok", map_name="office", sensors="uncalibrated", plume=""):
    row = {name: "" for name in bench.COLUMNS}
    row.update(
        status=status,
        tag=tag,
        map=map_name,
        seed=seed,
        method=method,
        sensors=sensors,
        robots=3,
        error_m=error_m,
        success=success,
        team_path_m=10.0 + seed,
        iterations=5 + seed % 3,
        t_sim_s=100.0 + seed,
        bytes_sent_total=0,
        overrides="{}",
        plume=plume,
    )
    return row


@pytest.fixture
def synthetic_csv(tmp_path):
    """office/uncalibrated, seeds 0–9. BS error 0.1·s, MA error 0.1·s + 0.05·(s+1): BS is lower in
    every pair, Δ = −0.05·(s+1). BS succeeds on seeds 0–6 (7/10); MA on 0–3 and 9 (5/10):
    discordant pairs BS-only {4, 5, 6}, MA-only {9}."""
    rows = []
    for s in range(10):
        rows.append(_row(s, "belief-sharing", round(0.1 * s, 4), s <= 6))
        rows.append(_row(s, "measurement-aggregation", round(0.1 * s + 0.05 * (s + 1), 4), s <= 3 or s == 9))
    rows.append(_row(10, "belief-sharing", "", "", status="failed"))
    rows.append(_row(0, "belief-sharing", 99.0, False, tag="ablation"))
    path = tmp_path / "results.csv"
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=bench.COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    return path


def test_wilson_interval_known_values():
    lo, hi = report.wilson_interval(7, 10)
    assert lo == pytest.approx(0.3968, abs=1e-4) and hi == pytest.approx(0.8922, abs=1e-4)
    lo, hi = report.wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = report.wilson_interval(10, 10)
    assert lo == pytest.approx(0.7225, abs=1e-4) and hi == pytest.approx(1.0)


def test_paired_statistics_on_synthetic_rows(synthetic_csv):
    runs, failed = report.read_runs(synthetic_csv, tag="")
    assert failed == 1 and len(runs) == 20
    p = report.paired_statistics(runs)
    assert p["pairs"] == 10
    assert p["error_diff_median_m"] == pytest.approx(-0.275)
    assert (p["a_lower"], p["b_lower"]) == (10, 0)
    # all ten differences negative: both tests give 2 · 2^-10
    assert p["sign_p"] == pytest.approx(2 / 1024)
    assert p["wilcoxon_p"] == pytest.approx(2 / 1024)
    assert (p["success_a"], p["success_b"], p["a_only"], p["b_only"], p["both"], p["neither"]) == (7, 5, 3, 1, 4, 2)
    assert p["mcnemar_p"] == pytest.approx(0.625)


def test_report_writes_files_and_filters_tags(synthetic_csv, tmp_path, capsys):
    # two tags in the file and none chosen: refuse rather than mix an ablation into the baseline
    assert report.main([str(synthetic_csv), "--out", str(tmp_path / "mixed")]) == 2
    assert "--tag" in capsys.readouterr().err

    out = tmp_path / "docs"
    assert report.main([str(synthetic_csv), "--out", str(out), "--tag", ""]) == 0
    summary = (out / "summary.md").read_text()
    assert (out / "error_boxplot.png").stat().st_size > 0 and (out / "path_boxplot.png").stat().st_size > 0
    assert "1 failed runs excluded" in summary
    assert "| office | uncalibrated | Belief Sharing | 10 | 0.45 | 0.23–0.67 | 7/10 | 70 % [40, 89] |" in summary
    assert "| **all maps** | uncalibrated | Measurement Aggregation | 10 |" in summary
    assert (
        "| office | uncalibrated | 10 | -0.275 | 10 / 0 | 0.00195 | 0.00195 | 7 / 5 | 3 | 1 | 4 | 2 | 0.625 |"
        in summary
    )

    assert report.main([str(synthetic_csv), "--out", str(tmp_path / "abl"), "--tag", "ablation"]) == 0
    assert "| office | uncalibrated | Belief Sharing | 1 | 99.00 |" in (tmp_path / "abl" / "summary.md").read_text()


def _children(pid: int) -> list[int]:
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except (FileNotFoundError, ProcessLookupError, IndexError):
                continue
            if int(fields[1]) == pid:
                out.append(int(entry))
    return out


def test_sigterm_stops_the_sweep_and_its_workers(tmp_path, wind_cache_dir, builtin_winds):
    """SIGTERM is handled as Ctrl-C: exit 143, finished rows kept, and no worker left flying."""
    from swarm_helpers import wait_gone

    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "tools.bench",
            "--maps",
            "warehouse",
            "--seeds",
            "0-5",
            "--methods",
            "belief-sharing",
            "--sensors",
            "uncalibrated",
            "--jobs",
            "2",
            "--out",
            str(tmp_path / "r.csv"),
            "--cache-dir",
            str(wind_cache_dir),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        workers: list[int] = []
        while len(workers) < 2 and time.monotonic() < deadline and proc.poll() is None:
            workers = [c for c in _children(proc.pid) if "spawn_main" in open(f"/proc/{c}/cmdline").read()]
            time.sleep(0.1)  # polling the process table, with a deadline
        assert len(workers) == 2, "the pool's two workers never appeared"
        everything = _children(proc.pid)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 128 + signal.SIGTERM, err[-2000:]
    assert "interrupted" in err
    assert wait_gone(everything) == []


def test_report_keeps_plume_models_apart_and_pairs_them(tmp_path):
    """Rows of the same trial under two plume models are two runs, not a retry of one: both are
    kept, tabled apart, and compared pair by pair (same map, seed, sensors, method). Rows with
    an empty plume (files from before the axis) are exact."""
    rows = []
    for s in range(6):
        rows.append(_row(s, "belief-sharing", 0.1, True))  # exact, old style
        rows.append(_row(s, "belief-sharing", 0.1 + 0.2 * s, s < 2, plume="ddpm"))
    path = tmp_path / "plumes.csv"
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=bench.COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    runs, failed = report.read_runs(path, tag=None)
    assert failed == 0 and len(runs) == 12
    assert sorted({r.plume for r in runs}) == ["ddpm", "exact"]
    p = report.paired_statistics(runs, "exact", "ddpm", by="plume")
    # Δ = 0, −0.2, −0.4, … : five exact-lower pairs, one tie; successes 6 vs 2, exact-only on seeds 2–5
    assert p["pairs"] == 6 and (p["a_lower"], p["b_lower"]) == (5, 0)
    assert (p["success_a"], p["success_b"], p["a_only"], p["b_only"]) == (6, 2, 4, 0)
    assert p["mcnemar_p"] == pytest.approx(0.125)
    with pytest.raises(ValueError, match="paired by 'map'"):
        report.paired_statistics(runs, "office", "x", by="map")
    out = tmp_path / "out"
    assert report.main([str(path), "--out", str(out)]) == 0
    summary = (out / "summary.md").read_text()
    assert "Plume models: exact, ddpm." in summary
    assert "| office | uncalibrated | Belief Sharing | exact | 6 | 0.10 |" in summary
    assert "| office | uncalibrated | Belief Sharing | ddpm | 6 | 0.60 |" in summary
    assert "## Paired: plume exact − ddpm, 3 robots" in summary
    assert "| office | uncalibrated | Belief Sharing | 6 | -0.500 | 5 / 0 |" in summary
    assert (out / "error_boxplot.png").stat().st_size > 0
