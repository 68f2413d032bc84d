"""The committed results are reproducible: a sample of docs/results/results.csv rows (every map,
both methods, both sensor settings) regenerates field for field from the current code — a
restructure that changed behaviour, or a default that moved without regenerating the table,
fails here."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from tools.bench import RunSpec, run_one

RESULTS = Path(__file__).resolve().parents[2] / "docs" / "results" / "results.csv"
MACHINE_DEPENDENT = {"wall_s"}
SETTINGS = [
    ("belief-sharing", "uncalibrated"),
    ("measurement-aggregation", "calibrated"),
    ("belief-sharing", "calibrated"),
    ("measurement-aggregation", "uncalibrated"),
]


def committed_rows() -> list[dict]:
    with RESULTS.open(newline="") as fh:
        return [row for row in csv.DictReader(fh) if row["tag"] == "" and row["status"] == "ok"]


def sample() -> list[dict]:
    """Two settings per map, in turn, so that every map, both methods and both sensor settings are
    covered; in each, the committed trial with the shortest mission (the test stays short)."""
    rows, out = committed_rows(), []
    for i, map_name in enumerate(sorted({row["map"] for row in rows})):
        for method, sensors in (SETTINGS[(2 * i) % 4], SETTINGS[(2 * i + 1) % 4]):
            group = [r for r in rows if (r["map"], r["method"], r["sensors"]) == (map_name, method, sensors)]
            if group:
                out.append(min(group, key=lambda r: (float(r["t_sim_s"]), int(r["seed"]))))
    return out


def test_the_sample_covers_every_map_method_and_sensor_setting():
    rows, picked = committed_rows(), sample()
    for column in ("map", "method", "sensors"):
        assert {r[column] for r in picked} == {r[column] for r in rows}


@pytest.mark.slow
@pytest.mark.parametrize("want", sample(), ids=lambda r: f"{r['map']}-{r['seed']}-{r['method']}-{r['sensors']}")
def test_a_committed_row_regenerates(want, wind_cache_dir, builtin_winds):
    map_name, seed, method, sensors = want["map"], int(want["seed"]), want["method"], want["sensors"]
    got = run_one(RunSpec(map_name, seed, method, sensors, int(want["robots"]), tag=""), str(wind_cache_dir))
    assert got["status"] == "ok", got["failure"]
    differ = {k: (want[k], str(got[k])) for k in want if k not in MACHINE_DEPENDENT and str(got[k]) != want[k]}
    assert not differ, f"{map_name} seed {seed} {method} {sensors}: committed vs now {differ}"
