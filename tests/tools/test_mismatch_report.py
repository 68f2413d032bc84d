"""The committed model-mismatch tables are what tools/mismatch_report.py makes of the committed
CSVs (docs/results/mismatch/README.md gives the commands)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tools.mismatch_report import read_rows, summary_markdown

ROOT = Path(__file__).resolve().parents[2]
MISMATCH = "docs/results/mismatch"
# summary file -> (the CSVs, the no-mismatch references), as the README's commands name them
REPORTS = {
    "dev-summary.md": ([f"{MISMATCH}/dev.csv"], []),
    "summary.md": (
        [f"{MISMATCH}/results.csv"],
        [
            "docs/results/results.csv",
            f"{MISMATCH}/no-mismatch.csv",
            "docs/results/paper-preset/results.csv",
            "docs/results/methods/baselines.csv",
        ],
    ),
}


@pytest.mark.parametrize("summary", sorted(REPORTS))
def test_a_committed_summary_regenerates_from_its_csvs(summary):
    csvs, refs = REPORTS[summary]
    rows = read_rows([ROOT / p for p in csvs])
    reference = read_rows([ROOT / p for p in refs])
    assert (ROOT / MISMATCH / summary).read_text() == summary_markdown(rows, reference, csvs, refs)


def test_the_readme_names_every_summary_and_its_command():
    readme = (ROOT / MISMATCH / "README.md").read_text()
    for summary, (csvs, refs) in REPORTS.items():
        assert summary in readme
        for path in csvs + refs:
            assert path in readme


def test_the_wind_fit_warning_table_counts_warned_runs_and_the_cover_of_the_rest():
    def row(seed, wind_fit, covers):
        return {
            "status": "ok",
            "tag": "ensemble-wind",
            "map": "lab",
            "seed": str(seed),
            "method": "belief-sharing",
            "sensors": "uncalibrated",
            "success": "True",
            "credible_contains_source": str(covers),
            "credible_area_m2": "0.5",
            "mismatch": "inlet-shift-1.0",
            "model_fit": "0.8",
            "wind_fit": wind_fit,
        }

    rows = [row(100, "0.2", False), row(101, "0.9", True), row(102, "0.95", False)]
    text = summary_markdown(rows, [], ["x.csv"], [])
    assert "| `inlet-shift-1.0` | 1/3 · 1/2 |" in text
    # without a wind fit there is no such table
    assert "wind fit's warning" not in summary_markdown([{**r, "wind_fit": ""} for r in rows], [], ["x.csv"], [])
