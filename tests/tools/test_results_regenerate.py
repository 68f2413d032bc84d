"""The committed results are reproducible: a seeded random sample of the rows of every results CSV
that the current code should reproduce (docs/results/README.md: the design, the field's
baselines, the link-loss experiment, the second sensor type, the paper's preset) regenerates
field for field — a restructure that changed behaviour, or a default that moved without
regenerating a table, fails here.

Each row is flown again from its own identity and settings (its ``tag`` and ``overrides`` columns,
as gsl-bench and benchmarks/bench_linkloss.py wrote them) through tools.bench.run_one, as gsl-bench
flies it. The sample is stratified: each CSV's settings (tag, method, sensors) are visited in a
seeded random order, one random row from each in turn, so that a CSV's few rows spread over its
settings. Rows whose mission took more than MAX_ROW_WALL_S when committed are left out of the
draw, to keep the test's cost bounded (the sample's committed wall time is checked below)."""

from __future__ import annotations

import csv
import json
import random
from pathlib import Path

import pytest

from tools.bench import RunSpec, run_one

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "docs" / "results"
# the CSVs at the current defaults, and how many of their rows to regenerate
CSVS = {
    "results.csv": 4,  # the design: one row of each method × sensors setting
    "methods/baselines.csv": 4,  # surge-cast and infotaxis, each sensor setting
    "linkloss/linkloss.csv": 3,
    "tgs2600/results.csv": 2,
    "paper-preset/results.csv": 2,
    # the mismatch design's single-model rows (an ensemble row would solve up to 5 winds cold in CI)
    "mismatch/results.csv": 2,
    "slam/results.csv": 1,  # the worked SLAM map as saved (docs/maps.md)
    "gaden/results.csv": 1,  # the GADEN scenario built like a real one and its CFD import
    "faults/faults.csv": 2,  # a faulty robot, plain and robust fusion (drawn last: the others' sample stays)
    "radio/radio.csv": 1,  # a radio of limited range (drawn after the faults: the others' sample stays)
}
SEED = 25  # issue 25
MACHINE_DEPENDENT = {"wall_s"}
# CSVs flown before the safety net asked only for what a peer's state says it published (issue
# 29): their missions are loss-free, and the polls they count for a peer still on its way never
# had a reply, so nothing else in a row depended on them; today's code asks nothing there. Such
# a row regenerates field for field but for these columns, which are now zero
# (docs/results/README.md, recovery).
POLLED_BEFORE_ISSUE_29 = {
    "results.csv",
    "methods/baselines.csv",
    "tgs2600/results.csv",
    "paper-preset/results.csv",
    "mismatch/results.csv",
    "slam/results.csv",
    "gaden/results.csv",
}
POLL_COLUMNS = {"recovery_requests": "0", "recovery_bytes": "0"}
MAX_ROW_WALL_S = 8.0  # a committed row's wall time, above which it is not drawn
BUDGET_WALL_S = 60.0  # the whole sample's committed wall time (on 2 cores)


# rows of a CSV the sample may draw (all of them but where named here)
DRAWABLE = {"mismatch/results.csv": lambda row: row["tag"] == ""}


def committed_rows(name: str) -> list[dict]:
    with (RESULTS / name).open(newline="") as fh:
        keep = DRAWABLE.get(name, lambda row: True)
        return [row for row in csv.DictReader(fh) if row["status"] == "ok" and keep(row)]


def setting(row: dict) -> tuple[str, str, str]:
    return row["tag"], row["method"], row["sensors"]


def sample() -> list[tuple[str, dict]]:
    """(CSV, committed row) pairs, the same on every run: one random.Random(SEED) draws them all."""
    rng = random.Random(SEED)
    picked = []
    for name, k in CSVS.items():
        rows = [r for r in committed_rows(name) if float(r["wall_s"]) <= MAX_ROW_WALL_S]
        by_setting: dict[tuple[str, str, str], list[dict]] = {}
        for row in rows:
            by_setting.setdefault(setting(row), []).append(row)
        order = sorted(by_setting)
        rng.shuffle(order)
        for i in range(k):
            pool = by_setting[order[i % len(order)]]
            picked.append((name, pool.pop(rng.randrange(len(pool)))))
    return picked


def spec_of(row: dict) -> RunSpec:
    overrides = tuple(sorted(json.loads(row["overrides"] or "{}").items()))
    return RunSpec(
        row["map"],
        int(row["seed"]),
        row["method"],
        row["sensors"],
        int(row["robots"]),
        tag=row["tag"],
        overrides=overrides,
        plume=row["plume"] or "exact",
        mismatch=row.get("mismatch", ""),
    )


def _id(pair: tuple[str, dict]) -> str:
    name, r = pair
    tag = f"-{r['tag']}" if r["tag"] else ""
    kind = f"-{r['mismatch']}" if r.get("mismatch") else ""
    return f"{name.split('/')[0].removesuffix('.csv')}-{r['map']}{kind}-{r['seed']}-{r['method']}-{r['sensors']}{tag}"


def test_the_sample_draws_from_every_csv_and_its_settings_within_the_budget():
    picked = sample()
    assert picked == sample()  # seeded: the same rows every run
    for name, k in CSVS.items():
        rows = [r for n, r in picked if n == name]
        settings = {setting(r) for r in committed_rows(name)}
        assert len(rows) == k and len({(r["map"], r["seed"], setting(r)) for r in rows}) == k
        # as many settings as rows where the CSV has them: the design's and the baselines' four each
        assert len({setting(r) for r in rows}) == min(k, len(settings))
    assert sum(float(r["wall_s"]) for _, r in picked) <= BUDGET_WALL_S
    # every committed row's settings rebuild the spec it was flown from
    for _, row in picked:
        assert json.loads(json.dumps(dict(spec_of(row).overrides), sort_keys=True)) == json.loads(row["overrides"])


@pytest.mark.slow
@pytest.mark.parametrize("pair", sample(), ids=_id)
def test_a_committed_row_regenerates(pair, wind_cache_dir, builtin_winds, monkeypatch):
    name, want = pair
    monkeypatch.chdir(ROOT)  # overrides name files relative to the repository (sensor_file=configs/...)
    got = run_one(spec_of(want), str(wind_cache_dir))
    assert got["status"] == "ok", got["failure"]
    if name in POLLED_BEFORE_ISSUE_29:
        assert want["link_loss"] == "0.0" and want.get("recovery_replies", "0") == "0"
        want = {**want, **{k: v for k, v in POLL_COLUMNS.items() if k in want}}
    differ = {k: (want[k], str(got.get(k))) for k in want if k not in MACHINE_DEPENDENT and str(got.get(k)) != want[k]}
    assert not differ, f"{_id(pair)} in {name}: committed vs now {differ}"
