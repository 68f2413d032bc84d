"""Sensor-factor ablation: which part of the MOX sensor model costs the uncalibrated team its
success. Variants of a sensor type switch one factor on at a time on top of the heterogeneous
static curves (each robot its own R0): + first-order lag, + noise, + drift, then the full model;
each runs with the readings ranked as they are (response none, the paper) and with the lag
inverted first (response invert, swarm/response.py). Rows go to a resumable gsl-bench CSV; the
table (markdown) to --table.

    .venv/bin/python benchmarks/bench_sensor_factors.py --seeds dev --out docs/results/sensor-factors/results.csv \
        --table docs/results/sensor-factors/README.md
"""

from __future__ import annotations

import argparse
import csv
import statistics
import sys
import tomllib
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from swarm.sensor import builtin_sensor_file  # noqa: E402
from tools import bench  # noqa: E402

# variant: (lag on, noise on, drift on)
VARIANTS = {
    "static": (False, False, False),
    "+lag": (True, False, False),
    "+noise": (False, True, False),
    "+drift": (False, False, True),
    "full": (True, True, True),
}
NO_LAG_S = 0.01  # a time constant far below the 0.1 s world step: the output follows its target


def variant_toml(base: dict, lag: bool, noise: bool, drift: bool) -> str:
    """The sensor-type file of one variant, in the layout of configs/sensors/*.toml."""
    d = {k: dict(v) if isinstance(v, dict) else v for k, v in base.items()}
    if not lag:
        d["dynamics"].update(tau_rise_s=NO_LAG_S, tau_decay_s=NO_LAG_S)
    if not noise:
        d["noise"].update(background_ppm=0.0, relative=0.0, output_v=0.0)
    if not drift:
        d["noise"]["drift_relative"] = 0.0
    lines = [f"schema_version = {d['schema_version']}", f'name = "{d["name"]}"']
    for section in ("curve", "circuit", "dynamics", "noise", "readout"):
        lines += ["", f"[{section}]"] + [
            f"{k} = {str(v).lower() if isinstance(v, bool) else repr(v)}" for k, v in d[section].items()
        ]
    return "\n".join(lines) + "\n"


def write_variants(folder: Path, sensor: str) -> dict[str, Path]:
    base = tomllib.loads(Path(builtin_sensor_file(sensor)).read_text())
    folder.mkdir(parents=True, exist_ok=True)
    out = {}
    for name, flags in VARIANTS.items():
        path = folder / f"{sensor}-{name.lstrip('+')}.toml"
        path.write_text(variant_toml(base, *flags))
        out[name] = path
    return out


def table(csv_path: Path, command: str) -> list[str]:
    """Success (and median error) per sensor model, method and response, from the CSV's tagged rows."""
    runs: dict[tuple[str, str, str], list[tuple[bool, float]]] = defaultdict(list)
    with csv_path.open(newline="") as fh:
        for row in csv.DictReader(fh):
            if row["status"] == "ok" and "/" in row["tag"]:
                variant, response = row["tag"].rsplit("/", 1)
                runs[(row["method"], variant, response)].append((row["success"] == "True", float(row["error_m"])))
    columns = sorted({(k[0], k[2]) for k in runs})
    lines = [
        "| sensor model | " + " | ".join(f"{m}, response {r}" for m, r in columns) + " |",
        "|---|" + "---|" * len(columns),
    ]
    for variant in VARIANTS:
        cells = []
        for m, r in columns:
            got = runs.get((m, variant, r), [])
            ok = sum(s for s, _ in got)
            cells.append(f"{ok}/{len(got)} (median {statistics.median(e for _, e in got):.2f} m)" if got else "—")
        lines.append(f"| {variant} | " + " | ".join(cells) + " |")
    return [f"Command: `{command}`", "", "Success: error ≤ 0.5 m; median localization error in brackets.", "", *lines]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="dev")
    ap.add_argument("--maps", default=None)
    ap.add_argument("--methods", default="belief-sharing,measurement-aggregation")
    ap.add_argument("--responses", default="none,invert")
    ap.add_argument("--sensor", default="tgs2620", help="built-in sensor type the variants start from")
    ap.add_argument("--out", required=True, help="gsl-bench CSV (resumable)")
    ap.add_argument("--table", default=None, help="write the markdown table here")
    ap.add_argument("--jobs", type=int, default=None)
    args = ap.parse_args(argv)
    out = Path(args.out)
    files = write_variants(out.parent / "sensors", args.sensor)
    for name, path in files.items():
        for response in args.responses.split(","):
            # the stuck-sensor check (20 bit-identical readings) fires in clean air on a noise-free
            # variant and silences that robot: a reliability feature, off for the ablation
            argv_ = [
                "--seeds",
                args.seeds,
                "--methods",
                args.methods,
                "--sensors",
                "uncalibrated",
                "--out",
                str(out),
                "--set",
                f"sensor_file={path}",
                "--set",
                f"robot.response.mode={response}",
                "--set",
                "robot.stuck_readings=0",
                "--tag",
                f"{name}/{response}",
            ]
            argv_ += ["--maps", args.maps] if args.maps else []
            argv_ += ["--jobs", str(args.jobs)] if args.jobs else []
            print(f"sensor model {name}, response {response}", file=sys.stderr, flush=True)
            if bench.main(argv_) != 0:
                return 1
    lines = table(out, "python benchmarks/bench_sensor_factors.py " + " ".join(argv or sys.argv[1:]))
    print("\n".join(lines))
    if args.table:
        Path(args.table).write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
