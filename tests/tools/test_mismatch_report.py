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
