"""--plume on the mission tools: ddpm flies a mission from the committed checkpoint; a bad name is
a config error (exit 2) naming the key."""

from __future__ import annotations

import json

import pytest

from tools.bench import main as bench_main
from tools.gsl_run import main as gsl_run


def test_gsl_run_with_the_ddpm_returns_a_record(wind_cache_dir, builtin_winds, capsys):
    pytest.importorskip("torch")
    rc = gsl_run(
        [
            "--map",
            "warehouse",
            "--seed",
            "1",
            "--max-time-s",
            "40",
            "--plume",
            "ddpm",
            "--json",
            "--cache-dir",
            str(wind_cache_dir),
        ]
    )
    assert rc == 0
    record = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert record["plume"] == "ddpm" and record["map"] == "warehouse"
    assert record["t_sim_s"] <= 40.0 + 1e-9 and sum(record["measurements"]) > 0


@pytest.mark.parametrize(
    "tool, argv",
    [
        (gsl_run, ["--plume", "cnn"]),
        (bench_main, ["--plume", "exact,cnn", "--seeds", "0", "--maps", "office"]),
    ],
)
def test_bad_plume_value_exits_2_naming_the_key(tool, argv, capsys, tmp_path):
    capsys.readouterr()
    rc = tool(argv + (["--out", str(tmp_path / "r.csv")] if tool is bench_main else []))
    err = capsys.readouterr().err
    assert rc == 2
    assert "plume" in err and "cnn" in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r.csv").exists()
