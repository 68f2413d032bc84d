"""gsl-bench --cluster on a real Dask cluster on loopback (a scheduler and two one-thread workers as
subprocesses): the rows equal the local pool's, a worker killed mid-sweep loses no row, SIGTERM
releases the cluster's tasks, and a bad address exits 2 naming it (docs/cluster.md)."""

from __future__ import annotations

import csv
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from distributed import Client

from tools import bench, cluster

pytestmark = pytest.mark.slow

DASK = Path(sys.executable).with_name("dask")
# four short missions on the smallest map: two trials, both sensor settings
SWEEP = [
    "--maps",
    "lab",
    "--seeds",
    "0-1",
    "--methods",
    "belief-sharing",
    "--sensors",
    "uncalibrated,calibrated",
    "--set",
    "max_time_s=30",
]
TIMING = ("wall_s",)  # the only wall-clock column of a row (bench.row_from_record); t_sim_s is simulated


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _comparable(rows: list[dict]) -> list[dict]:
    keyed = sorted(rows, key=lambda r: tuple(r[name] for name in bench.IDENTITY))
    return [{k: v for k, v in row.items() if k not in TIMING} for row in keyed]


class LoopbackCluster:
    """``dask scheduler`` and ``dask worker --nthreads 1 --no-nanny`` processes on 127.0.0.1
    (no nanny: a worker's PID is the process that runs the tasks, so killing it kills the tasks)."""

    def __init__(self, tmp: Path):
        self.tmp = tmp
        self.address = f"tcp://127.0.0.1:{_free_port()}"
        self.procs: list[subprocess.Popen] = []
        self.logs: list = []
        self.client: Client | None = None
        self.pids: dict[str, int] = {}  # {worker address: PID} of the live workers

    def start(self, workers: int) -> LoopbackCluster:
        self.tmp.mkdir(parents=True, exist_ok=True)
        self._spawn("scheduler", "--host", "127.0.0.1", "--port", self.address.rsplit(":", 1)[1])
        self.client = Client(self.address, timeout=60, set_as_default=False)  # retries until the scheduler is up
        for _ in range(workers):
            self.add_worker()
        return self

    def add_worker(self) -> None:
        """One more worker, waited for (a deadline, no sleep)."""
        n = sum(1 for p in self.procs if p.args[1] == "worker")
        self._spawn(
            "worker",
            self.address,
            "--nthreads",
            "1",
            "--no-nanny",
            "--host",
            "127.0.0.1",
            "--local-directory",
            str(self.tmp / f"worker{n}"),
            log=f"worker{n}",
        )
        self.client.wait_for_workers(len(self.pids) + 1, timeout=60)
        self.pids = self.client.run(os.getpid)
        assert set(self.pids.values()) <= {p.pid for p in self.procs}  # each one a process started here

    def _spawn(self, command: str, *args: str, log: str | None = None) -> None:
        # the nanny would set these for its worker (distributed.nanny.pre-spawn-environ); no nanny here
        env = {**os.environ, **{name: "1" for name in bench.THREAD_ENV}}
        self.logs.append((self.tmp / f"{log or command}.log").open("w"))
        self.procs.append(
            subprocess.Popen(
                [str(DASK), command, *args, "--no-dashboard"], stdout=self.logs[-1], stderr=subprocess.STDOUT, env=env
            )
        )

    def close(self) -> None:
        if self.client is not None:
            self.client.close(timeout=10)
        # the workers first: a worker told to stop while its scheduler stops can hang in its close
        for group in (self.procs[1:], self.procs[:1]):
            for proc in group:
                if proc.poll() is None:
                    proc.terminate()
            for proc in group:
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(timeout=10)
        for log in self.logs:
            log.close()


@pytest.fixture(scope="module")
def cluster_2(tmp_path_factory):
    """A scheduler and two workers, for the whole module (a test that kills a worker adds one first)."""
    c = LoopbackCluster(tmp_path_factory.mktemp("cluster"))
    try:
        yield c.start(2)
    finally:
        c.close()


@pytest.fixture(scope="module")
def local_rows(tmp_path_factory, wind_cache_dir):
    """The sweep's rows from the local pool (--jobs 2), the reference the cluster must match."""
    out = tmp_path_factory.mktemp("local") / "local.csv"
    assert bench.main([*SWEEP, "--jobs", "2", "--cache-dir", str(wind_cache_dir), "--out", str(out)]) == 0
    rows = _rows(out)
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
    return rows


def test_cluster_rows_equal_the_local_pools(tmp_path, local_rows, wind_cache_dir, cluster_2):
    c = cluster_2
    out = tmp_path / "cluster.csv"
    argv = [*SWEEP, "--cluster", c.address, "--cache-dir", str(wind_cache_dir), "--out", str(out)]
    assert bench.main(argv) == 0
    assert _comparable(_rows(out)) == _comparable(local_rows)
    # resumable as a local sweep: the rerun finds every row done and submits nothing
    assert bench.main(argv) == 0
    assert len(_rows(out)) == 4


def test_a_worker_killed_mid_sweep_loses_no_row(tmp_path, local_rows, wind_cache_dir, cluster_2):
    c = cluster_2
    c.add_worker()  # the one to lose (or one of the others: whichever is running a mission)
    out = tmp_path / "cluster.csv"
    killed: dict = {}
    errors: list[BaseException] = []

    def kill_a_busy_worker() -> None:
        try:
            deadline = time.monotonic() + 60
            while not _rows(out) and time.monotonic() < deadline:
                time.sleep(0.02)  # polling the CSV, with a deadline
            while "worker" not in killed and time.monotonic() < deadline:
                processing = c.client.processing()  # {worker: keys of the tasks it holds}
                busy = [w for w, keys in processing.items() if any("gsl-bench-run" in k for k in keys)]
                if busy:
                    killed.update(worker=busy[0], keys=processing[busy[0]], rows_before=len(_rows(out)))
                    os.kill(c.pids[busy[0]], signal.SIGKILL)
                time.sleep(0.02)
        except BaseException as exc:  # noqa: BLE001 - reported by the test's thread
            errors.append(exc)

    killer = threading.Thread(target=kill_a_busy_worker, daemon=True)
    killer.start()
    rc = bench.main([*SWEEP, "--cluster", c.address, "--cache-dir", str(wind_cache_dir), "--out", str(out)])
    killer.join(timeout=10)
    assert not errors, errors
    assert "worker" in killed, "no worker was running a mission to kill"
    assert killed["rows_before"] < 4  # killed mid-sweep, with runs left
    assert rc == 0
    rows = _rows(out)
    assert [r["status"] for r in rows] == ["ok"] * 4
    assert _comparable(rows) == _comparable(local_rows)

    # the scheduler's story of the runs the dead worker held: one of them (the one executing) went
    # processing → released when the worker died, processing again elsewhere, and finished
    def story(key: str, dask_scheduler=None) -> list:  # nested: sent by value to the scheduler
        return [tuple(t) for t in dask_scheduler.story(key)]  # (key, start, finish, recommendations, ...)

    finishes = [[t[2] for t in c.client.run_on_scheduler(story, key=key)] for key in killed["keys"]]
    assert any(f.count("processing") >= 2 and "memory" in f for f in finishes), finishes
    survivors = [w for w in c.pids if w != killed["worker"]]
    assert sorted(c.client.nthreads()) == sorted(survivors)
    c.pids = {w: c.pids[w] for w in survivors}


def test_sigterm_keeps_rows_and_releases_the_clusters_tasks(tmp_path, local_rows, wind_cache_dir, cluster_2):
    # local_rows: the map's tables are in the cache, so the first row comes within the deadline
    c = cluster_2
    out = tmp_path / "cluster.csv"
    argv = [*SWEEP, "--seeds", "0-9", "--cluster", c.address, "--cache-dir", str(wind_cache_dir), "--out", str(out)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.bench", *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        deadline = time.monotonic() + 60
        while not _rows(out) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)  # polling the CSV, with a deadline
        assert _rows(out), "no row was written"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 128 + signal.SIGTERM, err[-2000:]
    assert "interrupted" in err
    rows = _rows(out)
    assert 1 <= len(rows) < 20 and all(r["status"] == "ok" for r in rows)

    def tasks_left(dask_scheduler) -> int:
        return len(dask_scheduler.tasks)

    deadline = time.monotonic() + 30
    while c.client.run_on_scheduler(tasks_left) and time.monotonic() < deadline:
        time.sleep(0.05)  # the scheduler forgets the tasks once the sweep's client is gone
    assert c.client.run_on_scheduler(tasks_left) == 0


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:{port}", "nonsense"])
def test_a_bad_address_exits_2_naming_it_quickly(address, tmp_path, monkeypatch, capsys):
    assert cluster.CONNECT_TIMEOUT_S <= 10
    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT_S", 2.0)
    address = address.format(port=_free_port())  # nothing listens there
    t0 = time.monotonic()
    rc = bench.main([*SWEEP, "--cluster", address, "--out", str(tmp_path / "r.csv")])
    elapsed = time.monotonic() - t0
    err = capsys.readouterr().err
    assert rc == 2
    assert f"--cluster {address}:" in err and "Traceback" not in err
    assert elapsed < 2.0 + 5


class _FakeClient:
    """What check_workers asks of a client: client.run's answers per worker, and their threads."""

    def __init__(self, answers: dict):
        self.answers = answers

    def run(self, fn, *args, on_error: str = "raise") -> dict:
        assert on_error == "return"
        return self.answers

    def nthreads(self) -> dict:
        return {w: 1 for w in self.answers if not isinstance(self.answers[w], BaseException)}


TASKS = cluster.SweepTasks(
    bench.run_one, bench.warm_cache, bench.failed_row, bench.limit_threads, bench._report_failure
)


def test_a_worker_without_gsl_swarm_is_refused_and_other_versions_warned(capsys):
    # not bench.limit_threads: in the test process it would pin numba and the environment to one
    # thread for every later test (a worker's task is where it belongs)
    here = cluster.probe(lambda: None)
    broken = {"tcp://a:1": here, "tcp://b:2": ModuleNotFoundError("No module named 'tools'")}
    with pytest.raises(cluster.ClusterError, match=r"--cluster tcp://s:8786: 1 of 2 workers cannot run gsl-swarm"):
        cluster.check_workers(_FakeClient(broken), "tcp://s:8786", TASKS)
    cluster.check_workers(_FakeClient({"tcp://a:1": here, "tcp://b:2": ("3.9", here[1])}), "tcp://s:8786", TASKS)
    err = capsys.readouterr().err
    assert "warning: worker tcp://b:2 has Python 3.9" in err and "tcp://a:1" not in err
    assert "tcp://s:8786: 2 workers, 2 threads" in err
