"""gsl-report with the field baselines: all four methods in one table and one figure, paired by
trial, and Belief Sharing paired against each other method; `gsl-bench --methods all`."""

from __future__ import annotations

import csv

import pytest

from tests.tools.test_bench_report import _row
from tools import bench, report
from tools.methods_figure import methods_table, paired_trials

METHODS = ("belief-sharing", "measurement-aggregation", "surge-cast", "infotaxis")


@pytest.fixture
def four_csv(tmp_path):
    """office/uncalibrated seeds 0–5: method k succeeds on seeds < 6 − k (6, 5, 4, 3 successes),
    error 0.1 + k; infotaxis lacks seed 5 (a failed row), so the paired comparison has 5 trials."""
    rows = []
    for s in range(6):
        for k, m in enumerate(METHODS):
            if m == "infotaxis" and s == 5:
                rows.append(_row(s, m, "", "", status="failed"))
                continue
            rows.append(_row(s, m, round(0.1 + k, 3), s < 6 - k))
    path = tmp_path / "four.csv"
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=bench.COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    return path


def test_the_methods_table_shows_every_method_on_the_trials_all_completed(four_csv):
    runs, failed = report.read_runs(four_csv, tag="")
    assert failed == 1
    paired = paired_trials(runs, list(METHODS))
    assert {r.seed for r in paired} == set(range(5)) and len(paired) == 20
    table = "\n".join(methods_table(runs))
    header = next(line for line in table.splitlines() if line.startswith("| map |"))
    assert all(report.METHOD_LABEL[m] in header for m in METHODS)
    office = next(line for line in table.splitlines() if line.startswith("| office | uncalibrated |"))
    cells = [c.strip() for c in office.split("|")[4:-1]]
    # seeds 0–4 only: 5, 5, 4, 3 successes of 5
    assert [c.split(" ")[0] for c in cells] == ["5/5", "5/5", "4/5", "3/5"]
    assert "0.10 m" in cells[0] and "3.10 m" in cells[3]


def test_two_methods_give_no_methods_table_or_figure(tmp_path):
    rows = [_row(s, m, 0.1, True) for s in range(3) for m in METHODS[:2]]
    path = tmp_path / "two.csv"
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=bench.COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    assert report.main([str(path), "--out", str(tmp_path / "out")]) == 0
    assert not (tmp_path / "out" / "methods.png").exists()
    assert "Methods side by side" not in (tmp_path / "out" / "summary.md").read_text()


def test_report_pairs_belief_sharing_with_each_method_and_draws_the_figure(four_csv, tmp_path):
    out = tmp_path / "out"
    assert report.main([str(four_csv), "--out", str(out)]) == 0
    summary = (out / "summary.md").read_text()
    for other in METHODS[1:]:
        assert f"## Paired: Belief Sharing − {report.METHOD_LABEL[other]}, 3 robots" in summary
    # Belief Sharing vs Infotaxis: 5 pairs (seed 5 failed), BS 5 successes, IT 3, BS only on seeds 3, 4
    section = summary.split("## Paired: Belief Sharing − Infotaxis")[1].split("\n## ")[0]
    office = next(line for line in section.splitlines() if line.startswith("| office |"))
    cells = [c.strip() for c in office.split("|")[1:-1]]
    assert cells[2] == "5" and cells[7] == "5 / 3" and (cells[8], cells[9]) == ("2", "0")
    assert (out / "methods.png").stat().st_size > 10_000


def test_bench_methods_all_plans_every_method(tmp_path):
    args = bench.build_parser().parse_args(
        ["--maps", "lab", "--seeds", "0", "--methods", "all", "--sensors", "calibrated", "--out", str(tmp_path / "x")]
    )
    assert sorted({s.method for s in bench._plan(args)}) == sorted(METHODS)
    default = bench.build_parser().parse_args(["--maps", "lab", "--seeds", "0", "--out", str(tmp_path / "y")])
    assert sorted({s.method for s in bench._plan(default)}) == sorted(METHODS[:2])
