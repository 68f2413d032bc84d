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
# (map, seed, method, sensors): short missions of the committed design that cover its axes
SAMPLE = [("office", 11, "belief-sharing", "uncalibrated"), ("office", 27, "measurement-aggregation", "calibrated"),
          ("warehouse", 23, "belief-sharing", "calibrated"), ("warehouse", 29, "measurement-aggregation", "uncalibrated"),
          ("wind_tunnel", 1, "belief-sharing", "uncalibrated"), ("wind_tunnel", 15, "measurement-aggregation", "calibrated")]
MACHINE_DEPENDENT = {"wall_s"}


def committed_row(map_name: str, seed: int, method: str, sensors: str) -> dict:
    with RESULTS.open(newline="") as fh:
        for row in csv.DictReader(fh):
            if (row["map"], int(row["seed"]), row["method"], row["sensors"], row["tag"]) == (
                    map_name, seed, method, sensors, ""):
                return row
    raise AssertionError(f"{RESULTS} has no row for {map_name} seed {seed} {method} {sensors}")


@pytest.mark.slow
@pytest.mark.parametrize("map_name, seed, method, sensors", SAMPLE)
def test_a_committed_row_regenerates(map_name, seed, method, sensors, wind_cache_dir, builtin_winds):
    want = committed_row(map_name, seed, method, sensors)
    got = run_one(RunSpec(map_name, seed, method, sensors, int(want["robots"]), tag=""), str(wind_cache_dir))
    assert got["status"] == "ok", got["failure"]
    differ = {k: (want[k], str(got[k])) for k in want if k not in MACHINE_DEPENDENT and str(got[k]) != want[k]}
    assert not differ, f"{map_name} seed {seed} {method} {sensors}: committed vs now {differ}"
