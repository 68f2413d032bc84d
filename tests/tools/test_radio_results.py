"""The committed radio table (docs/results/radio/README.md) is what benchmarks/bench_radio.py makes
of the committed CSV alone, and its rows are paired trials on the held-back test seeds."""

from __future__ import annotations

import argparse
import csv
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import bench_radio  # noqa: E402

RADIO = ROOT / "docs" / "results" / "radio"


def _rows() -> list[dict]:
    with (RADIO / "radio.csv").open(newline="") as fh:
        return [r for r in csv.DictReader(fh) if r["status"] == "ok"]


def test_the_radio_report_regenerates_from_its_committed_csv():
    committed = (RADIO / "README.md").read_text().splitlines()
    command = re.search(r"bench_radio\.py (.*?)` \((\d{4}-\d\d-\d\d), 2-core machine\)", committed[2])
    flags = dict(re.findall(r"--([\w-]+) (\S+)", command.group(1)))
    args = argparse.Namespace(
        teams=flags["teams"],
        seeds=flags["seeds"],
        maps=flags["maps"],
        ranges=flags["ranges"],
        wall_factor=float(flags["wall-factor"]),
        out=flags["out"],
    )
    assert bench_radio.report(_rows(), args, command.group(2)) == committed


def test_the_radio_rows_are_paired_trials_on_the_held_back_seeds():
    rows = _rows()
    assert rows and all(100 <= int(r["seed"]) <= 129 for r in rows)
    for team in {r["robots"] for r in rows}:
        trials: dict[str, set] = {}
        for r in rows:
            if r["robots"] == team:
                trials.setdefault(r["tag"], set()).add((r["map"], r["seed"]))
        assert set(trials) == {"full", "range-4m", "range-2m"}, team
        assert len({frozenset(t) for t in trials.values()}) == 1, team  # every radio flies the same trials
    for r in rows:  # the row says its radio, and a radio's counters are there exactly when it had one
        ranged = r["tag"] != "full"
        assert (r["link_range_m"] != "") == ranged and (r["radio_relays"] != "") == ranged


def _readme_cells() -> dict[tuple[str, str], list[str]]:
    cells = {}
    for line in (RADIO / "README.md").read_text().splitlines():
        parts = [c.strip() for c in line.strip("|").split("|")]
        if len(parts) == 13 and parts[0].isdigit():
            cells[parts[0], parts[1]] = parts
    return cells


def test_the_radio_summary_in_the_docs_quotes_the_regenerated_table():
    """docs/radio.md's summary table: success, time against full and air bytes of each team, as the
    README (regenerated above) has them."""
    cells = _readme_cells()
    doc = (ROOT / "docs" / "radio.md").read_text()
    quoted = [line for line in doc.splitlines() if re.match(r"^\| \d+ \| \d+/\d+ \|", line)]
    assert len(quoted) == len({team for team, _ in cells})
    for line in quoted:
        team, full, r4, r2, times, air = (c.strip() for c in line.strip("|").split("|"))
        tags = ("full", "range-4m", "range-2m")
        assert [full, r4, r2] == [cells[team, t][3].split(" =")[0] for t in tags], line
        assert times == f"{cells[team, 'range-4m'][7]} / {cells[team, 'range-2m'][7]}", line
        assert air == " / ".join(cells[team, t][9] for t in tags), line
    rows = _rows()
    at_limit = {
        t: sum(r["robots"] == t and r["tag"] == "range-2m" and float(r["t_sim_s"]) >= 900 for r in rows)
        for t in ("16", "32")
    }
    said = re.search(r"(\d+) and (\d+) of the 10 missions run to the 900 s limit", " ".join(doc.split()))
    assert said and {"16": int(said.group(1)), "32": int(said.group(2))} == at_limit
