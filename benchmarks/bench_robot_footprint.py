"""Robot process footprint: memory (PSS, RSS) and CPU to ready of every ``swarm-robot`` of a real
``swarm-up`` mission, and the import of the robot role alone. Prints markdown; --out writes it.

    .venv/bin/python benchmarks/bench_robot_footprint.py --teams 3,8 --out docs/benchmarks-footprint.md

What is measured:

* **PSS / RSS** of each robot process, from ``/proc/<pid>/smaps_rollup``, sampled every
  ``--interval-s`` from its start to its exit: its PSS while the mission runs (the median of the
  samples after the launcher's ``all N robots ready``) and the peaks of its whole life. PSS
  (proportional set size) counts a page shared by n processes as 1/n of it to each: the honest
  share of the host's memory per robot, where RSS counts every shared library and shared file
  page in full in every process.
* **CPU to ready**: user + system time of the robot process (``/proc/<pid>/stat`` utime + stime,
  10 ms ticks) read when its log line ``ready: subscribed, … saying hello`` reaches the launcher
  (a few ms after it was written: the robot idles on a condition variable then). It covers the
  interpreter start, the imports, reading the mission, the knowledge from the cache (wind, plume
  table, digest checks), building the robot, opening the Zenoh session and waiting for its peers.
  *CPU to built* is the same at the line ``robot N of M on MAP …`` (everything but Zenoh).
* **Import of the robot role alone**: ``python -c "import tools.swarm_cli, swarm.node.adapter"``
  (what ``python -m tools.swarm_cli robot`` imports before it reads its flags), its wall time,
  user + system CPU and max RSS (``os.wait4``), median of ``--import-repeat`` runs; and, from one
  ``python -X importtime`` run, the self time summed by top-level package.

The PIDs come from the launcher's ``swarm-up: started … robot i (pid P)`` line, the ready lines
from its streamed child logs (so the launcher runs without ``--quiet``). Before the measured
runs one whole mission per team size warms the wind / plume cache and the numba cache, which a
first run would otherwise build (not what is measured).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from tables import emit  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ROBOT_IMPORT = "import tools.swarm_cli, swarm.node.adapter"
CLK_TCK = os.sysconf("SC_CLK_TCK")
STARTED = re.compile(r"robot (\d+) \(pid (\d+)\)")
CHILD_LINE = re.compile(r"^\[\s*robot (\d+)\] \S+ \w+ (.*)$")
SMAPS_KEYS = ("Rss", "Pss", "Pss_Anon", "Pss_File", "Pss_Shmem")


def smaps_rollup(pid: int) -> dict[str, int] | None:
    """kB of the SMAPS_KEYS of ``pid``, None once it is gone."""
    try:
        text = Path(f"/proc/{pid}/smaps_rollup").read_text()
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    out = {}
    for line in text.splitlines():
        key, _, rest = line.partition(":")
        if key in SMAPS_KEYS:
            out[key] = int(rest.split()[0])
    return out or None


def cpu_s(pid: int) -> float | None:
    """utime + stime of ``pid`` (s), None once it is gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = stat[stat.rindex(")") + 2 :].split()  # field 3 onwards; utime, stime are fields 14, 15
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


class Sampler(threading.Thread):
    """Samples smaps_rollup and the CPU time of the robots' PIDs every ``interval_s`` until
    stopped; ``running`` is set by the caller once the mission runs (every robot ready)."""

    def __init__(self, interval_s: float):
        super().__init__(daemon=True)
        self.interval_s = interval_s
        self.pids: dict[int, int] = {}  # robot id -> pid
        self.series: dict[int, list[tuple[bool, dict[str, int]]]] = defaultdict(list)  # (running, sample)
        self.last_cpu: dict[int, float] = {}
        self.running = False
        self._halt = threading.Event()

    def run(self) -> None:
        while not self._halt.wait(self.interval_s):
            for rid, pid in list(self.pids.items()):
                s, cpu = smaps_rollup(pid), cpu_s(pid)
                if s is None or cpu is None:
                    continue
                self.series[rid].append((self.running, s))
                self.last_cpu[rid] = cpu

    def stop(self) -> None:
        self._halt.set()
        self.join()

    def summary(self, rid: int) -> dict[str, float]:
        """kB: peak PSS, PSS anon, PSS file, RSS over the run; median PSS while the mission ran."""
        samples = [s for _, s in self.series.get(rid, [])]
        if not samples:
            return {}
        mission = [s["Pss"] for running, s in self.series[rid] if running] or [s["Pss"] for s in samples]
        out = {f"peak_{k}": float(max(s.get(k, 0) for s in samples)) for k in SMAPS_KEYS}
        out["mission_Pss"] = statistics.median(mission)
        out["cpu_end"] = self.last_cpu.get(rid, float("nan"))
        return out


def mission(launcher_args: list[str], interval_s: float) -> dict:
    """One swarm-up run: per robot its memory summary, CPU at built / ready / its last sample; the record."""
    sampler = Sampler(interval_s)
    built: dict[int, float] = {}
    ready: dict[int, float] = {}
    age_ready: dict[int, float] = {}
    with tempfile.TemporaryDirectory() as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "tools.launcher", "--json", "--out", out, *launcher_args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=ROOT,
        )
        assert proc.stderr is not None and proc.stdout is not None
        sampler.start()
        tail: list[str] = []
        for line in proc.stderr:
            line = line.rstrip("\n")
            tail = (tail + [line])[-40:]
            if line.startswith("swarm-up: started "):
                sampler.pids.update({int(r): int(p) for r, p in STARTED.findall(line)})
                continue
            if line.startswith("swarm-up: all ") and "mission running" in line:
                sampler.running = True
                continue
            m = CHILD_LINE.match(line)
            if not m:
                continue
            rid, msg = int(m.group(1)), m.group(2)
            pid = sampler.pids.get(rid)
            if pid is None:
                continue
            if msg.startswith(f"robot {rid} of "):
                built[rid] = cpu_s(pid) or float("nan")
            elif msg.startswith("ready: "):
                ready[rid] = cpu_s(pid) or float("nan")
                age_ready[rid] = process_age_s(pid)
        stdout = proc.stdout.read()
        rc = proc.wait()
        sampler.stop()
    if rc != 0:
        raise RuntimeError(f"swarm-up {' '.join(launcher_args)} failed ({rc}):\n" + "\n".join(tail))
    record = json.loads(stdout.strip().splitlines()[-1])
    return {
        "robots": sorted(sampler.pids),
        "memory": {rid: sampler.summary(rid) for rid in sampler.pids},
        "built": built,
        "ready": ready,
        "age_ready": age_ready,
        "record": record,
    }


def process_age_s(pid: int) -> float:
    """Wall seconds since ``pid`` started (10 ms ticks)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return float("nan")
    start = int(stat[stat.rindex(")") + 2 :].split()[19]) / CLK_TCK  # field 22, starttime
    return float(Path("/proc/uptime").read_text().split()[0]) - start


STAGES = """
import json, resource, sys
out = []
def stage(name):
    rollup = open("/proc/self/smaps_rollup").read().splitlines()[1:]
    kb = {line.split(":")[0]: int(line.split()[1]) for line in rollup if line}
    ru = resource.getrusage(resource.RUSAGE_SELF)
    out.append([name, ru.ru_utime + ru.ru_stime, kb["Pss"], kb["Pss_Anon"], kb["Pss_File"], len(sys.modules)])
stage("interpreter")
import numpy as np
stage("numpy")
import tools.swarm_cli, swarm.node.adapter
stage("the robot role's imports")
from tools.mission import MissionConfig, build_robot, mission_knowledge
config = MissionConfig(map=sys.argv[1])
knowledge = mission_knowledge(config)
stage("knowledge from the cache")
robot = build_robot(config, 0, knowledge)
stage("robot 0 built")
from swarm.estimator import EstimatorParams, RankEstimator
estimator = RankEstimator(knowledge.grid.n_candidates, EstimatorParams())
estimator.add(1.0, knowledge.table.predict(np.array([[1.0, 1.0]]))[0])
stage("first estimator update (numba loads its cached kernels)")
print(json.dumps(out))
"""


def stages(map_name: str, tree: Path = ROOT) -> list[list]:
    """[name, CPU s, PSS kB, PSS anon kB, PSS file kB, modules] after each step of a robot's start,
    in one process of its own, on the code of ``tree``."""
    out = subprocess.run(
        [sys.executable, "-c", STAGES, map_name], cwd=tree, capture_output=True, text=True, check=True
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def import_run(extra: list[str], tree: Path = ROOT) -> tuple[float, float, int, str]:
    """(wall s, user + system CPU s, max RSS kB, stderr) of ``python [extra] -c ROBOT_IMPORT`` on
    the code of ``tree``."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, *extra, "-c", ROBOT_IMPORT], cwd=tree, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    err = proc.stderr.read()
    _, status, ru = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{ROBOT_IMPORT!r} failed:\n{err[-2000:]}")
    return wall, ru.ru_utime + ru.ru_stime, ru.ru_maxrss, err


def compare(baseline: Path, map_name: str, repeat: int) -> list[str]:
    """Markdown: the import alone and the step-by-step start on ``baseline`` (another checkout, e.g.
    ``git archive <commit> | tar -x -C DIR``) and on this tree, run alternately, so that both see
    the same host (its load and clock drift between minutes)."""
    rows: dict[str, list] = {"baseline": [], "this tree": []}
    steps: dict[str, list] = {"baseline": [], "this tree": []}
    for _ in range(repeat):
        for name, tree in (("baseline", baseline), ("this tree", ROOT)):
            rows[name].append(import_run([], tree))
            steps[name].append(stages(map_name, tree))
    lines = [
        "",
        f"## Against a baseline, alternately ({repeat} × each)",
        "",
        f"Baseline: the code in `{baseline}`. Medians; CPU user + sys.",
        "",
        "| code | import: CPU (s) | import: max RSS (MB) | built: CPU (s) | built: PSS anon (MB) "
        "| first update: CPU (s) | first update: PSS anon (MB) | modules at the end |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in rows:
        built = [next(r for r in run if r[0] == "robot 0 built") for run in steps[name]]
        first = [run[-1] for run in steps[name]]
        lines.append(
            f"| {name} | {med([r[1] for r in rows[name]]):.2f} | {med([r[2] for r in rows[name]]) / 1024:.0f} | "
            f"{med([b[1] for b in built]):.2f} | {med([b[3] for b in built]) / 1024:.0f} | "
            f"{med([f[1] for f in first]):.2f} | {med([f[3] for f in first]) / 1024:.0f} | {first[-1][5]} |"
        )
    return lines


def importtime_by_package(stderr: str) -> dict[str, float]:
    """Self import time (s) summed by top-level package, from ``-X importtime`` output."""
    out: dict[str, float] = defaultdict(float)
    for line in stderr.splitlines():
        if not line.startswith("import time:") or "self [us]" in line:
            continue
        self_us, _cum, name = (p.strip() for p in line[len("import time:") :].split("|"))
        out[name.split(".")[0]] += int(self_us) / 1e6
    return dict(out)


def med(values) -> float:
    values = [v for v in values if v == v]
    return statistics.median(values) if values else float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--map", default="wind_tunnel")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--teams", default="3", help="team sizes, comma-separated (e.g. 3,8)")
    ap.add_argument("--repeat", type=int, default=2, help="missions per team size")
    ap.add_argument("--import-repeat", type=int, default=5)
    ap.add_argument("--interval-s", type=float, default=0.05)
    ap.add_argument("--label", default="", help="a note for the table (e.g. before / after)")
    ap.add_argument(
        "--baseline", default=None, metavar="DIR", help="also compare the start against the code in DIR, alternately"
    )
    ap.add_argument("--compare-repeat", type=int, default=5)
    ap.add_argument("--topology", choices=("peer", "router"), default="peer", help="swarm-up's topology")
    ap.add_argument(
        "--no-warm", action="store_true", help="skip the warm-up mission per team size (caches already warm)"
    )
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    teams = [int(v) for v in args.teams.split(",") if v]
    base = ["--map", args.map, "--seed", str(args.seed), "--topology", args.topology, "--start-timeout-s", "600"]
    load_start = os.getloadavg()[0]

    for m in [] if args.no_warm else teams:  # warm the caches (wind, plume table, numba) outside the measurement
        mission(base + ["--robots", str(m)], args.interval_s)

    imports = [import_run([]) for _ in range(args.import_repeat)]
    by_pkg = importtime_by_package(import_run(["-X", "importtime"])[3])
    mods = subprocess.run(
        [sys.executable, "-c", ROBOT_IMPORT + "; import sys; print(len(sys.modules))"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()

    cmd = " ".join(["benchmarks/bench_robot_footprint.py", *(sys.argv[1:] if argv is None else argv)])
    lines = [
        "# Robot process footprint" + (f" ({args.label})" if args.label else ""),
        "",
        f"Command: `.venv/bin/python {cmd}` ({datetime.date.today()}, {os.cpu_count()}-core machine, "
        f"Python {platform.python_version()}). Map {args.map}, seed {args.seed}, lockstep, {args.topology} topology, "
        f"warm caches{' (from earlier runs: no warm-up mission)' if args.no_warm else ''}; {args.repeat} missions per team size, PSS / RSS sampled every {args.interval_s:g} s. "
        f"Load average (1 min) {load_start:.1f} at the start, {{load_end}} at the end: other work on the host "
        "inflates CPU times (shared caches and cores) and wall times.",
        "",
        "## Per robot process in a mission",
        "",
        "Per robot: PSS while the mission runs (the median of its samples from the launcher's "
        "`all N robots ready` to its exit) and the peaks over its whole life (PSS, its anonymous and "
        "file-backed parts, RSS); then the median over the robots of all runs, the largest in brackets. "
        "A peak PSS depends on which process first touched a shared page (it is counted in full until "
        "another one maps it), so it scatters more than the mission PSS. CPU to built: at the log line "
        "`robot N of M on …` (imports, mission, knowledge, robot); CPU to ready: at `ready: subscribed …` "
        "(adds the Zenoh session and the wait for the peers); wall to ready: the process's age then; "
        "CPU at the end: at its last sample (≤ one interval before it exits).",
        "",
        "| robots | PSS in mission (MB) | peak PSS (MB) | peak PSS anon (MB) | peak PSS file (MB) | peak RSS (MB) "
        "| CPU to built (s) | CPU to ready (s) | wall to ready (s) | CPU at the end (s) | result |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m in teams:
        runs = [mission(base + ["--robots", str(m)], args.interval_s) for _ in range(args.repeat)]
        mem = [r["memory"][i] for r in runs for i in r["robots"] if r["memory"].get(i)]

        def col(values, scale=1 / 1024, fmt=".0f"):
            values = [v for v in values if v == v]
            return f"{med(values) * scale:{fmt}} ({max(values) * scale:{fmt}})" if values else "n/a"

        def per_robot(key):
            return [r[key].get(i, float("nan")) for r in runs for i in r["robots"]]

        rec = runs[-1]["record"]
        result = f"error {rec['error_m']:.2f} m, {rec['iterations']} it."
        lines.append(
            f"| {m} | {col([x['mission_Pss'] for x in mem])} | {col([x['peak_Pss'] for x in mem])} | "
            f"{col([x['peak_Pss_Anon'] for x in mem])} | {col([x['peak_Pss_File'] for x in mem])} | "
            f"{col([x['peak_Rss'] for x in mem])} | {col(per_robot('built'), 1, '.2f')} | "
            f"{col(per_robot('ready'), 1, '.2f')} | {col(per_robot('age_ready'), 1, '.2f')} | "
            f"{col([x['cpu_end'] for x in mem], 1, '.2f')} | {result} |"
        )
        print(lines[-1], flush=True)

    walls, cpus, maxrss = zip(*((w, c, r) for w, c, r, _ in imports))
    steps = stages(args.map)
    lines += [
        "",
        "## A robot's start, step by step",
        "",
        "One process doing what `swarm-robot` does (without Zenoh, not in a mission); CPU (user + sys) and "
        "memory after each step. Its anonymous memory is its own; its PSS of file pages (libraries, the "
        "mapped table) depends on what else on the host maps them at that moment.",
        "",
        "| step | CPU (s) | PSS (MB) | PSS anon (MB) | PSS file (MB) | modules |",
        "|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {n} | {c:.2f} | {p / 1024:.0f} | {a / 1024:.0f} | {f / 1024:.0f} | {m} |" for n, c, p, a, f, m in steps
    ]
    lines += [
        "",
        "## Import of the robot role alone",
        "",
        f'`python -c "{ROBOT_IMPORT}"`: median of {args.import_repeat} runs; {mods} modules in sys.modules.',
        "",
        "| wall (s) | CPU user + sys (s) | max RSS (MB) |",
        "|---|---|---|",
        f"| {med(walls):.2f} | {med(cpus):.2f} | {med(maxrss) / 1024:.0f} |",
        "",
        "Self import time by top-level package (one `-X importtime` run, which adds its own overhead), the largest:",
        "",
        "| package | self time (s) |",
        "|---|---|",
    ]
    top = sorted(by_pkg.items(), key=lambda kv: -kv[1])
    for name, s in top[:12]:
        lines.append(f"| {name} | {s:.3f} |")
    lines.append(f"| (all {len(by_pkg)} packages) | {sum(by_pkg.values()):.3f} |")
    if args.baseline:
        lines += compare(Path(args.baseline).resolve(), args.map, args.compare_repeat)
    lines[2] = lines[2].replace("{load_end}", f"{os.getloadavg()[0]:.1f}")
    return emit(lines, args.out)


if __name__ == "__main__":
    sys.exit(main())
