"""gsl-mismatch-report: the model-mismatch design's tables and figure from gsl-bench CSVs.

    python -m tools.mismatch_report docs/results/mismatch/results.csv \
        --reference docs/results/results.csv --reference docs/results/mismatch/no-mismatch.csv \
        --out docs/results/mismatch

writes ``summary.md`` (per kind × method × sensors × setting: localized within 0.5 m, the 90 %
credible region's coverage; pooled rows with Wilson intervals, beside the no-mismatch reference
of the same setting) and ``mismatch.png``. Every number is computed from the CSVs it names.
"""

from __future__ import annotations

import csv
import statistics
import sys
from collections import defaultdict
from pathlib import Path

from tools.cli import ArgumentParser, RawDescriptionHelpFormatter
from tools.mission.mismatch import KINDS
from tools.mission.record import WIND_FIT_WARN
from tools.runs import METHOD_ORDER, METHOD_SHORT, SENSOR_ORDER, flag, wilson_interval

# the rows' tags: the defaults, --preset ensemble, --preset ensemble-wind (and with
# robot.wind.temper or model.mixing_factors = [2], dev ablations), --preset ensemble-walls, --preset
# ensemble-region, --preset ensemble-probe, --preset paper
SETTINGS = (
    "",
    "ensemble",
    "ensemble-wind",
    "ensemble-wind-temper",
    "ensemble-wind-mix2",
    "ensemble-walls",
    "ensemble-region",
    "ensemble-probe",
    "paper",
)
SETTING_LABEL = {
    "": "defaults",
    "ensemble": "ensemble",
    "ensemble-wind": "ensemble + wind",
    "ensemble-wind-temper": "ensemble + wind, tempered",
    "ensemble-wind-mix2": "ensemble + wind, mixing × 2",
    "ensemble-walls": "ensemble + walls + wind",
    "ensemble-region": "ensemble + walls + wind, spread region",
    "ensemble-probe": "spread region, upwind probe",
    "paper": "paper",
}
SENSOR_SHORT = {"uncalibrated": "uncal.", "calibrated": "cal."}


def read_rows(paths: list[Path]) -> list[dict]:
    rows = []
    for path in paths:
        with path.open(newline="") as fh:
            rows += [r for r in csv.DictReader(fh) if r.get("status", "ok") == "ok"]
    return rows


def _key(r: dict) -> tuple[str, str, str]:
    return r["method"], r["sensors"], r.get("tag", "")


def _columns(rows: list[dict]) -> list[tuple[str, str, str]]:
    present = {_key(r) for r in rows}
    return [(m, s, t) for m in METHOD_ORDER for t in SETTINGS for s in SENSOR_ORDER if (m, s, t) in present]


def _label(col: tuple[str, str, str]) -> str:
    m, s, t = col
    setting = f", {SETTING_LABEL.get(t, t)}" if t or m in ("belief-sharing", "measurement-aggregation") else ""
    return f"{METHOD_SHORT[m]} {SENSOR_SHORT[s]}{setting}"


def _table_head(first: list[str], cols: list[tuple[str, str, str]]) -> list[str]:
    """A per-kind table's header and rule: the ``first`` columns, then one per (method, sensors, setting)."""
    names = first + [_label(c) for c in cols]
    return ["| " + " | ".join(names) + " |", "|" + "---|" * len(names)]


def _counts(rows: list[dict]) -> tuple[int, int, int, int]:
    """(successes, coverage hits, runs with a region, runs)."""
    succ = sum(flag(r["success"]) for r in rows)
    with_region = [r for r in rows if r.get("credible_contains_source", "") != ""]
    cover = sum(flag(r["credible_contains_source"]) for r in with_region)
    return succ, cover, len(with_region), len(rows)


def _cell(rows: list[dict]) -> str:
    if not rows:
        return "—"
    succ, cover, n_region, n = _counts(rows)
    region = f" · {cover}/{n_region}" if n_region else ""
    return f"{succ}/{n}{region}"


def _pct(k: int, n: int) -> str:
    lo, hi = wilson_interval(k, n)
    return f"{100 * k / n:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]"


def _median(rows: list[dict], column: str) -> str:
    values = [float(r[column]) for r in rows if r.get(column, "") != ""]
    return f"{statistics.median(values):.2f}" if values else "—"


def summary_markdown(rows: list[dict], reference: list[dict], sources: list[str], refs: list[str]) -> str:
    """The tables of ``rows`` (a CSV's rows without a mismatch kind join the reference)."""
    reference = reference + [r for r in rows if not r.get("mismatch")]
    rows = [r for r in rows if r.get("mismatch")]
    kinds = [k for k in KINDS if any(r.get("mismatch") == k.name for r in rows)]
    cols = _columns(rows)
    by = defaultdict(list)
    for r in rows:
        by[(r.get("mismatch", ""), *_key(r))].append(r)
    seeds = sorted({int(r["seed"]) for r in rows})
    splits = sorted({k.split for k in kinds})
    out = [
        "# Model mismatch: localization and the credible region's coverage",
        "",
        f"Made by `python -m tools.mismatch_report` from {', '.join(f'`{s}`' for s in sources)}"
        + (f", with the no-mismatch reference from {', '.join(f'`{s}`' for s in refs)}" if refs else "")
        + f"; seeds {seeds[0]}–{seeds[-1]} ({len(seeds)}), kinds of the {' and '.join(splits)} split"
        + " (tools/mission/mismatch.py; docs/mismatch.md). 3 robots.",
        "",
        "A cell is *localized / runs · region holds the source / runs with a region* (the 90 % credible",
        "region; surge-cast's region is its convergence disk, docs/baselines.md). *defaults*: the map's",
        "single plume model; *ensemble*: `--preset ensemble` (up to 7 plume models over the inlet's place",
        "and speed); *ensemble + wind*: `--preset ensemble-wind` (the same models, weighed also by each",
        "robot's anemometer; *tempered*: with `robot.wind.temper`; *mixing × 2*: and a model of twice",
        "the eddy diffusivity); *ensemble + walls + wind*: `--preset ensemble-walls` (ensemble + wind, and",
        "each inlet also on every other wall at 0.2, 0.5, 0.8 of its length); *spread region*: `--preset",
        "ensemble-region` (the same missions, the region drawn from the belief spread by the robot's wind",
        "error, docs/mismatch.md §8); *upwind probe*: `--preset ensemble-probe` (spread region, and a team",
        "whose belief converges first sends a robot 1 m upwind of the cell, docs/mismatch.md §10);",
        "*paper*: `--preset paper`, the",
        "paper's algorithm (one plume model).",
        "",
        *_table_head(["kind", "truth"], cols),
    ]
    for k in kinds:
        cells = [_cell(by[(k.name, *c)]) for c in cols]
        out.append(f"| `{k.name}` | {k.map} | " + " | ".join(cells) + " |")
    out += [
        "",
        "## Pooled over the kinds, beside the same setting without a mismatch",
        "",
        "| method, sensors, setting | localized, mismatch | localized, no mismatch | region holds the source, "
        "mismatch | no mismatch | median region m² | median model fit (mismatch / none) | "
        "median wind fit (mismatch / none) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    ref_by = defaultdict(list)
    for r in reference:
        if not r.get("mismatch"):
            ref_by[_key(r)].append(r)
    for c in cols:
        mine = [r for r in rows if _key(r) == c]
        ref = ref_by.get(c, [])
        succ, cover, n_region, n = _counts(mine)
        rs, rc, rn_region, rn = _counts(ref) if ref else (0, 0, 0, 0)
        out.append(
            f"| {_label(c)} | {_pct(succ, n)} | {_pct(rs, rn) if rn else '—'} | "
            f"{_pct(cover, n_region) if n_region else '—'} | {_pct(rc, rn_region) if rn_region else '—'} | "
            f"{_median(mine, 'credible_area_m2')} | {_median(mine, 'model_fit')} / {_median(ref, 'model_fit')} | "
            f"{_median(mine, 'wind_fit')} / {_median(ref, 'wind_fit')} |"
        )
    out += _warning_table(rows, kinds, by)
    out += ["", "## The kinds", "", "| kind | split | truth | model | what |", "|---|---|---|---|---|"]
    for k in kinds:
        model = f"`{k.model_map}`" if k.model_map else "the truth's map"
        truth = ", ".join(f"`{key}={v}`" for key, v in k.truth.items())
        out.append(f"| `{k.name}` | {k.split} | {k.map}{' (' + truth + ')' if truth else ''} | {model} | {k.what} |")
    return "\n".join(out) + "\n"


def _warned(r: dict) -> bool:
    return r.get("wind_fit", "") != "" and float(r["wind_fit"]) < WIND_FIT_WARN


def _warning_table(rows: list[dict], kinds: list, by: dict) -> list[str]:
    """Per kind, for the settings whose robots report a wind fit: the missions the wind-fit warning
    flagged, and the region's cover in those it did not flag (what a user who heeds it gets)."""
    cols = [c for c in _columns(rows) if any(r.get("wind_fit", "") != "" for r in rows if _key(r) == c)]
    if not cols:
        return []
    out = [
        "",
        f"## The wind fit's warning (wind fit < {WIND_FIT_WARN})",
        "",
        "A cell is *warned / runs · region holds the source / runs not warned*.",
        "",
        *_table_head(["kind"], cols),
    ]
    for k in kinds:
        cells = []
        for c in cols:
            mine = by[(k.name, *c)]
            quiet = [r for r in mine if not _warned(r)]
            _, cover, n_region, _ = _counts(quiet)
            cells.append(f"{sum(_warned(r) for r in mine)}/{len(mine)} · {cover}/{n_region}" if mine else "—")
        out.append(f"| `{k.name}` | " + " | ".join(cells) + " |")
    return out


def figure(rows: list[dict], path: Path) -> Path:
    """Localized and covered fraction per kind for each column (method, sensors, setting)."""
    rows = [r for r in rows if r.get("mismatch")]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kinds = [k.name for k in KINDS if any(r.get("mismatch") == k.name for r in rows)]
    cols = _columns(rows)
    fig, axes = plt.subplots(2, 1, figsize=(max(8, 1.2 * len(kinds)), 7), sharex=True)
    width = 0.8 / max(1, len(cols))
    for panel, (ax, what) in enumerate(zip(axes, ("localized within 0.5 m", "90 % region holds the source"))):
        for j, c in enumerate(cols):
            values = []
            for name in kinds:
                succ, cover, n_region, n = _counts([r for r in rows if r.get("mismatch") == name and _key(r) == c])
                values.append((succ / n if panel == 0 else (cover / n_region if n_region else 0.0)) if n else 0.0)
            colour = plt.get_cmap("tab20")(j % 20)
            xs = [i + (j - (len(cols) - 1) / 2) * width for i in range(len(kinds))]
            ax.bar(xs, values, width, label=_label(c), color=colour)
        ax.set_ylabel(what)
        ax.set_ylim(0, 1.05)
        ax.axhline(0.9 if panel else 0.85, color="grey", lw=0.8, ls="--")
    axes[1].set_xticks(range(len(kinds)), kinds, rotation=30, ha="right")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.95), ncol=min(len(cols), 4), fontsize=8)
    splits = " and ".join(sorted({k.split for k in KINDS if k.name in kinds}))
    fig.suptitle(f"Model mismatch ({splits} kinds): the robots' model of the airflow is wrong")
    fig.tight_layout(rect=(0, 0, 1, 0.88))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog="gsl-mismatch-report", description=__doc__, formatter_class=RawDescriptionHelpFormatter
    )
    parser.add_argument("csv", nargs="+", help="gsl-bench CSVs of a --mismatch design")
    parser.add_argument(
        "--reference", action="append", default=[], help="CSVs of the same settings without a mismatch (repeatable)"
    )
    parser.add_argument(
        "--out",
        default="out/mismatch",
        help="folder for summary.md and mismatch.png (docs/results/mismatch: the committed)",
    )
    parser.add_argument("--prefix", default="", help="prefix of the two file names (e.g. 'dev-')")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    paths = [Path(p) for p in args.csv]
    refs = [Path(p) for p in args.reference]
    for p in paths + refs:
        if not p.exists():
            print(f"gsl-mismatch-report: {p}: no such file", file=sys.stderr)
            return 2
    rows = read_rows(paths)
    if not any(r.get("mismatch") for r in rows):
        print(f"gsl-mismatch-report: {', '.join(map(str, paths))}: no row of a mismatch kind", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    text = summary_markdown(rows, read_rows(refs), [str(p) for p in paths], [str(p) for p in refs])
    summary, png = out / f"{args.prefix}summary.md", out / f"{args.prefix}mismatch.png"
    summary.write_text(text)
    figure(rows, png)
    print(f"gsl-mismatch-report: wrote {summary} and {png}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
