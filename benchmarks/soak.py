"""Soak (issue 29 item 6): swarm-up missions back to back for a stated time, each with random
faults together — SIGKILL of a robot, of the world (restarted from its checkpoint), of the router;
link loss and partitions; a live MCAP recorder on every mission — and after each mission the
checks a long-running deployment needs:

- **recorded**: the launcher's result record was written (or, where a fault must end the run —
  the router killed — the run ended naming it), and the MCAP recording opens and holds beliefs;
- **recovery counted**: the recovery counters of the robots' own reports, as the recorder heard
  them, sum to the record's (every request and reply counted once), and a mission without link
  loss asks nothing again;
- **nothing leaked**: every process the launcher started (and any restarted world) is gone, no
  process is given the mission's file (every child of the run is), no socket listens on its endpoints, and the temp
  folder its processes were given is empty;
- **memory flat**: the peak resident memory of the mission's processes and the host's available
  memory after it, whose drift across missions the report fits.

    .venv/bin/python benchmarks/soak.py --minutes 60 --out docs/soak

Every fault is drawn from one seeded generator (``--seed``), so the same seed gives the same
schedule of faults (the missions' outcomes may still differ with the host's timing: a kill lands
where the mission is when its line appears). One CSV row per mission (OUT/soak.csv) and a report
(OUT/README.md, ``python benchmarks/soak.py --report OUT``) listing every fault and its outcome.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tools.progress import LineProgress, duration  # noqa: E402

MAPS = ("wind_tunnel", "office", "lab")
MAX_TIME_S = 150.0  # a mission's simulated budget: most declare well before it
MISSION_TIMEOUT_S = 300.0  # wall clock; a mission past it is killed and counted as hung
SAMPLE_S = 1.0  # the memory sampler's period
KILL_AT_ITERATION = (1, 2, 3)  # a kill fires when the first robot logs this iteration


@dataclass(frozen=True)
class Plan:
    """One mission of the soak and the faults injected into it."""

    index: int
    seed: int
    map: str
    robots: int
    topology: str
    link_loss: float = 0.0
    partition: str = ""  # "R@t0-t1", robot R cut off during [t0, t1) s of simulated time
    kill_robot: int = -1  # the robot SIGKILLed (-1: none)
    kill_robot_at: int = 0  # ... when a robot first logs this iteration
    kill_world_at: int = 0  # the world SIGKILLed at this iteration (0: never); restarted once
    kill_router_at: int = 0  # the router SIGKILLed at this iteration (0: never; router topology)

    @property
    def prefix(self) -> str:
        return f"soak{self.index}"

    def faults(self) -> list[str]:
        out = []
        if self.link_loss:
            out.append(f"loss {self.link_loss:g}")
        if self.partition:
            out.append(f"partition {self.partition}")
        if self.kill_robot >= 0:
            out.append(f"SIGKILL robot {self.kill_robot} at iteration {self.kill_robot_at}")
        if self.kill_world_at:
            out.append(f"SIGKILL world at iteration {self.kill_world_at}")
        if self.kill_router_at:
            out.append(f"SIGKILL router at iteration {self.kill_router_at}")
        return out


def draw_plan(rng: np.random.Generator, index: int) -> Plan:
    """Mission ``index``'s map, team and faults, from the soak's generator: each fault is drawn
    on its own, so several often come together."""
    robots = int(rng.choice([3, 4]))
    topology = "router" if rng.random() < 0.4 else "peer"
    loss = float(rng.choice([0.1, 0.3])) if rng.random() < 0.4 else 0.0
    partition = ""
    if rng.random() < 0.3:
        t0 = int(rng.integers(10, 40))
        partition = f"{int(rng.integers(0, robots))}@{t0}-{t0 + int(rng.integers(20, 60))}"
    kill_robot, kill_robot_at = -1, 0
    if rng.random() < 0.4:
        kill_robot, kill_robot_at = int(rng.integers(0, robots)), int(rng.choice(KILL_AT_ITERATION))
    kill_world_at = int(rng.choice(KILL_AT_ITERATION)) if rng.random() < 0.35 else 0
    kill_router_at = int(rng.choice(KILL_AT_ITERATION)) if topology == "router" and rng.random() < 0.3 else 0
    return Plan(
        index,
        seed=int(rng.integers(0, 10_000)),
        map=str(rng.choice(MAPS)),
        robots=robots,
        topology=topology,
        link_loss=loss,
        partition=partition,
        kill_robot=kill_robot,
        kill_robot_at=kill_robot_at,
        kill_world_at=kill_world_at,
        kill_router_at=kill_router_at,
    )


def swarm_up_argv(plan: Plan, out: Path) -> list[str]:
    """The launcher's command line for ``plan`` (its record, trajectories and MCAP under ``out``)."""
    argv = [sys.executable, "-m", "tools.launcher", "--json", "--out", str(out / "run")]
    argv += ["--map", plan.map, "--robots", str(plan.robots), "--seed", str(plan.seed)]
    argv += ["--max-time-s", f"{MAX_TIME_S:g}", "--topology", plan.topology, "--prefix", plan.prefix]
    argv += ["--record", str(out / "mission.mcap"), "--world-restarts", "1"]
    if plan.link_loss:
        argv += ["--link-loss", f"{plan.link_loss:g}"]
    if plan.partition:
        argv += ["--partition", plan.partition]
    return argv


# ------------------------------------------------------------------------------ one mission
class Mission:
    """One swarm-up run in the background: its stderr read line by line, the plan's kills fired
    on the lines they wait for, the resident memory of its processes sampled."""

    def __init__(self, plan: Plan, out: Path, env: dict[str, str]):
        self.plan, self.out = plan, out
        self.tmp = out / "tmp"
        self.tmp.mkdir(parents=True, exist_ok=True)
        env = dict(env, TMPDIR=str(self.tmp), PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            swarm_up_argv(plan, out), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
        )
        self.lines: list[str] = []
        self.pids: dict[str, int] = {}  # name → pid, from the launcher's own lines
        self.extra_pids: list[int] = []  # restarted worlds
        self.ports: list[int] = []
        self.fired: list[str] = []
        self.peak_rss_mb = 0.0
        self._pending = self._kills()
        self._done = threading.Event()
        self._stdout = ""
        threads = [self._read_stderr, self._read_stdout, self._sample]
        self._threads = [threading.Thread(target=t, daemon=True) for t in threads]
        for t in self._threads:
            t.start()

    @property
    def mission_file(self) -> Path:
        """The mission file the launcher writes and hands every child (``--mission``)."""
        return self.out / "run" / "mission.json"

    def _kills(self) -> list[tuple[int, str]]:
        p = self.plan
        kills = []
        if p.kill_robot >= 0:
            kills.append((p.kill_robot_at, f"robot {p.kill_robot}"))
        if p.kill_world_at:
            kills.append((p.kill_world_at, "world"))
        if p.kill_router_at:
            kills.append((p.kill_router_at, "router"))
        return kills

    def _read_stdout(self) -> None:
        assert self.proc.stdout is not None
        self._stdout = self.proc.stdout.read()

    def _read_stderr(self) -> None:
        assert self.proc.stderr is not None
        for raw in self.proc.stderr:
            line = raw.rstrip("\n")
            self.lines.append(line)
            self._parse(line)
        self._done.set()

    def _parse(self, line: str) -> None:
        if m := re.match(r"swarm-up: started (.*)", line):
            self.pids = {n: int(pid) for n, pid in re.findall(r"(\w+(?: \d+)?) \(pid (\d+)\)", m.group(1))}
        elif m := re.match(r"swarm-up: endpoints (.*)", line):
            self.ports = [int(p) for p in re.findall(r":(\d+)(?:,|$)", m.group(1))]
        elif m := re.search(r"restarting the world from \S+ \(restart \d+ of \d+\): world \(pid (\d+)\)", line):
            self.extra_pids.append(int(m.group(1)))
        elif m := re.search(r"\biteration (\d+) at t_sim", line):
            self._fire(int(m.group(1)))

    def _fire(self, iteration: int) -> None:
        due = [(at, name) for at, name in self._pending if iteration >= at]
        for at, name in due:
            self._pending.remove((at, name))
            pid = self.extra_pids[-1] if name == "world" and self.extra_pids else self.pids.get(name)
            if pid is None:
                continue
            try:
                os.kill(pid, signal.SIGKILL)
                self.fired.append(f"{name} at iteration {iteration}")
            except ProcessLookupError:
                self.fired.append(f"{name} already gone at iteration {iteration}")

    def _sample(self) -> None:
        while not self._done.wait(SAMPLE_S):
            pids = [*self.pids.values(), *self.extra_pids]
            self.peak_rss_mb = max(self.peak_rss_mb, sum(rss_mb(p) for p in pids))

    def finish(self) -> tuple[int, dict | None, float]:
        """Wait for the run (killed past MISSION_TIMEOUT_S): (exit code, record or None, wall s)."""
        t0 = time.monotonic()
        try:
            rc = self.proc.wait(timeout=MISSION_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait()
            self.lines.append("soak: the launcher did not end within the timeout; killed")
        for t in self._threads:
            t.join(timeout=10)
        record = None
        if self._stdout.strip():
            try:
                record = json.loads(self._stdout)
            except json.JSONDecodeError:
                record = None
        return rc, record, time.monotonic() - t0


# ----------------------------------------------------------------------------- the checks
def rss_mb(pid: int) -> float:
    """A process's resident set (MB); 0 when it is gone."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        pass
    return 0.0


def alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, which its parent has not reaped yet, does not)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


def alive_after(pids: list[int], timeout_s: float = 10.0) -> list[int]:
    """The ``pids`` still running ``timeout_s`` after the launcher ended (polled with a deadline)."""
    deadline = time.monotonic() + timeout_s
    left = [p for p in pids if alive(p)]
    while left and time.monotonic() < deadline:
        time.sleep(0.1)  # polling process state, with a deadline
        left = [p for p in left if alive(p)]
    return left


def processes_with(needle: str) -> list[int]:
    """PIDs of running processes whose command line holds ``needle`` as a whole argument."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            args = (entry / "cmdline").read_bytes().split(b"\0")
        except (FileNotFoundError, ProcessLookupError, PermissionError):
            continue
        if needle.encode() in args and alive(int(entry.name)):
            found.append(int(entry.name))
    return found


def listening(ports: list[int]) -> list[int]:
    """Those of ``ports`` on which a TCP socket listens now (/proc/net/tcp and tcp6)."""
    want, found = set(ports), set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            rows = Path(table).read_text().splitlines()[1:]
        except FileNotFoundError:
            continue
        for row in rows:
            cols = row.split()
            port = int(cols[1].rsplit(":", 1)[1], 16)
            if cols[3] == "0A" and port in want:  # 0A: LISTEN
                found.add(port)
    return sorted(found)


def mem_available_mb() -> float:
    with open("/proc/meminfo") as fh:
        for line in fh:
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def recording_check(path: Path, record: dict | None) -> tuple[int, int, str]:
    """(messages in the MCAP, beliefs among them, a problem or ""): it must open, hold beliefs,
    and its robots' reports must count the record's recovery exactly."""
    from tools.swarm_report import analyse, load

    if not path.is_file():
        return 0, 0, "no MCAP file"
    try:
        rec = load(path)
    except Exception as exc:  # a recording a user cannot open is the failure counted here
        return 0, 0, f"MCAP unreadable: {exc}"
    beliefs = sum(1 for r in rec.rows if r.kind == "belief")
    problem = "" if beliefs else "no belief recorded"
    if record is not None and not problem:
        per_robot = analyse(rec)["recovery"]["per_robot"]
        heard = {f: sum(e[f] for e in per_robot.values()) for f in ("recovery_requests", "recovery_replies")}
        counted = {
            "recovery_requests": record["recovery"]["requests"],
            "recovery_replies": record["recovery"]["replies"],
        }
        reported = {str(r) for r in record.get("robots_reported", [])}
        if set(per_robot) == reported and heard != counted:
            problem = f"recovery in the reports {heard} != the record's {counted}"
    return len(rec.rows), beliefs, problem


@dataclass
class Outcome:
    """One mission's row of soak.csv."""

    index: int
    started: str
    seed: int
    map: str
    robots: int
    topology: str
    faults: str
    fired: str
    rc: int
    recorded: bool
    declared: bool
    success: bool
    error_m: float
    t_sim_s: float
    wall_s: float
    world_restarts: int
    robots_reported: int
    recovery_requests: int
    recovery_replies: int
    messages_dropped: int
    mcap_messages: int
    mcap_beliefs: int
    leaked_pids: int
    listening_ports: int
    temp_files: int
    processes: int
    peak_rss_mb: float
    mem_available_mb: float
    problems: list[str] = field(default_factory=list)


def expected_end(plan: Plan, rc: int, record: dict | None, lines: list[str]) -> str:
    """ "" if the run ended as its faults allow, else what is wrong: a result record, unless the
    router was killed before the end — then a non-zero exit and a line naming the router's death."""
    if plan.kill_router_at and record is None:
        named = any(re.search(r"swarm-up: router \(pid \d+\) died", line) for line in lines)
        return "" if rc != 0 and named else f"router killed: exit code {rc}, its death {'' if named else 'not '}named"
    if record is None:
        return f"no result record (exit code {rc})"
    return ""


def check(plan: Plan, m: Mission, rc: int, record: dict | None, wall_s: float) -> Outcome:
    """Everything the soak checks after one mission (the module's docstring)."""
    pids = [*m.pids.values(), *m.extra_pids]
    leaked = alive_after(pids) + [p for p in processes_with(str(m.mission_file)) if p not in pids]
    ports = listening(m.ports)
    temp = sorted(str(p.relative_to(m.tmp)) for p in m.tmp.rglob("*"))
    n_msgs, n_beliefs, mcap_problem = recording_check(m.out / "mission.mcap", record)
    problems = [p for p in (expected_end(plan, rc, record, m.lines), mcap_problem) if p]
    rec = record or {}
    recovery = rec.get("recovery", {"requests": 0, "replies": 0})
    if record is not None and not plan.link_loss and not plan.partition and recovery["requests"]:
        problems.append(f"{recovery['requests']} recovery requests without link loss")
    problems += [f"process {p} left running" for p in leaked] + [f"port {p} still listening" for p in ports]
    problems += [f"temp file {t} left" for t in temp]
    return Outcome(
        plan.index,
        datetime.datetime.now().isoformat(timespec="seconds"),
        plan.seed,
        plan.map,
        plan.robots,
        plan.topology,
        "; ".join(plan.faults()) or "none",
        "; ".join(m.fired) or "-",
        rc,
        record is not None,
        bool(rec.get("declared", False)),
        bool(rec.get("success", False)),
        float(rec.get("error_m", float("nan"))),
        float(rec.get("t_sim_s", float("nan"))),
        round(wall_s, 1),
        sum(1 for line in m.lines if "restarting the world from" in line),
        len(rec.get("robots_reported", [])),
        int(recovery["requests"]),
        int(recovery["replies"]),
        int(rec.get("messages_dropped", 0)),
        n_msgs,
        n_beliefs,
        len(leaked),
        len(ports),
        len(temp),
        len(pids),
        round(m.peak_rss_mb, 1),
        round(mem_available_mb(), 1),
        problems,
    )


def kill_leftovers(m: Mission, leaked: int) -> None:
    """Never leave a process behind, even after a failed check (the row has counted it)."""
    if not leaked:
        return
    for pid in [*m.pids.values(), *m.extra_pids, *processes_with(str(m.mission_file))]:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


# ------------------------------------------------------------------------------ the soak
CSV_FIELDS = [f for f in Outcome.__dataclass_fields__]


def write_row(path: Path, outcome: Outcome) -> None:
    new = not path.is_file()
    with path.open("a", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_FIELDS)
        if new:
            w.writeheader()
        row = asdict(outcome)
        row["problems"] = " | ".join(outcome.problems)
        w.writerow(row)


def soak(minutes: float, seed: int, out: Path, cache_dir: str | None, max_missions: int | None) -> Path:
    """Missions back to back until ``minutes`` have passed (or ``max_missions`` ran)."""
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "soak.csv"
    if csv_path.exists():
        csv_path.unlink()
    env = dict(os.environ)
    if cache_dir:
        env["GSL_SWARM_CACHE"] = cache_dir
    rng = np.random.default_rng(seed)
    work = Path(tempfile.mkdtemp(prefix="gsl-soak-"))
    t_end = time.monotonic() + 60.0 * minutes
    bar = LineProgress(max_missions or 0, "missions")
    index = 0
    try:
        while time.monotonic() < t_end and (max_missions is None or index < max_missions):
            plan = draw_plan(rng, index)
            mission_dir = work / f"m{index:03d}"
            m = Mission(plan, mission_dir, env)
            rc, record, wall_s = m.finish()
            outcome = check(plan, m, rc, record, wall_s)
            kill_leftovers(m, outcome.leaked_pids)
            write_row(csv_path, outcome)
            shutil.rmtree(mission_dir, ignore_errors=True)
            index += 1
            left = max(0.0, t_end - time.monotonic())
            print(
                f"soak: mission {index} ({'; '.join(plan.faults()) or 'no fault'}): exit {rc}, "
                f"{'declared' if outcome.declared else 'not declared'}, "
                f"{len(outcome.problems)} problem(s); {duration(left)} left",
                file=sys.stderr,
                flush=True,
            )
            if max_missions:
                bar.update()
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return csv_path


# ----------------------------------------------------------------------------- the report
# each kind of fault: (whether a row drew it, what its "fired" column says when the kill landed)
FAULT_KINDS = {
    "loss": (lambda r: r["faults"].startswith("loss"), None),
    "partition": (lambda r: "partition" in r["faults"], None),
    "SIGKILL robot": (lambda r: "SIGKILL robot" in r["faults"], "robot "),
    "SIGKILL world (restarted)": (lambda r: "SIGKILL world" in r["faults"], "world at"),
    "SIGKILL router": (lambda r: "SIGKILL router" in r["faults"], "router at"),
    "no fault": (lambda r: r["faults"] == "none", None),
}


def read_rows(path: Path) -> list[dict]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _yes(v: str) -> bool:
    return v == "True"


def _slope(values: list[float]) -> float:
    """Least-squares drift per mission (0 with fewer than 3 values)."""
    if len(values) < 3:
        return 0.0
    return float(np.polyfit(np.arange(len(values)), np.asarray(values, dtype=float), 1)[0])


def _fault_table(rows: list[dict]) -> list[str]:
    out = [
        "| fault | missions | fired | ended with a record | declared | localized (≤ 0.5 m) | missions with a problem |",
        "|---|---|---|---|---|---|---|",
    ]
    for kind, (has, needle) in FAULT_KINDS.items():
        sel = [r for r in rows if has(r)]
        fired = len(sel) if needle is None else sum(1 for r in sel if needle in r["fired"])
        out.append(
            f"| {kind} | {len(sel)} | {fired} | {sum(_yes(r['recorded']) for r in sel)} | "
            f"{sum(_yes(r['declared']) for r in sel)} | {sum(_yes(r['success']) for r in sel)} | "
            f"{sum(1 for r in sel if r['problems'])} |"
        )
    return out


def _checks(rows: list[dict]) -> list[str]:
    n = len(rows)
    router = [r for r in rows if "SIGKILL router" in r["faults"]]
    others = [r for r in rows if r not in router]
    rss = [float(r["peak_rss_mb"]) / max(int(r["processes"]), 1) for r in rows]
    avail = [float(r["mem_available_mb"]) for r in rows]
    third = max(1, n // 3)
    problems = [r for r in rows if r["problems"]]
    return [
        f"- **Recorded**: {sum(_yes(r['recorded']) for r in others)}/{len(others)} missions without a router "
        f"kill wrote their result record; of the {len(router)} with one, "
        f"{sum(1 for r in router if not _yes(r['recorded']) and r['rc'] != '0')} ended without a record and a "
        "non-zero exit naming the router (the launcher does not restart a router), "
        f"{sum(_yes(r['recorded']) for r in router)} finished before the kill landed or wrote one anyway.",
        f"- **MCAP**: {sum(1 for r in rows if int(r['mcap_beliefs']) > 0)}/{n} recordings opened and held "
        f"beliefs ({sum(int(r['mcap_messages']) for r in rows)} messages in all).",
        f"- **Recovery counted**: in every recorded mission the robots' reports, as the recorder heard them, "
        "sum to the record's requests and replies unless a problem below says otherwise; "
        f"{sum(1 for r in rows if _yes(r['recorded']) and r['faults'] and 'loss' not in r['faults'] and 'partition' not in r['faults'] and r['recovery_requests'] == '0')}"
        f"/{sum(1 for r in rows if _yes(r['recorded']) and 'loss' not in r['faults'] and 'partition' not in r['faults'])} "
        "recorded missions without link loss or partition asked nothing again.",
        f"- **Leaks**: {sum(int(r['leaked_pids']) for r in rows)} processes left running, "
        f"{sum(int(r['listening_ports']) for r in rows)} ports left listening, "
        f"{sum(int(r['temp_files']) for r in rows)} temp files left, over {n} missions.",
        f"- **Memory**: the peak resident memory of a mission's processes (summed, sampled every {SAMPLE_S:g} s), "
        f"per process: {np.median(rss[:third]):.0f} MB (median of the first {third} missions) and "
        f"{np.median(rss[-third:]):.0f} MB (the last {third}); drift "
        f"{_slope(rss):+.2f} MB per mission. The host's available memory after each mission drifted "
        f"{_slope(avail):+.2f} MB per mission (other work on the host moves it too).",
        f"- **Missions with a problem**: {len(problems)}/{n}"
        + ("." if not problems else "; each is listed in the last column below."),
    ]


def summary(rows: list[dict], command: str) -> str:
    """The soak's report (OUT/README.md) from its rows; the test regenerates it."""
    n = len(rows)
    wall = sum(float(r["wall_s"]) for r in rows)
    lines = [
        "# Soak: missions back to back with faults together",
        "",
        f"Command: `.venv/bin/python {command.splitlines()[0]}` ({command.splitlines()[1]}); the report is "
        "regenerated from soak.csv by `tests/tools/test_soak_report.py`. Seeds, maps and faults are drawn from "
        "the soak's own generator (seeds 0–9999: these missions measure endurance, not localization).",
        "",
        f"{n} missions, {duration(wall)} of missions in all, from {rows[0]['started']} to {rows[-1]['started']}. "
        "Every mission runs swarm-up (lockstep, 3 or 4 robots, 150 s simulated budget, `--world-restarts 1`) with "
        "the MCAP recorder on; faults are drawn independently, so several often come together.",
        "",
        *_fault_table(rows),
        "",
        *_checks(rows),
        "",
        "## Every mission",
        "",
        "| # | map | robots | topology | faults drawn | kills fired | exit | declared | error (m) | world restarts "
        "| recovery requests / replies | dropped | peak RSS (MB) | problems |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        err = "–" if r["error_m"] == "nan" else f"{float(r['error_m']):.2f}"
        lines.append(
            f"| {r['index']} | {r['map']} | {r['robots']} | {r['topology']} | {r['faults']} | {r['fired']} | "
            f"{r['rc']} | {'yes' if _yes(r['declared']) else 'no'} | {err} | {r['world_restarts']} | "
            f"{r['recovery_requests']} / {r['recovery_replies']} | {r['messages_dropped']} | {r['peak_rss_mb']} | "
            f"{r['problems'] or '–'} |"
        )
    return "\n".join(lines) + "\n"


def write_report(csv_path: Path, out: Path) -> Path:
    command = (csv_path.parent / "command.txt").read_text(encoding="utf-8")
    out.write_text(summary(read_rows(csv_path), command), encoding="utf-8")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=60.0, help="how long to run missions (default 60)")
    ap.add_argument("--seed", type=int, default=29, help="the faults' generator (default 29)")
    ap.add_argument("--max-missions", type=int, default=None, help="stop after this many missions")
    ap.add_argument("--cache-dir", default=None, help="wind/plume cache (default: $GSL_SWARM_CACHE)")
    ap.add_argument("--out", type=Path, default=Path("docs/soak"))
    ap.add_argument("--report", type=Path, default=None, help="only write OUT/README.md from OUT/soak.csv")
    args = ap.parse_args(argv)
    if args.report is None:
        command = " ".join(["benchmarks/soak.py", *(argv if argv is not None else sys.argv[1:])])
        csv_path = soak(args.minutes, args.seed, args.out, args.cache_dir, args.max_missions)
        (args.out / "command.txt").write_text(
            f"{command}\n{datetime.date.today().isoformat()}, {os.cpu_count()} cores\n", encoding="utf-8"
        )
        out = args.out
    else:
        out, csv_path = args.report, args.report / "soak.csv"
    print(f"soak: report {write_report(csv_path, out / 'README.md')}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
