"""The committed faulty-robot tables (docs/results/faults/README.md, test seeds, and dev/README.md,
dev seeds) are what benchmarks/bench_faults.py makes of the committed CSVs alone: every number of
them regenerates. The test rows are paired trials on the held-back seeds, nothing tuned on them."""

from __future__ import annotations

import argparse
import csv
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import bench_faults  # noqa: E402

FAULTS = ROOT / "docs" / "results" / "faults"
SETS = {"faults": ("100-129", FAULTS), "dev": ("0-9", FAULTS / "dev")}


def _rows(out: Path) -> list[dict]:
    with (out / "faults.csv").open(newline="") as fh:
        return [r for r in csv.DictReader(fh) if r["status"] == "ok"]


@pytest.mark.parametrize("name", sorted(SETS))
def test_the_faults_report_regenerates_from_its_committed_csv(name):
    seeds, out = SETS[name]
    committed = (out / "README.md").read_text().splitlines()
    date = re.search(r"\((\d{4}-\d\d-\d\d), 2-core machine\)", committed[2]).group(1)
    args = argparse.Namespace(seeds=seeds, out=str(out.relative_to(ROOT)), faulty=1, teams="3")
    assert bench_faults.report(_rows(out), args, date) == committed


def test_the_faults_rows_are_paired_trials_on_the_held_back_seeds():
    rows = _rows(FAULTS)
    assert rows and all(100 <= int(r["seed"]) <= 129 for r in rows)
    trials = {}
    for r in rows:
        trials.setdefault(r["tag"], set()).add((r["map"], r["seed"]))
    assert len(trials) == len(bench_faults.FAULTS) * len(bench_faults.FUSIONS)
    assert len({frozenset(t) for t in trials.values()}) == 1  # every cell flies the same trials
