"""The credible region's spread is chosen on the dev kinds and seeds only
(benchmarks/sweep_region.py, docs/mismatch.md §8): the committed sweep holds dev data alone, its
table regenerates from its CSV, and the setting its rule picks is the one `--preset
ensemble-region` carries."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import sweep_region  # noqa: E402

from tools.bench import SEED_SETS, parse_seeds  # noqa: E402
from tools.mission import PRESETS  # noqa: E402
from tools.mission.mismatch import kind  # noqa: E402

SWEEP = ROOT / "docs" / "region" / "region-sweep.csv"


def _rows() -> list[dict]:
    return sweep_region.read_rows(SWEEP)


def test_the_sweep_holds_dev_seeds_and_dev_kinds_only():
    rows = _rows()
    assert rows
    assert {int(r["seed"]) for r in rows} <= set(parse_seeds(SEED_SETS["dev"]))
    assert all(kind(r["mismatch"]).split == "dev" for r in rows if r["mismatch"])
    assert {r["error"] for r in rows} == set(sweep_region.ERRORS)
    # every mission has a row for every (error, region_m), and region_m = 0 is unspread
    missions = {sweep_region.mission_key(r) for r in rows}
    scales = {(r["error"], float(r["region_m"])) for r in rows}
    assert len(rows) == len(missions) * len(scales)
    assert all(float(r["sigma_m"]) == 0.0 for r in rows if float(r["region_m"]) == 0.0)


def test_the_sweep_table_regenerates_from_its_csv():
    committed = SWEEP.with_suffix(".md").read_text().splitlines()
    assert committed == sweep_region.report(_rows(), "docs/region/region-sweep.csv")


def test_the_ensemble_region_preset_is_the_setting_the_rule_chose():
    preset = PRESETS["ensemble-region"]
    error = "net" if preset["robot.wind.region_net"] else "raw"
    assert sweep_region.choose(_rows()) == (error, preset["robot.wind.region_m"])
    # the preset is ensemble-walls and the spread: the same missions
    walls = PRESETS["ensemble-walls"]
    assert {k: v for k, v in preset.items() if not k.startswith("robot.wind.region")} == walls


def _synthetic(error: str, scale: float, none_held: int, kind_held: int) -> list[dict]:
    rows = []
    for group, held, n in (("", none_held, 20), ("inlet-slow", kind_held, 20)):
        for i in range(n):
            rows.append(
                {
                    "mismatch": group,
                    "map": "lab",
                    "seed": i,
                    "sensors": "uncalibrated",
                    "error": error,
                    "region_m": scale,
                    "area_m2": 0.1,
                    "contains": str(i < held),
                }
            )
    return rows


def test_the_rule_takes_the_pooled_cover_nearest_90_percent_with_no_mismatch_at_most_95():
    rows = []
    for error in sweep_region.ERRORS:
        rows += _synthetic(error, 0.0, 17, 10)  # pooled 67.5 %
        rows += _synthetic(error, 0.5, 18, 17)  # 87.5 %
        rows += _synthetic(error, 1.0, 20, 16)  # 90 %, but no mismatch 100 %: refused
        rows += _synthetic(error, 2.0, 19, 19)  # 95 %
    assert sweep_region.best_scale(rows, "net") == 0.5
    assert sweep_region.choose(rows) == ("net", 0.5)  # a tie between the formulas goes to net
    rows += _synthetic("raw", 0.4, 18, 18)  # 90 %: raw's best, its worst group 90 % against net's 85 %
    assert sweep_region.choose(rows) == ("raw", 0.4)
