"""gsl-bench: run the paper's design (maps × seeds × methods × sensors) in parallel into a resumable CSV."""

from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import sys
import traceback
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import TextIO

from knowledge.plume_models import DEFAULT_PLUME_MODEL, PLUME_MODELS
from swarm.errors import ConfigError, GslError
from swarm.methods import method_names, paper_methods
from tools.batch import build_mission, run_mission
from tools.cli import ArgumentParser, out_folder
from tools.mission import PRESETS, SENSOR_SETTINGS, MissionConfig, apply_overrides, parse_set, preset_overrides
from tools.mission.mismatch import MismatchKind
from tools.mission.mismatch import kind as mismatch_kind
from tools.mission.mismatch import kind_names as mismatch_kind_names
from tools.mission.mismatch import select as select_mismatch
from tools.mission.record import COLUMNS, ResultRecord, csv_cells
from tools.progress import LineProgress
from world.maps import builtin_map_names, resolve_map

DEFAULT_OUT = Path("out/bench")  # --out: the folder of results.csv
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")
IDENTITY = ("map", "seed", "method", "sensors", "robots", "tag", "plume", "mismatch")


@dataclass(frozen=True)
class RunSpec:
    """One row of the design: its identity and the overrides every run of the sweep shares."""

    map: str
    seed: int
    method: str
    sensors: str
    robots: int
    tag: str
    overrides: tuple[tuple[str, object], ...] = ()
    plume: str = DEFAULT_PLUME_MODEL
    mismatch: str = ""  # a kind of tools/mission/mismatch.py: its model map and truth settings

    def key(self) -> tuple[str, ...]:
        return tuple(str(getattr(self, name)) for name in IDENTITY)

    def label(self) -> str:
        tag = f" tag={self.tag}" if self.tag else ""
        plume = f" plume={self.plume}" if self.plume != DEFAULT_PLUME_MODEL else ""
        mismatch = f" mismatch={self.mismatch}" if self.mismatch else ""
        return (
            f"map={self.map} seed={self.seed} method={self.method} sensors={self.sensors} "
            f"robots={self.robots}{tag}{plume}{mismatch}"
        )


# ---------------------------------------------------------------------------------------------- parsing


# the evaluation protocol (docs/results/README.md): choices are tuned on the dev seeds only; the
# test seeds are reported and never tuned on
SEED_SETS = {"dev": "0-9", "test": "100-129"}


def parse_seeds(text: str) -> list[int]:
    """``--seeds``: a named set (dev, test) or ranges and lists as parse_int_list takes them."""
    return parse_int_list(SEED_SETS.get(text.strip(), text), "--seeds")


def parse_int_list(text: str, key: str = "--seeds") -> list[int]:
    """``"0-4,7"`` → ``[0, 1, 2, 3, 4, 7]``; order kept, duplicates dropped."""
    out: list[int] = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        try:
            if "-" in part:
                lo_text, hi_text = part.split("-", 1)
                lo, hi = int(lo_text), int(hi_text)
                if hi < lo:
                    raise ConfigError("<command line>", key, f"range {part!r} runs backwards")
                values = range(lo, hi + 1)
            else:
                values = [int(part)]
        except ValueError as exc:
            if isinstance(exc, ConfigError):
                raise
            raise ConfigError("<command line>", key, f"{part!r} is not an integer or a range a-b") from None
        out.extend(v for v in values if v not in out)
    if not out:
        raise ConfigError("<command line>", key, "empty list")
    return out


def parse_name_list(text: str, allowed: list[str] | tuple[str, ...], key: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ConfigError("<command line>", key, "empty list")
    for name in names:
        if name not in allowed:
            raise ConfigError("<command line>", key, f"unknown {name!r}; choose from {', '.join(allowed)}")
    return list(dict.fromkeys(names))


# the hint a refused --set key gives (tools/mission/config.py apply_overrides): gsl-bench's flags
BENCH_FLAGS = {
    "map": "--maps",
    "seed": "--seeds",
    "method": "--methods",
    "sensors": "--sensors",
    "robots": "--robots",
    "plume": "--plume",
}


def mission_config(spec: RunSpec) -> MissionConfig:
    base = MissionConfig(
        map=spec.map, robots=spec.robots, method=spec.method, sensors=spec.sensors, seed=spec.seed, plume=spec.plume
    )
    # a mismatch kind's model map and truth settings first; the sweep's own --set wins on the same key
    overrides = {**(mismatch_kind(spec.mismatch).overrides() if spec.mismatch else {}), **dict(spec.overrides)}
    return apply_overrides(base, overrides, flags=BENCH_FLAGS)


def design(
    maps: list[str],
    seeds: list[int],
    methods: list[str],
    sensors: list[str],
    robots: list[int],
    tag: str,
    overrides: dict[str, object],
    plumes: list[str] = (DEFAULT_PLUME_MODEL,),
    mismatches: list[MismatchKind] = (),
) -> list[RunSpec]:
    """Every run, ordered so the configurations of one trial (same map, seed, team size) are adjacent:
    a paired comparison is usable as soon as its trial is done, even if the sweep is cut short.
    With ``mismatches`` the maps are the kinds' truths (one row per kind, the kind's map)."""
    frozen = tuple(sorted(overrides.items()))
    cases = [(k.map, k.name) for k in mismatches] if mismatches else [(m, "") for m in maps]
    return [
        RunSpec(m, seed, method, sensor, n, tag, frozen, plume, kind)
        for m, kind in cases
        for seed in seeds
        for n in robots
        for plume in plumes
        for method in methods
        for sensor in sensors
    ]


# ---------------------------------------------------------------------------------------------- running


def limit_threads() -> None:
    """One thread per worker: the pool is the parallelism, nested BLAS/numba threads only contend."""
    for name in THREAD_ENV:
        os.environ[name] = "1"
    try:
        import numba

        numba.set_num_threads(1)
    except (ImportError, ValueError):
        pass


def warm_cache(spec: RunSpec, cache_dir: str | None) -> str:
    """Solve (or load) the map's wind and plume tables once, before the runs that share them start."""
    build_mission(mission_config(spec), cache_dir)
    return spec.map


def row_from_record(spec: RunSpec, record: dict) -> dict:
    """The CSV row of a run from its JSON record: the record's columns (tools.mission.record,
    CSV_COLUMNS) and the run's own (status, tag, overrides, failure); RecordError on a record of an
    unknown schema version."""
    row = {name: "" for name in COLUMNS}
    row.update(csv_cells(ResultRecord.from_json(record)))
    row.update(
        {
            "status": "ok",
            "tag": spec.tag,
            "overrides": json.dumps(dict(spec.overrides), sort_keys=True),
            "mismatch": spec.mismatch,
            # a record from before the plume axis flew the run's model
            "plume": row["plume"] if row["plume"] != "" else spec.plume,
        }
    )
    return row


def failed_row(spec: RunSpec, message: str) -> dict:
    row = {name: "" for name in COLUMNS}
    row.update(
        {
            "status": "failed",
            "tag": spec.tag,
            "map": spec.map,
            "seed": spec.seed,
            "method": spec.method,
            "sensors": spec.sensors,
            "robots": spec.robots,
            "overrides": json.dumps(dict(spec.overrides), sort_keys=True),
            "failure": " ".join(message.split())[:500],
            "plume": spec.plume,
            "mismatch": spec.mismatch,
        }
    )
    return row


def run_one(spec: RunSpec, cache_dir: str | None) -> dict:
    """Fly one run of the design and return its CSV row; an exception becomes a failed row."""
    try:
        record, _ = run_mission(mission_config(spec), cache_dir=cache_dir)
    except Exception as exc:  # noqa: BLE001 - a run's failure is data for the sweep, not a crash of it
        frame = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
        where = f" at {Path(frame.filename).name}:{frame.lineno}" if frame else ""
        return failed_row(spec, f"{type(exc).__name__}: {exc}{where}")
    return row_from_record(spec, record)


def completed_keys(path: Path, retry_failed: bool) -> set[tuple[str, ...]]:
    if not path.exists() or path.stat().st_size == 0:
        return set()
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    done = set()
    for row in rows:
        if retry_failed and row.get("status", "ok") != "ok":
            continue
        # files written before the plume axis existed hold exact-model rows
        done.add(
            tuple(
                (row.get(name, "") or "") if name != "plume" else (row.get("plume") or DEFAULT_PLUME_MODEL)
                for name in IDENTITY
            )
        )
    return done


class Progress(LineProgress):
    """done/total, ETA and the running success rate on one stderr line."""

    def __init__(self, total: int, stream: TextIO = sys.stderr, width: int = 28):
        super().__init__(total, "", stream, width)
        self.ok = self.success = self.failed = 0

    def update(self, row: dict) -> None:
        if row["status"] == "ok":
            self.ok += 1
            self.success += row["success"] is True or str(row["success"]) == "True"
        else:
            self.failed += 1
        rate = f"{100 * self.success / self.ok:.0f}% ({self.success}/{self.ok})" if self.ok else "-"
        super().update(f"success {rate}" + (f" failed {self.failed}" if self.failed else ""))


def existing_header(path: Path) -> list[str] | None:
    """The header of the CSV at ``path``; None when there is no file or it is empty."""
    if not path.exists() or path.stat().st_size == 0:
        return None
    with path.open(newline="") as fh:
        return next(csv.reader(fh), [])


# columns that are empty in a run without a model mismatch (wind_fit: without anemometers weighing
# an ensemble's models): a file of an older gsl-bench, which lacks
# them, still takes such rows (a row that fills one is refused by RowWriter.write)
EMPTY_UNLESS_SET = (
    "mismatch",
    "model_map",
    "source_in_model_solid",
    "wind_fit",
    "link_range_m",
    "radio_unheard",
    "radio_relays",
    "radio_air_bytes",
)


def check_columns(path: Path) -> None:
    """Refuse to append to a CSV whose header lacks columns the rows carry (they would be dropped
    silently: a file of an older gsl-bench has no credible-region columns, say)."""
    header = existing_header(path)
    missing = [name for name in COLUMNS if header is not None and name not in header and name not in EMPTY_UNLESS_SET]
    if missing:
        raise ConfigError(
            "--out",
            str(path),
            f"has no column{'s' if len(missing) > 1 else ''} {', '.join(missing)} (written by an older "
            "gsl-bench); the new rows would lose them, so write to a new file",
        )


class RowWriter:
    """Appends rows to the CSV, one flush per row, under the header the file already has; a file
    whose header lacks a column of :data:`COLUMNS` is refused (ConfigError, :func:`check_columns`)."""

    def __init__(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        check_columns(path)
        existing = existing_header(path)
        fresh = existing is None
        header = list(COLUMNS) if existing is None else existing
        self._header, self._path = set(header), str(path)
        self._fh = path.open("a", newline="")
        self._writer = csv.DictWriter(self._fh, fieldnames=header, extrasaction="ignore", restval="")
        if fresh:
            self._writer.writeheader()
            self._fh.flush()

    def write(self, row: dict) -> None:
        lost = [name for name in EMPTY_UNLESS_SET if row.get(name, "") not in ("", None) and name not in self._header]
        if lost:
            raise ConfigError(
                "--out",
                self._path,
                f"has no column {', '.join(lost)} (written by an older gsl-bench); write to a new file",
            )
        self._writer.writerow(row)
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()


def _report_failure(row: dict, spec: RunSpec, progress: Progress) -> None:
    if row["status"] != "ok":
        sep = "\n" if progress.tty else ""
        print(f"{sep}gsl-bench: run failed ({spec.label()}): {row['failure']}", file=sys.stderr)


def run_serial(specs: list[RunSpec], cache_dir: str | None, writer: RowWriter, progress: Progress) -> None:
    for spec in specs:
        row = run_one(spec, cache_dir)
        writer.write(row)
        _report_failure(row, spec, progress)
        progress.update(row)


def run_parallel(specs: list[RunSpec], jobs: int, cache_dir: str | None, writer: RowWriter, progress: Progress) -> None:
    saved = {name: os.environ.get(name) for name in THREAD_ENV}
    # spawned children import numpy/numba afresh, so the parent's environment is where the limit must be
    for name in THREAD_ENV:
        os.environ[name] = "1"
    try:
        pool = ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn"), initializer=limit_threads)
        try:
            _drive(pool, specs, jobs, cache_dir, writer, progress)
        except BaseException:
            # Ctrl-C or SIGTERM: stop the workers now; left alone they would finish (or, with the
            # parent gone, outlive) the missions they are flying
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                proc.terminate()
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown(wait=True)
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _drive(
    pool: ProcessPoolExecutor,
    specs: list[RunSpec],
    jobs: int,
    cache_dir: str | None,
    writer: RowWriter,
    progress: Progress,
) -> None:
    warm: dict[tuple[str, str], RunSpec] = {}
    for spec in specs:
        warm.setdefault((spec.map, spec.plume), spec)  # each plume model has its own table
    warm_futures = {pool.submit(warm_cache, spec, cache_dir): spec for spec in warm.values()}
    for future, spec in warm_futures.items():
        exc = future.exception()
        if exc is not None:
            # the runs of this map will fail on their own and be recorded; say why once here
            print(f"gsl-bench: preparing map {spec.map} failed: {type(exc).__name__}: {exc}", file=sys.stderr)
    pending: dict[Future, RunSpec] = {}
    queue = iter(specs)
    # a bounded queue keeps submission order ≈ execution order and a trial's runs together
    for spec in queue:
        pending[pool.submit(run_one, spec, cache_dir)] = spec
        if len(pending) >= 2 * jobs:
            break
    while pending:
        finished, _ = wait(pending, return_when=FIRST_COMPLETED)
        for future in finished:
            spec = pending.pop(future)
            exc = future.exception()
            row = failed_row(spec, f"worker died: {type(exc).__name__}: {exc}") if exc else future.result()
            writer.write(row)
            _report_failure(row, spec, progress)
            progress.update(row)
            nxt = next(queue, None)
            if nxt is not None:
                pending[pool.submit(run_one, nxt, cache_dir)] = nxt


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C: finished rows are kept, the workers are stopped."""


def _terminated(signum, frame) -> None:
    raise Terminated()


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="gsl-bench", description=__doc__)
    parser.add_argument(
        "--maps", default=",".join(builtin_map_names()), help="comma list of maps (default: all built-in)"
    )
    parser.add_argument(
        "--seeds",
        default="0-29",
        help="seeds: 'dev' (0-9, the only ones tuned on), 'test' (100-129, reported, never tuned "
        "on), or ranges and lists, e.g. 0-4,7",
    )
    parser.add_argument(
        "--methods",
        default=",".join(paper_methods()),
        help=f"comma list from {', '.join(method_names())}, or 'all' (default: the paper's two)",
    )
    parser.add_argument(
        "--sensors", default=",".join(SENSOR_SETTINGS), help=f"comma list from {', '.join(SENSOR_SETTINGS)}"
    )
    parser.add_argument("--robots", default="3", help="team sizes, e.g. 2,3,5")
    parser.add_argument(
        "--plume",
        default=DEFAULT_PLUME_MODEL,
        help=f"comma list of plume models from {', '.join(PLUME_MODELS)}",
    )
    parser.add_argument(
        "--model-map",
        default="",
        help="the map the robots believe, for every run (default: each run's truth map; docs/mismatch.md)",
    )
    parser.add_argument(
        "--mismatch",
        default="none",
        help="model-mismatch kinds instead of --maps: 'dev', 'test', 'all' or a comma list "
        f"({', '.join(mismatch_kind_names())}); each flies on its own truth map (docs/mismatch.md)",
    )
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes (default: all cores)")
    parser.add_argument(
        "--out",
        type=out_folder("results.csv"),
        default=str(DEFAULT_OUT),
        help="folder of results.csv, appended and resumed (a path ending in .csv: that file)",
    )
    parser.add_argument(
        "--cache-dir", default=None, help="wind/plume cache (default: $GSL_SWARM_CACHE or ~/.cache/gsl-swarm)"
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key by dotted path, e.g. robot.estimator.lag_aware=true (repeatable)",
    )
    parser.add_argument(
        "--preset",
        choices=tuple(PRESETS),
        default="default",
        help="a named set of overrides applied before --set (--set wins on the same key) and recorded "
        "with them in the overrides column: 'paper' is the paper's algorithm exactly; a preset other "
        "than 'default' tags the rows with its name unless --tag is given",
    )
    parser.add_argument(
        "--tag",
        default=None,
        help="label written into every row; part of a row's identity (ablations). Default: the "
        "--preset name, or none (untagged) with the default preset",
    )
    parser.add_argument("--retry-failed", action="store_true", help="re-run rows whose status is not ok")
    parser.add_argument(
        "--cluster",
        default=None,
        metavar="ADDRESS",
        help="run on a Dask distributed scheduler, e.g. tcp://host:8786 (docs/cluster.md)",
    )
    return parser


def _plan(args: argparse.Namespace) -> list[RunSpec]:
    """The runs the command line asks for, every distinct configuration validated now, not in a
    worker an hour into the sweep; raises GslError on a bad command line."""
    maps = [m.strip() for m in args.maps.split(",") if m.strip()]
    if not maps:
        raise ConfigError("<command line>", "--maps", "empty list")
    for name in maps:
        resolve_map(name)
    seeds = parse_seeds(args.seeds)
    robots = parse_int_list(args.robots, "--robots")
    methods = (
        list(method_names()) if args.methods == "all" else parse_name_list(args.methods, method_names(), "--methods")
    )
    sensors = parse_name_list(args.sensors, SENSOR_SETTINGS, "--sensors")
    plumes = parse_name_list(args.plume, list(PLUME_MODELS), "--plume")
    if args.jobs < 1:
        raise ConfigError("<command line>", "--jobs", f"must be >= 1, got {args.jobs}")
    overrides = {**preset_overrides(args.preset), **parse_set(args.overrides)}
    if args.model_map:
        if "model_map" in overrides:
            raise ConfigError("--set", "model_map", "is given with --model-map too; give one or the other")
        resolve_map(args.model_map)
        overrides["model_map"] = args.model_map
    tag = run_tag(args.tag, args.preset)
    try:
        mismatches = select_mismatch(args.mismatch)
    except ValueError as exc:
        raise ConfigError("<command line>", "--mismatch", str(exc)) from None
    specs = design(maps, seeds, methods, sensors, robots, tag, overrides, plumes, mismatches)
    for k in mismatches:  # each kind's maps read and its settings checked now
        mission_config(
            RunSpec(
                k.map, seeds[0], methods[0], sensors[0], robots[0], tag, tuple(overrides.items()), plumes[0], k.name
            )
        )
        resolve_map(k.map)
        if k.model_map:
            resolve_map(k.model_map)
    for n in robots:
        for method in methods:
            for sensor in sensors:
                for plume in plumes:
                    mission_config(RunSpec(maps[0], seeds[0], method, sensor, n, tag, tuple(overrides.items()), plume))
    _check_plume_column(Path(args.out), plumes)
    return specs


def run_tag(tag: str | None, preset: str) -> str:
    """The rows' tag: ``--tag`` when given (``''`` included), else the preset's name, untagged for
    the default preset, so rows of two presets keep apart identities in one CSV."""
    if tag is not None:
        return tag
    return "" if preset == "default" else preset


def _check_plume_column(out: Path, plumes: list[str]) -> None:
    """Refuse to append rows of a non-default plume model to a CSV that has no plume column."""
    if plumes != [DEFAULT_PLUME_MODEL] and out.exists() and out.stat().st_size:
        with out.open(newline="") as fh:
            if "plume" not in next(csv.reader(fh), []):
                raise ConfigError(
                    "--out",
                    str(out),
                    "was written without a plume column; its rows would "
                    "not say which plume model made them (write to a new file)",
                )


def _sweep(todo: list[RunSpec], args: argparse.Namespace, out: Path) -> int:
    """Run ``todo`` into ``out`` (on a Dask cluster with --cluster, serially with --jobs 1, else in a
    pool); the exit status."""
    if not todo:
        print(out)
        return 0
    writer = RowWriter(out)
    progress = Progress(len(todo))
    previous = signal.signal(signal.SIGTERM, _terminated)  # SIGTERM ends the sweep as Ctrl-C does
    try:
        if args.cluster:
            from tools import cluster  # lazy: a local sweep never imports distributed

            tasks = cluster.SweepTasks(run_one, warm_cache, failed_row, limit_threads, _report_failure)
            cluster.run_cluster(todo, args.cluster, args.cache_dir, writer, progress, tasks)
        elif args.jobs == 1:
            # in-process: the same run_one, no pool start-up, and a debugger sees the runs
            run_serial(todo, args.cache_dir, writer, progress)
        else:
            run_parallel(todo, min(args.jobs, len(todo)), args.cache_dir, writer, progress)
    except KeyboardInterrupt as exc:
        progress.close()
        print(f"gsl-bench: interrupted; finished rows are in {out} and a rerun resumes", file=sys.stderr)
        return 128 + signal.SIGTERM if isinstance(exc, Terminated) else 130
    except GslError as exc:  # --cluster: a scheduler unreachable or lost, workers without gsl-swarm
        progress.close()
        print(f"gsl-bench: {exc}", file=sys.stderr)
        return 2
    finally:
        signal.signal(signal.SIGTERM, previous)
        writer.close()
    progress.close()
    print(out)
    return 1 if progress.failed else 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    out = Path(args.out)
    try:
        specs = _plan(args)
        done = completed_keys(out, args.retry_failed)
        todo = [s for s in specs if s.key() not in done]
        if todo:
            check_columns(out)  # a finished sweep still resumes (to nothing) in an older file
    except GslError as exc:
        print(f"gsl-bench: {exc}", file=sys.stderr)
        return 2
    skipped = len(specs) - len(todo)
    if skipped:
        print(f"gsl-bench: {skipped} of {len(specs)} runs already in {out}; running {len(todo)}", file=sys.stderr)
    return _sweep(todo, args, out)


if __name__ == "__main__":
    sys.exit(main())
