"""The committed delta-belief table (docs/delta/summary.md) is what benchmarks/bench_delta.py makes
of the committed CSV (docs/delta/delta.csv) alone: every number of it regenerates. The missions
are paired trials on the held-back test seeds, each with whole and with delta beliefs."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import bench_delta  # noqa: E402

DELTA = ROOT / "docs" / "delta"


def test_the_delta_summary_regenerates_from_the_committed_csv():
    rows = bench_delta.read_rows(DELTA / "delta.csv")
    assert rows, "no committed delta runs"
    assert bench_delta.summary(rows) == (DELTA / "summary.md").read_text()


def test_the_delta_rows_are_paired_trials_on_held_back_seeds_within_the_kl_bound():
    rows = bench_delta.read_rows(DELTA / "delta.csv")
    assert all(100 <= int(r["seed"]) <= 129 for r in rows)  # the test seeds; nothing tuned on them
    keys = {(r["map"], r["seed"], r["link_loss"], r["delta"]) for r in rows}
    assert len(keys) == len(rows)
    for m, s, loss, delta in keys:
        assert (m, s, loss, "False" if delta == "True" else "True") in keys  # each trial both ways
    assert all(float(r["delta_kl_max"]) <= 8e-7 for r in rows if r["delta_kl_max"])
    assert all(r["deltas_sent"] == "0" for r in rows if r["delta"] == "False")
