"""The committed results say what their CSVs say: every gsl-report summary regenerates, text for
text, from the CSVs it names; the link-loss table regenerates from its rows; and the numbers the
README and docs/results/README.md quote (successes, covers, medians, paired counts, Wilson
intervals, McNemar p-values, the link-loss time ratios, wall times) are recomputed from the
committed rows. No mission flies: this reads files only.

A quoted number is found by a regex on the words around it, so a reworded sentence fails here
loudly (the regex names it) rather than passing unchecked."""

from __future__ import annotations

import csv
import importlib.util
import math
import re
import statistics
from functools import cache
from pathlib import Path

import pytest

from tools import report
from tools.runs import wilson_interval

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
MAPS = ("lab", "office", "warehouse", "wind_tunnel")
BS, MA = "belief-sharing", "measurement-aggregation"


# ------------------------------------------------------------------------------------------ helpers
@cache
def rows_of(relative: str) -> tuple[dict, ...]:
    """The completed rows of a committed CSV under docs/results."""
    with (RESULTS / relative).open(newline="") as fh:
        return tuple(r for r in csv.DictReader(fh) if r["status"] == "ok")


def pick(rows, **where) -> list[dict]:
    return [r for r in rows if all(r[k] == v for k, v in where.items())]


def flag(row: dict, column: str) -> bool:
    return row[column] == "True"


def count(rows, column: str = "success") -> int:
    return sum(flag(r, column) for r in rows)


def median(rows, column: str) -> float:
    return statistics.median(float(r[column]) for r in rows)


def pct(k: int, n: int) -> str:
    return f"{100 * k / n:.0f}"


def wilson_pct(k: int, n: int) -> tuple[int, int]:
    lo, hi = wilson_interval(k, n)
    return round(100 * lo), round(100 * hi)


def paired(a_rows, b_rows, key=("map", "seed")) -> tuple[int, int, float]:
    """Trials where only a succeeds, only b, and McNemar's exact p (the report's own test)."""
    a = {tuple(r[k] for k in key): flag(r, "success") for r in a_rows}
    b = {tuple(r[k] for k in key): flag(r, "success") for r in b_rows}
    assert a.keys() == b.keys()
    a_only = sum(a[t] and not b[t] for t in a)
    b_only = sum(b[t] and not a[t] for t in a)
    from scipy import stats

    p = float(stats.binomtest(a_only, a_only + b_only, 0.5).pvalue) if a_only + b_only else 1.0
    return a_only, b_only, p


def quoted(text: str, pattern: str, where: str) -> tuple[str, ...]:
    """The groups of the one match of ``pattern`` (whitespace in it matches any run of whitespace,
    line breaks included)."""
    found = re.findall(re.sub(r"(\\s\+|\s)+", r"\\s+", pattern), text)
    assert len(found) == 1, f"{where}: expected one sentence matching {pattern!r}, found {len(found)}"
    return found[0] if isinstance(found[0], tuple) else (found[0],)


def table_rows(text: str, header_start: str) -> dict[tuple[str, str], list[str]]:
    """The body of every markdown table whose header starts with ``header_start``, by its first two
    cells (bold markers dropped)."""
    out, inside = {}, False
    for line in text.splitlines():
        if line.startswith(header_start):
            inside = True
            continue
        if inside and line.startswith("|---"):
            continue
        if inside and line.startswith("| "):
            cells = [c.strip().replace("**", "") for c in line.strip().strip("|").split("|")]
            assert (cells[0], cells[1]) not in out, f"two rows labelled {cells[:2]}"
            out[(cells[0], cells[1])] = cells[2:]
        else:
            inside = False
    return out


def success_cell(rows) -> str:
    return f"{count(rows)}/{len(rows)} = {pct(count(rows), len(rows))} %"


def cover_cell(rows) -> str:
    held = [r for r in rows if r["credible_contains_source"]]
    k = count(held, "credible_contains_source")
    return f"{k}/{len(held)} = {pct(k, len(held))} %"


def design_cells(rows) -> list[str]:
    """One row of the results README's tables: per map, success, cover, median area, path, time."""
    per_map = [f"{count(pick(rows, map=m))}/{len(pick(rows, map=m))}" for m in MAPS]
    return per_map + [
        success_cell(rows),
        cover_cell(rows),
        f"{median(rows, 'credible_area_m2'):.2f}",
        f"{median(rows, 'team_path_m'):.1f}",
        f"{median(rows, 't_sim_s'):.0f}",
    ]


def design(method: str, sensors: str) -> list[dict]:
    return pick(rows_of("results.csv"), method=method, sensors=sensors)


@pytest.fixture(scope="module")
def results_readme() -> str:
    return (RESULTS / "README.md").read_text()


@pytest.fixture(scope="module")
def readme() -> str:
    return (ROOT / "README.md").read_text()


# ------------------------------------------------------------------------ summaries, regenerated
# (summary under docs/results, the CSVs it reads, --tag, --compare-tags, the CSV path as its header
# names it when the file has moved since)
SUMMARIES = [
    ("summary.md", ["results.csv"], None, None, None),
    ("paper-preset/summary.md", ["results.csv", "paper-preset/results.csv"], None, ("paper", ""), None),
    ("tgs2600/summary.md", ["tgs2600/results.csv"], None, None, None),
    ("methods/summary.md", ["results.csv", "methods/baselines.csv"], None, None, None),
    ("maps/summary.md", ["maps/results.csv"], None, None, None),
    ("slam/summary.md", ["slam/results.csv"], None, None, None),
    ("gaden/summary.md", ["gaden/results.csv"], None, None, None),
    ("swing/summary.md", ["swing/results.csv"], None, ("swing", "ensemble-region"), None),
    ("probes/summary.md", ["probes/results.csv"], None, ("ensemble-region", ""), None),
    ("history/summary-seeds0-29.md", ["history/results-seeds0-29.csv"], None, None, "results.csv"),
    ("history/summary-test-kappa0.5.md", ["history/results-test-kappa0.5.csv"], None, None, "results.csv"),
    (
        "history/tgs2600-summary-test-kappa0.5.md",
        ["history/tgs2600-test-kappa0.5.csv"],
        "tgs2600",
        None,
        "tgs2600/results.csv",
    ),
    (
        "ddpm/report-seeds0-29/summary.md",
        ["history/results-seeds0-29.csv", "ddpm/ddpm-seeds0-29.csv"],
        None,
        None,
        None,
    ),
    ("ddpm/report-seeds30-59/summary.md", ["ddpm/exact-seeds30-59.csv", "ddpm/ddpm-seeds30-59.csv"], None, None, None),
] + [
    (f"ablations/{tag}/summary.md", ["ablations.csv"], tag, None, None)
    for tag in sorted(p.name for p in (RESULTS / "ablations").iterdir() if (p / "summary.md").exists())
]
# ddpm/report-seeds0-29's title still names the seeds 0–29 design's CSV by its name before it moved
# to history/ (its "Generated by" line was updated by hand, the title was not): the title is
# compared with that old name
RENAMED_TITLES = {"ddpm/report-seeds0-29/summary.md": ("results-seeds0-29.csv", "results.csv")}


@pytest.mark.parametrize("summary, sources, tag, settings, named", SUMMARIES, ids=[s[0] for s in SUMMARIES])
def test_a_committed_summary_regenerates_from_its_csvs(summary, sources, tag, settings, named, monkeypatch):
    monkeypatch.chdir(ROOT)  # the summaries name their CSVs relative to the repository
    paths = [Path("docs/results") / s for s in sources]
    runs, failed = report.read_runs(paths, tag, settings)
    as_named = paths if named is None else [Path("docs/results") / named]
    text = report.summary_markdown(runs, failed, as_named if len(as_named) > 1 else as_named[0], tag, settings)
    if summary in RENAMED_TITLES:
        new, old = RENAMED_TITLES[summary]
        first, rest = text.split("\n", 1)
        text = first.replace(new, old) + "\n" + rest
    want = (RESULTS / summary).read_text()
    assert text.rstrip("\n").splitlines() == want.rstrip("\n").splitlines()


def test_the_link_loss_table_regenerates_from_its_rows():
    path = ROOT / "benchmarks" / "bench_linkloss.py"
    spec = importlib.util.spec_from_file_location("benchmark_bench_linkloss", path)
    bench_linkloss = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench_linkloss)
    rows = [dict(r) for r in rows_of("linkloss/linkloss.csv")]
    base = {(r["map"], r["seed"]): r for r in rows if r["tag"] == "loss-0"}
    text = (RESULTS / "linkloss" / "README.md").read_text()
    committed = [line for line in text.splitlines() if re.match(r"\| (loss|burst|partition)-", line)]
    names = [line.split("|")[1].strip() for line in committed]
    tags = {r["tag"] for r in rows}
    assert set(names) == tags and "swarm" not in " ".join(names)
    swarm_table = text.index("## The swarm confirms")
    batch_lines = [line for line in committed if text.index(line) < swarm_table]
    assert len(batch_lines) == len(tags)
    for line in batch_lines:
        name = line.split("|")[1].strip()
        assert bench_linkloss.point_row(name, [r for r in rows if r["tag"] == name], base) == line


# --------------------------------------------------------------------------- README.md's numbers
def linkloss_ratio(tag: str) -> float:
    """Median mission time of a point over the median loss-free time of the same trials."""
    rows = rows_of("linkloss/linkloss.csv")
    base = {(r["map"], r["seed"]): float(r["t_sim_s"]) for r in pick(rows, tag="loss-0")}
    sel = pick(rows, tag=tag)
    return median(sel, "t_sim_s") / statistics.median(base[(r["map"], r["seed"])] for r in sel)


def test_the_readmes_headline_numbers(readme):
    where = "README.md"
    bs_u, bs_c, ma_u, ma_c = (
        design(BS, "uncalibrated"),
        design(BS, "calibrated"),
        design(MA, "uncalibrated"),
        design(MA, "calibrated"),
    )
    tgs = rows_of("tgs2600/results.csv")
    k, n = quoted(
        readme, r"uncalibrated sensors localizes the source within 0\.5 m in \*\*(\d+)/(\d+)\*\* trials", where
    )
    assert (int(k), int(n)) == (count(bs_u), len(bs_u))
    k, n = quoted(readme, r"with calibrated sensors in (\d+)/(\d+), with a second sensor type", where)
    assert (int(k), int(n)) == (count(bs_c), len(bs_c))
    k, n = quoted(readme, r"\(TGS2600\) in (\d+)/(\d+);", where)
    assert (int(k), int(n)) == (count(tgs), len(tgs))
    u, c = quoted(readme, r"holds the source in (\d+) % \(uncalibrated\) and (\d+) % \(calibrated\)", where)
    assert (u, c) == (cover_cell(bs_u).split(" = ")[1][:-2], cover_cell(bs_c).split(" = ")[1][:-2])
    (area,) = quoted(readme, r"\(median area ([\d.]+) m²\)", where)
    assert area == f"{median(bs_u, 'credible_area_m2'):.2f}" == f"{median(bs_c, 'credible_area_m2'):.2f}"
    k, n, wrong = quoted(readme, r"gets within 0\.5 m in (\d+) of (\d+) trials, and declares wrongly in (\d+):", where)
    assert (int(k), int(n)) == (count(ma_u), len(ma_u))
    assert int(wrong) == sum(flag(r, "declared") and not flag(r, "success") for r in ma_u)
    k, n = quoted(readme, r"calibrated, it localizes in (\d+)/(\d+)\.", where)
    assert (int(k), int(n)) == (count(ma_c), len(ma_c))
    (missions,) = quoted(readme, r"The whole design, (\d+) missions", where)
    assert int(missions) == len(rows_of("results.csv"))
    r30, r50, off30, off50, lo, hi = quoted(
        readme,
        r"takes ([\d.]+)× the loss-free time at 30 % loss and ([\d.]+)× at 50 % \(the paper's protocol, waiting "
        r"out a 90 s timeout: ([\d.]+)× and ([\d.]+)×\), with (\d+)–(\d+) % success",
        where,
    )
    assert float(r30) == round(linkloss_ratio("loss-0.3"), 2) and float(r50) == round(linkloss_ratio("loss-0.5"), 2)
    assert float(off30) == round(linkloss_ratio("loss-0.3-norecovery"), 1)
    assert float(off50) == round(linkloss_ratio("loss-0.5-norecovery"), 1)
    ll = rows_of("linkloss/linkloss.csv")
    rates = sorted(int(pct(count(pick(ll, tag=t)), len(pick(ll, tag=t)))) for t in ("loss-0.3", "loss-0.5"))
    assert [int(lo), int(hi)] == rates
    paper = rows_of("paper-preset/results.csv")
    pu, pc, cu, cc = quoted(
        readme,
        r"--preset paper`\): (\d+) % uncalibrated and (\d+) % calibrated on the same trials, its 90 % region "
        r"holding the source in (\d+) % and (\d+) %",
        where,
    )
    p_u, p_c = pick(paper, sensors="uncalibrated"), pick(paper, sensors="calibrated")
    assert (pu, pc) == (pct(count(p_u), len(p_u)), pct(count(p_c), len(p_c)))
    assert (cu, cc) == (cover_cell(p_u).split(" = ")[1][:-2], cover_cell(p_c).split(" = ")[1][:-2])


# ------------------------------------------------------------------ docs/results/README.md's numbers
def test_the_results_tables(results_readme):
    design_table = table_rows(results_readme, "| method | sensors | lab | office | warehouse | wind_tunnel |")
    paper_table = table_rows(results_readme, "| setting | sensors | lab | office | warehouse | wind_tunnel |")
    tgs = list(rows_of("tgs2600/results.csv"))
    paper = rows_of("paper-preset/results.csv")
    want = {
        ("Belief Sharing", "uncalibrated"): design(BS, "uncalibrated"),
        ("Belief Sharing", "calibrated"): design(BS, "calibrated"),
        ("Measurement Aggregation", "uncalibrated"): design(MA, "uncalibrated"),
        ("Measurement Aggregation", "calibrated"): design(MA, "calibrated"),
        ("Belief Sharing", "uncalibrated, tgs2600"): tgs,
    }
    assert set(design_table) == set(want)
    ma_u = design(MA, "uncalibrated")
    for label, rows in want.items():
        got = design_table[label]
        if label == ("Measurement Aggregation", "uncalibrated"):  # the success cell adds the declared ones
            k = sum(flag(r, "declared") and flag(r, "success") for r in ma_u)
            assert got[4].endswith(f" (declared within 0.5 m: {k}/{len(ma_u)} = {pct(k, len(ma_u))} %)")
            got = [got[4].split(" (")[0] if i == 4 else c for i, c in enumerate(got)]
        assert got == design_cells(rows), label
    assert set(paper_table) == {(s, t) for s in ("paper", "defaults") for t in ("uncalibrated", "calibrated")}
    for sensors in ("uncalibrated", "calibrated"):
        assert paper_table[("paper", sensors)] == design_cells(pick(paper, sensors=sensors))
        assert paper_table[("defaults", sensors)] == design_cells(design(BS, sensors))


def test_declared_or_not(results_readme):
    where = "docs/results/README.md, Declared or not"
    assert all(
        flag(r, "declared") for r in design(BS, "uncalibrated") + design(BS, "calibrated") + design(MA, "calibrated")
    )
    assert "Every Belief Sharing and every calibrated mission declared" in results_readme
    ma_u = design(MA, "uncalibrated")
    declared = [r for r in ma_u if flag(r, "declared")]
    undeclared = [r for r in ma_u if not flag(r, "declared")]
    got = quoted(
        results_readme,
        r"Aggregation declared in (\d+) of (\d+) missions, (\d+) of them within 0\.5 m and \*\*(\d+) wrongly\*\*; "
        r"the other (\d+) ran to the 900 s budget, (\d+) of whose last MAPs were within 0\.5 m",
        where,
    )
    assert tuple(map(int, got)) == (
        len(declared),
        len(ma_u),
        count(declared),
        len(declared) - count(declared),
        len(undeclared),
        count(undeclared),
    )
    assert all(float(r["t_sim_s"]) >= 899.0 for r in undeclared)  # they ran to the budget
    a_only, b_only, p = paired(design(BS, "uncalibrated"), ma_u)
    bs_only, ma_only, p_text = quoted(
        results_readme,
        r"Belief Sharing succeeds where Measurement Aggregation fails in (\d+) trials and the reverse in (\d+) "
        r"\(McNemar p = ([\d.e-]+)\)",
        where,
    )
    assert (int(bs_only), int(ma_only)) == (a_only, b_only)
    assert float(p_text) == pytest.approx(p, rel=0.05, abs=0.0)


def test_against_what_issue_16_asked(results_readme):
    where = "docs/results/README.md, against what issue 16 asked"
    bs_u, bs_c, ma_u, ma_c = (
        design(BS, "uncalibrated"),
        design(BS, "calibrated"),
        design(MA, "uncalibrated"),
        design(MA, "calibrated"),
    )
    u, c, *bounds = quoted(
        results_readme,
        r"\*\*met\*\*, ([\d.]+) % against ([\d.]+) % \(Wilson intervals \[(\d+), (\d+)\] and \[(\d+), (\d+)\]\)",
        where,
    )
    assert (u, c) == (f"{100 * count(bs_u) / len(bs_u):.1f}", f"{100 * count(bs_c) / len(bs_c):.1f}")
    assert tuple(map(int, bounds)) == wilson_pct(count(bs_u), len(bs_u)) + wilson_pct(count(bs_c), len(bs_c))
    tgs = rows_of("tgs2600/results.csv")
    (t,) = quoted(results_readme, r"With the second sensor type ≥ 85 %: \*\*met\*\*, (\d+) %", where)
    assert t == pct(count(tgs), len(tgs))
    declared_right = sum(flag(r, "declared") and flag(r, "success") for r in ma_u)
    declared_wrong = sum(flag(r, "declared") and not flag(r, "success") for r in ma_u)
    end, decl = quoted(
        results_readme, r"\*\*not met\*\*: (\d+) % by the end-of-budget estimate, (\d+) % declared within 0\.5 m", where
    )
    assert (end, decl) == (pct(count(ma_u), len(ma_u)), pct(declared_right, len(ma_u)))
    wrong, right = quoted(
        results_readme, r"declarations are wrong more often than right \((\d+) against (\d+)\)", where
    )
    assert (int(wrong), int(right)) == (declared_wrong, declared_right)
    (p_text,) = quoted(results_readme, r"It stays far below Belief Sharing \(McNemar p = ([\d.e-]+[\d])\)", where)
    assert float(p_text) == pytest.approx(paired(bs_u, ma_u)[2], rel=0.05, abs=0.0)
    b, m = quoted(
        results_readme,
        r"Calibrated, both methods ≥ 95 %: \*\*met\*\*, Belief Sharing ([\d.]+) %, Measurement Aggregation ([\d.]+) %",
        where,
    )
    assert (b, m) == (f"{100 * count(bs_c) / len(bs_c):.1f}", f"{100 * count(ma_c) / len(ma_c):.1f}")
    got = quoted(
        results_readme,
        r"\*\*met\*\*, (\d+) % uncalibrated and (\d+) % calibrated \((\d+)/(\d+) and (\d+)/(\d+); "
        r"Wilson \[(\d+), (\d+)\] and \[(\d+), (\d+)\]\), median area ([\d.]+) m²",
        where,
    )
    cover = []
    for rows in (bs_u, bs_c):
        held = [r for r in rows if r["credible_contains_source"]]
        cover.append((count(held, "credible_contains_source"), len(held)))
    (ku, nu), (kc, nc) = cover
    assert tuple(map(int, got[:10])) == (
        int(pct(ku, nu)),
        int(pct(kc, nc)),
        ku,
        nu,
        kc,
        nc,
        *wilson_pct(ku, nu),
        *wilson_pct(kc, nc),
    )
    assert got[10] == f"{median(bs_u + bs_c, 'credible_area_m2'):.2f}"


def test_the_path_criterion(results_readme):
    where = "docs/results/README.md, the path criterion"
    before = rows_of("response-test/results.csv")
    old_u, old_c = quoted(
        results_readme, r"previous defaults' median was ([\d.]+) m uncalibrated and ([\d.]+) m calibrated", where
    )
    assert old_u == f"{median(pick(before, tag='response-none', sensors='uncalibrated'), 'team_path_m'):.1f}"
    assert old_c == f"{median(pick(before, tag='response-none', sensors='calibrated'), 'team_path_m'):.1f}"
    now_u, now_c, x_u, x_c, all_u, all_c = quoted(
        results_readme,
        r"the same trials now give ([\d.]+) m and ([\d.]+) m, ([\d.]+)× and ([\d.]+)× "
        r"\(all four maps: ([\d.]+) m and ([\d.]+) m\)",
        where,
    )
    three = ("office", "warehouse", "wind_tunnel")
    for sensors, now, ratio, whole, old in (
        ("uncalibrated", now_u, x_u, all_u, old_u),
        ("calibrated", now_c, x_c, all_c, old_c),
    ):
        rows = design(BS, sensors)
        same_trials = median([r for r in rows if r["map"] in three], "team_path_m")
        assert now == f"{same_trials:.1f}", sensors
        assert ratio == f"{same_trials / float(old):.2f}", sensors
        assert whole == f"{median(rows, 'team_path_m'):.1f}", sensors


def test_the_paper_preset_paragraph(results_readme):
    where = "docs/results/README.md, the paper's algorithm"
    paper = rows_of("paper-preset/results.csv")
    got = quoted(
        results_readme,
        r"The defaults succeed where the paper's algorithm fails in (\d+) \(uncalibrated\) and (\d+) \(calibrated\) "
        r"trials and the reverse in (\d+) and (\d+) \(McNemar p = ([\d.e-]+) and ([\d.e-]+)\), for no more median path "
        r"\(([\d.]+) m against ([\d.]+) m, ([\d.]+) m against ([\d.]+) m\)",
        where,
    )
    u = paired(design(BS, "uncalibrated"), pick(paper, sensors="uncalibrated"))
    c = paired(design(BS, "calibrated"), pick(paper, sensors="calibrated"))
    assert tuple(map(int, got[:4])) == (u[0], c[0], u[1], c[1])
    assert float(got[4]) == pytest.approx(u[2], rel=0.05, abs=0.0) and float(got[5]) == pytest.approx(
        c[2], rel=0.05, abs=0.0
    )
    paths = [
        f"{median(rows, 'team_path_m'):.1f}"
        for sensors in ("uncalibrated", "calibrated")
        for rows in (design(BS, sensors), pick(paper, sensors=sensors))
    ]
    assert list(got[6:]) == paths


def test_the_second_sensor_types_misses(results_readme):
    where = "docs/results/README.md, the second sensor type"
    tgs = rows_of("tgs2600/results.csv")
    misses = [r for r in tgs if not flag(r, "success")]
    assert quoted(results_readme, r"The (\w+) misses \(2026-12-24", where) == (
        {5: "five", 6: "six", 7: "seven"}.get(len(misses), str(len(misses))),
    )
    got = quoted(
        results_readme,
        r"five declared ([\d.]+)–([\d.]+) m off \(lab (\d+), office (\d+), wind_tunnel (\d+), (\d+), (\d+)\); "
        r"wind_tunnel seed (\d+) ran out of the 900 s budget without declaring \(error ([\d.]+) m\)",
        where,
    )
    declared = sorted((r for r in misses if flag(r, "declared")), key=lambda r: (r["map"], int(r["seed"])))
    errors = sorted(float(r["error_m"]) for r in declared)
    assert (got[0], got[1]) == (f"{errors[0]:.2f}", f"{errors[-1]:.2f}")
    assert [(r["map"], r["seed"]) for r in declared] == [
        ("lab", got[2]),
        ("office", got[3]),
        ("wind_tunnel", got[4]),
        ("wind_tunnel", got[5]),
        ("wind_tunnel", got[6]),
    ]
    (undeclared,) = [r for r in misses if not flag(r, "declared")]
    assert (undeclared["map"], undeclared["seed"], f"{float(undeclared['error_m']):.1f}") == (
        "wind_tunnel",
        got[7],
        got[8],
    )
    assert float(undeclared["t_sim_s"]) >= 899.0


def test_the_wall_times(results_readme):
    where = "docs/results/README.md, Time"
    got = quoted(
        results_readme,
        r"Belief Sharing ([\d.]+) s \((\d+) s for 120 uncalibrated runs, (\d+) s calibrated\), Measurement "
        r"Aggregation calibrated ([\d.]+) s, \*\*uncalibrated ([\d.]+) s\*\* \((\d+) s for 120\)",
        where,
    )
    wall = {
        (m, s): [float(r["wall_s"]) for r in design(m, s)] for m in (BS, MA) for s in ("uncalibrated", "calibrated")
    }
    bs = wall[(BS, "uncalibrated")] + wall[(BS, "calibrated")]
    assert got[0] == f"{sum(bs) / len(bs):.1f}"
    assert (int(got[1]), int(got[2])) == (round(sum(wall[(BS, "uncalibrated")])), round(sum(wall[(BS, "calibrated")])))
    ma_c, ma_u = wall[(MA, "calibrated")], wall[(MA, "uncalibrated")]
    assert (got[3], got[4], int(got[5])) == (
        f"{sum(ma_c) / len(ma_c):.1f}",
        f"{sum(ma_u) / len(ma_u):.1f}",
        round(sum(ma_u)),
    )
    then, now = quoted(
        results_readme, r"flew the whole 900 s in (\d+) of 120 missions, against (\d+) of 120 now", where
    )
    old = pick(rows_of("history/results-test-kappa0.5.csv"), method=MA, sensors="uncalibrated")
    assert int(then) == sum(float(r["t_sim_s"]) >= 899.0 for r in old)
    assert int(now) == sum(float(r["t_sim_s"]) >= 899.0 for r in design(MA, "uncalibrated"))


def test_the_baselines_paragraph(results_readme):
    where = "docs/results/README.md, the field's baselines"
    got = quoted(
        results_readme,
        r"uncalibrated, success (\d+)/120 Belief Sharing, (\d+)/120 Measurement Aggregation, (\d+)/120 surge-cast, "
        r"(\d+)/120 infotaxis; calibrated (\d+)/120, (\d+)/120, (\d+)/120, (\d+)/120\. Surge-cast localizes in the "
        r"laminar wind tunnel \((\d+)/30 calibrated\)",
        where,
    )
    both = rows_of("results.csv") + rows_of("methods/baselines.csv")
    methods = (BS, MA, "surge-cast", "infotaxis")
    want = [count(pick(both, method=m, sensors=s)) for s in ("uncalibrated", "calibrated") for m in methods]
    want.append(count(pick(both, method="surge-cast", sensors="calibrated", map="wind_tunnel")))
    assert list(map(int, got)) == want
    assert all(len(pick(both, method=m, sensors=s)) == 120 for m in methods for s in ("uncalibrated", "calibrated"))


def test_every_quoted_p_value_is_a_probability():
    """A guard on the regexes above: the p-values they read parse as numbers in (0, 1]."""
    text = (RESULTS / "README.md").read_text()
    values = [float(v) for v in re.findall(r"McNemar\s+p = ([\d.e-]+[\d])", text)]
    assert values and all(0.0 < v <= 1.0 and not math.isnan(v) for v in values)


def test_the_sensor_factor_table_and_its_quotes(results_readme):
    where = "docs/results/sensor-factors/README.md"
    text = (RESULTS / "sensor-factors" / "README.md").read_text()
    rows = rows_of("sensor-factors/results.csv")
    table = table_rows(text, "| sensor model |")
    columns = [(m, response) for m in (BS, MA) for response in ("invert", "none")]
    variants = ("static", "+lag", "+noise", "+drift", "full")
    assert {label for label, _ in table} == set(variants)
    for (variant, first), rest in table.items():
        for (method, response), cell in zip(columns, [first, *rest]):
            sel = pick(rows, tag=f"{variant}/{response}", method=method)
            assert cell == f"{count(sel)}/{len(sel)} (median {median(sel, 'error_m'):.2f} m)", (
                variant,
                method,
                response,
            )
    cell = {(v, m, r): count(pick(rows, tag=f"{v}/{r}", method=m)) for v in variants for m, r in columns}
    static, low, high = quoted(
        results_readme,
        r"heterogeneity alone holds Measurement Aggregation at (\d+)/40, and in the full sensor model the lag "
        r"inversion lifts it from (\d+)/40 \(28 %, the level issue 16 saw before the inversion existed\) to (\d+)/40",
        where,
    )
    assert (int(static), int(low), int(high)) == (
        cell[("static", MA, "none")],
        cell[("full", MA, "none")],
        cell[("full", MA, "invert")],
    )
    assert cell[("static", MA, "invert")] == cell[("static", MA, "none")]  # τ = 0.01 s: the inversion is the identity


def test_the_history_tables_success_cells(results_readme):
    """The seeds 0–29 design's table (docs/results/README.md, History): successes, Wilson
    intervals and median errors per method and sensor setting, and the paired counts."""
    where = "docs/results/README.md, against the paper's findings"
    rows = rows_of("history/results-seeds0-29.csv")
    got = quoted(
        results_readme,
        r"\| \*\*uncalibrated\*\*, all maps \| \*\*(\d+)/(\d+) = (\d+) %\*\* \[(\d+), (\d+)\], median error ([\d.]+) m "
        r"\(office (\d+), warehouse (\d+), wind_tunnel (\d+) of 30\) \| "
        r"\*\*(\d+)/(\d+) = (\d+) %\*\* \[(\d+), (\d+)\], median error ([\d.]+) m \| "
        r"BS lower error in (\d+) of (\d+) trials; success BS-only (\d+) vs MA-only (\d+)",
        where,
    )
    bs, ma = pick(rows, method=BS, sensors="uncalibrated"), pick(rows, method=MA, sensors="uncalibrated")

    def cell(sel) -> tuple:
        k, n = count(sel), len(sel)
        return (k, n, int(pct(k, n)), *wilson_pct(k, n), f"{median(sel, 'error_m'):.2f}")

    by_trial = {(r["map"], r["seed"]): float(r["error_m"]) for r in ma}
    lower = sum(float(r["error_m"]) < by_trial[(r["map"], r["seed"])] for r in bs)
    bs_only, ma_only, _ = paired(bs, ma)
    want = (
        *cell(bs)[:5],
        cell(bs)[5],
        *(count(pick(bs, map=m)) for m in ("office", "warehouse", "wind_tunnel")),
        *cell(ma)[:5],
        cell(ma)[5],
        lower,
        len(bs),
        bs_only,
        ma_only,
    )
    assert tuple(int(g) if g.isdigit() else g for g in got) == want


def test_the_swing_readmes_numbers():
    """docs/results/swing/README.md: localized and covered counts, and the median iterations, with
    the swing and without it, as its CSV has them."""
    rows = rows_of("swing/results.csv")
    text = " ".join((RESULTS / "swing" / "README.md").read_text().split())

    def of(tag: str, sensors: str) -> list[dict]:
        return pick(rows, tag=tag, sensors=sensors)

    def n(sel: list[dict], column: str = "success") -> str:
        return f"{count(sel, column)}/{len(sel)}"

    swing = {s: of("swing", s) for s in ("uncalibrated", "calibrated")}
    steady = {s: of("ensemble-region", s) for s in ("uncalibrated", "calibrated")}
    cover = "credible_contains_source"
    assert (
        f"{n(swing['uncalibrated'])} localized uncalibrated and {n(swing['calibrated'])} calibrated** "
        f"({n(steady['uncalibrated'])} and {n(steady['calibrated'])} without it)"
    ) in text
    assert (
        f"held the source in {n(swing['uncalibrated'], cover)} and {n(swing['calibrated'], cover)} "
        f"({n(steady['uncalibrated'], cover)} and {n(steady['calibrated'], cover)} without)"
    ) in text
    its = (median(swing["uncalibrated"], "iterations"), median(steady["uncalibrated"], "iterations"))
    assert f"median {its[0]:g} against {its[1]:g} uncalibrated" in text


def test_the_swinging_inflows_failures_as_mismatch_md_section_9_has_them():
    """docs/mismatch.md §9: the uncalibrated failures of ensemble-region on the swinging inflow —
    most declare metres downstream (the wind blows to −x), between the wind tunnel's two walls
    (x 4.25–6.75 m), the rest near the source."""
    rows = pick(rows_of("mismatch/results.csv"), mismatch="swinging-inflow", tag="ensemble-region")
    failed = [r for r in pick(rows, sensors="uncalibrated") if not flag(r, "success")]
    far = [r for r in failed if float(r["error_m"]) > 0.75]
    assert all(float(r["declared_x_m"]) < float(r["true_x_m"]) for r in far)
    assert all(4.25 < float(r["declared_x_m"]) < 6.75 for r in far)
    lo, hi = min(float(r["error_m"]) for r in far), max(float(r["error_m"]) for r in far)
    text = " ".join((ROOT / "docs" / "mismatch.md").read_text().split())
    assert (
        f"of the {len(failed)} failures (uncalibrated), {len(far)} declare {lo:.1f}–{hi:.1f} m downstream "
        f"of the source, between the two walls, and {len(failed) - len(far)} within 0.75 m of it"
    ) in text


def test_the_mismatch_designs_time_as_mismatch_md_section_9_has_it():
    """docs/mismatch.md §9 (and §8): the design's core-minutes by results.csv's wall_s, and how long
    infotaxis flies on average."""
    rows = rows_of("mismatch/results.csv")
    design = {("belief-sharing", ""), ("belief-sharing", "paper"), ("belief-sharing", "ensemble-region")}
    design |= {(m, "") for m in ("measurement-aggregation", "surge-cast", "infotaxis")}
    chosen = [r for r in rows if (r["method"], r["tag"]) in design]
    core_min = sum(float(r["wall_s"]) for r in chosen) / 60.0
    infotaxis = pick(rows, method="infotaxis", tag="")
    text = " ".join((ROOT / "docs" / "mismatch.md").read_text().split())
    assert f"The design is {core_min:.0f} core-min of missions by results.csv's `wall_s`" in text
    assert f"about {core_min / 2:.0f} min on 2 cores against the issue's 20" in text
    assert f"infotaxis, which flies {statistics.mean(float(r['t_sim_s']) for r in infotaxis):.0f} of its 900 s" in text


def test_the_probes_readmes_numbers():
    """docs/results/probes/README.md: per probe, localized and covered counts of ensemble-region
    and of the defaults (uncalibrated), and how often the wind-fit warning fired."""
    from tools.mission.record import WIND_FIT_WARN

    rows = pick(rows_of("probes/results.csv"), sensors="uncalibrated")
    text = " ".join((RESULTS / "probes" / "README.md").read_text().split())

    def n(sel: list[dict], column: str = "success") -> str:
        return f"{count(sel, column)}/{len(sel)}"

    for truth, what in (
        ("lab", "the lab's slower inlet"),
        ("office", "the office's moved box"),
        ("warehouse", "the warehouse's moved inlet"),
        ("wind_tunnel", "the wind tunnel without its south wall"),
    ):
        ens, base = pick(rows, map=truth, tag="ensemble-region"), pick(rows, map=truth, tag="")
        line = text[text.index(f"- {what}:") :].split(" - ")[0]
        found = re.findall(r"\d+/\d+", line)
        cover = "credible_contains_source"
        assert found[:4] == [n(ens), n(base), n(ens, cover), n(base, cover)], (truth, found)
    tunnel = pick(rows_of("probes/results.csv"), map="wind_tunnel", tag="ensemble-region")
    warned = sum(float(r["wind_fit"]) < WIND_FIT_WARN for r in tunnel)
    assert f"fired in {warned} of the {len(tunnel)} `ensemble-region` missions" in text
    # and as docs/mismatch.md §9 sums them up
    section = " ".join((ROOT / "docs" / "mismatch.md").read_text().split())
    house = [n(pick(rows, map="warehouse", tag=t)) for t in ("ensemble-region", "")]
    assert f"the ensemble localizes {house[0]} against the single model's {house[1]}" in section
    assert f"the wind-fit warning fires in {warned} of the {len(tunnel)} ensemble missions" in section


def test_what_the_band_asks_of_30_trials_as_mismatch_md_section_9_has_it():
    """docs/mismatch.md §9: the binomial chances of a kind's cover landing in 24–28 of 30, the test
    kinds at 30/30 (ensemble-region, and ensemble-walls without the spread, uncalibrated) and the
    dev kinds at 20/20 with the chosen spread (docs/region/region-sweep.csv)."""
    from scipy.stats import binom

    text = " ".join((ROOT / "docs" / "mismatch.md").read_text().split())
    at = binom(30, 0.9)
    band = at.cdf(28) - at.cdf(23)
    assert f"Its count lands in 24–28 of 30 with probability {band:.3f}" in text
    tails = f"It reaches 29 or 30 with probability {at.sf(28):.3f} and falls to 23 or fewer with {at.cdf(23):.3f}"
    assert tails in text
    assert f"On all 8 test kinds at once, with trials independent, the chance is {band**8:.3f}" in text
    assert f"fails the band on at least one of the 8 kinds in {100 * (1 - band**8):.0f} % of" in text
    best = binom(30, 0.875)
    best_band = best.cdf(28) - best.cdf(23)
    assert f"meets the band on all 8 with probability {best_band**8:.3f} ({best_band:.3f} a kind)" in text
    full = at.pmf(30)
    assert f"it happens with probability {full:.3f} a kind at 90 %" in text
    assert f"three or more of 8 kinds at 30/30 has probability {binom(8, full).sf(2):.3f}" in text
    rows = pick(rows_of("mismatch/results.csv"), sensors="uncalibrated")

    def full_kinds(tag: str) -> set[str]:
        kinds = {r["mismatch"] for r in rows}
        return {k for k in kinds if count(pick(rows, mismatch=k, tag=tag), "credible_contains_source") == 30}

    assert full_kinds("ensemble-region") == {"inlet-fast", "obstacle-moved", "door-open-in-model"}
    assert full_kinds("ensemble-walls") >= {"inlet-fast", "door-open-in-model"}
    with (ROOT / "docs" / "region" / "region-sweep.csv").open(newline="") as fh:
        sweep = [r for r in csv.DictReader(fh) if r["error"] == "net" and float(r["region_m"]) == 0.3]
    held = {k: count(pick(sweep, mismatch=k), "contains") for k in {r["mismatch"] for r in sweep} - {""}}
    assert len(pick(sweep, mismatch="imported-flow-building")) == 20
    full_dev = sum(h == 20 for h in held.values())
    building = held["imported-flow-building"]
    assert f"{full_dev} of the {len(held)} are at 20/20, while the building's imported flow is at {building}/20" in text


def test_the_upwind_probes_numbers_as_mismatch_md_section_10_has_them():
    """docs/mismatch.md §10: the dev table (ensemble-probe against the same flights without the
    probe, the region ensemble-region draws from them), the wind tunnel's dev failures without a
    mismatch, the test table and the per-kind lines, from the committed CSVs."""
    text = " ".join((ROOT / "docs" / "mismatch.md").read_text().split())
    section = text[text.index("## 10. The upwind probe") :]
    dev = rows_of("mismatch/dev.csv")
    probe, walls = pick(dev, tag="ensemble-probe"), pick(dev, tag="ensemble-walls")
    with (ROOT / "docs" / "region" / "region-sweep.csv").open(newline="") as fh:
        sweep = [r for r in csv.DictReader(fh) if r["error"] == "net" and float(r["region_m"]) == 0.3]

    def mean_t(rows) -> str:
        return f"{statistics.mean(float(r['t_sim_s']) for r in rows):.0f}"

    n = len(probe)
    assert len(walls) == len(sweep) == n
    assert f"| `ensemble-region` | {count(walls)}/{n} | {count(sweep, 'contains')}/{n} | {mean_t(walls)} |" in section
    assert (
        f"| `ensemble-probe` | {count(probe)}/{n} | {count(probe, 'credible_contains_source')}/{n} | {mean_t(probe)} |"
        in section
    )
    tunnel = [r for r in pick(walls, map="wind_tunnel", mismatch="") if not flag(r, "success")]
    errors = sorted(float(r["error_m"]) for r in tunnel)
    assert f"2 of their 20 declared {errors[0]:.1f}–{errors[-1]:.1f} m off" in section and len(tunnel) == 2
    assert min(float(r["wind_fit"]) for r in tunnel) > 0.97
    assert all(flag(r, "success") for r in pick(probe, map="wind_tunnel", mismatch=""))
    results, none = rows_of("mismatch/results.csv"), rows_of("mismatch/no-mismatch.csv")
    for sensors in ("uncalibrated", "calibrated"):
        for tag in ("ensemble-region", "ensemble-probe"):
            mine, ref = pick(results, tag=tag, sensors=sensors), pick(none, tag=tag, sensors=sensors)
            cover = "credible_contains_source"
            cells = [f"{count(mine)}/{len(mine)}", f"{count(mine, cover)}/{len(mine)}"]
            cells += [f"{count(ref)}/{len(ref)}", f"{count(ref, cover)}/{len(ref)}"]
            assert f"| {sensors}, `{tag}` | " + " | ".join(cells) + " |" in section, (sensors, tag)

    def kind(tag: str, name: str, column: str = "success") -> str:
        return f"{count(pick(results, tag=tag, mismatch=name, sensors='uncalibrated'), column)}/30"

    cover = "credible_contains_source"
    swing = "swinging-inflow"
    assert f"{kind('ensemble-probe', swing)} uncalibrated against {kind('ensemble-region', swing)}" in section
    assert (
        f"the region {kind('ensemble-probe', swing, cover)} against {kind('ensemble-region', swing, cover)}" in section
    )
    other = "inlet-other-wall"
    was = kind("ensemble-region", other, cover)
    assert f"{kind('ensemble-probe', other, cover)} on the inlet on another wall (it was {was})" in section
    for name in ("obstacle-moved", "door-open-in-model"):
        assert kind("ensemble-region", name, cover) == "30/30" and kind("ensemble-probe", name, cover) == "29/30"
    t = [
        statistics.mean(float(r["t_sim_s"]) for r in pick(results, tag=tag, sensors="uncalibrated"))
        for tag in ("ensemble-probe", "ensemble-region")
    ]
    assert (
        f"{100 * (t[0] / t[1] - 1):.0f} % of the simulated time: {t[0]:.0f} s per mission against {t[1]:.0f} s"
        in section
    )
    sel = [pick(results, tag=tag, sensors="uncalibrated") for tag in ("ensemble-probe", "ensemble-region")]
    kb = [statistics.mean(float(r["bytes_sent_total"]) / float(r["robots"]) for r in rows) / 1000 for rows in sel]
    its = [statistics.mean(float(r["iterations"]) for r in rows) for rows in sel]
    assert (
        f"It costs {100 * (kb[0] / kb[1] - 1):.0f} % of the bytes sent: {kb[0]:.0f} against {kb[1]:.0f} kB a robot, "
        f"over {its[0]:.1f} against {its[1]:.1f} iterations"
    ) in section


def test_the_in_short_table_of_mismatch_md_is_the_summarys_pooled_rows():
    """docs/mismatch.md's opening table: each setting's pooled percentages, uncalibrated, as
    docs/results/mismatch/summary.md has them (that file regenerates from the CSVs), and the
    swinging inflow's best count."""
    summary = (RESULTS / "mismatch" / "summary.md").read_text().splitlines()
    text = (ROOT / "docs" / "mismatch.md").read_text()
    labels = {
        "defaults (one plume model)": "defaults",
        "`--preset ensemble`": "ensemble",
        "`--preset ensemble-region`": "ensemble + walls + wind, spread region",
        "`--preset ensemble-probe`": "spread region, upwind probe",
    }
    for mine, theirs in labels.items():
        row = next(line for line in summary if line.startswith(f"| BS uncal., {theirs} |"))
        # the summary's order: localized with and without a mismatch, then the region's two
        loc, loc_none, cover, cover_none = [cell.split(" [")[0] for cell in row.split(" | ")[1:5]]
        line = next(line for line in text.splitlines() if line.startswith(f"| {mine} |"))
        assert line.removesuffix(" |").split(" | ")[2:6] == [loc, cover, loc_none, cover_none], mine
    rows = pick(rows_of("mismatch/results.csv"), mismatch="swinging-inflow", sensors="uncalibrated", method=BS)
    best = max(count(pick(rows, tag=t)) for t in {r["tag"] for r in rows})
    assert f"There, {best} of 30 missions or fewer localize" in " ".join(text.split())
