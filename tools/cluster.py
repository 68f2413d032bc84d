"""gsl-bench --cluster: the sweep's runs as tasks on a Dask distributed cluster (docs/cluster.md).

The tasks are gsl-bench's own functions (``run_one``, ``warm_cache``), handed in by gsl-bench as a
:class:`SweepTasks` (this module does not import tools.bench: bench imports it, lazily), and every
finished row goes through gsl-bench's writer and progress line as it completes, so the CSV is
resumable exactly as with the local pool.

A worker that dies (killed, out of memory, its host lost) loses no row: the scheduler reruns the
tasks it held on another worker. Only a task whose workers died ``distributed.scheduler.allowed-
failures`` + 1 times (default 3 + 1) comes back as ``KilledWorker`` and is recorded as a failed row.
``retries`` does not govern that; it reruns a task that raised, and ``run_one`` does not raise (a
run's own failure is its failed row), so it only covers a task that could not start on a worker.
"""

from __future__ import annotations

import logging
import os
import sys
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from swarm.errors import GslError

CONNECT_TIMEOUT_S = 10.0  # an unreachable scheduler is an error after this long
CLOSE_TIMEOUT_S = 5.0
IN_FLIGHT_PER_THREAD = 2  # tasks submitted per worker thread, as the local pool keeps 2 per process
RETRIES = 2  # reruns of a task that raised (see the module's docstring)


class ClusterError(GslError, ConnectionError):
    """The Dask scheduler at ``--cluster ADDRESS`` is unreachable, lost, or its workers cannot run
    gsl-swarm; names the address."""

    def __init__(self, address: str, problem: str):
        self.address = address
        self.problem = problem
        super().__init__(f"--cluster {address}: {problem}")


@dataclass(frozen=True)
class SweepTasks:
    """gsl-bench's functions the cluster runs or calls (tools.bench: run_one, warm_cache,
    failed_row, limit_threads, _report_failure). The first four must be importable on the workers:
    Dask sends them by reference, so the workers need the same gsl-swarm installed."""

    run: Callable[[Any, str | None], dict]
    warm: Callable[[Any, str | None], str]
    failed: Callable[[Any, str], dict]
    limit_threads: Callable[[], None]
    report: Callable[[dict, Any, Any], None]


def in_task(fn: Callable[[Any, str | None], Any], limit_threads: Callable[[], None], spec: Any, cache_dir: str | None):
    """The task a worker runs: one thread for the run (numba's thread count is per calling
    thread, so it is set here, in the worker's task thread), then ``fn(spec, cache_dir)``."""
    limit_threads()
    return fn(spec, cache_dir)


def probe(limit_threads: Callable[[], None]) -> tuple[str, str]:
    """Run on every worker before the sweep: importing ``limit_threads`` (sent by reference) proves
    the worker can import gsl-swarm; returns its Python and gsl-swarm versions."""
    limit_threads()
    return _versions()


def _versions() -> tuple[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    try:
        gsl = version("gsl-swarm")
    except PackageNotFoundError:
        gsl = "not installed (source tree)"
    return f"{sys.version_info.major}.{sys.version_info.minor}", gsl


def connect(address: str, timeout: float | None = None):
    """A ``distributed.Client`` on ``address``; ClusterError when it cannot connect within
    ``timeout`` (default :data:`CONNECT_TIMEOUT_S`) seconds."""
    timeout = CONNECT_TIMEOUT_S if timeout is None else timeout
    try:
        from distributed import Client
    except ImportError:
        raise ClusterError(address, "needs the distributed package: pip install 'distributed>=2024.1'") from None
    try:
        return Client(address, timeout=timeout, set_as_default=False)
    except (OSError, ValueError, TypeError) as exc:  # refused or timed out; a malformed address
        raise ClusterError(address, f"cannot connect to a Dask scheduler: {exc}") from None


def check_workers(client, address: str, tasks: SweepTasks) -> None:
    """Refuse a cluster whose workers cannot import gsl-swarm; warn about other versions. Workers
    that join later are not checked (a run they cannot start is retried RETRIES times, then failed)."""
    answers = client.run(probe, tasks.limit_threads, on_error="return")
    broken = {w: a for w, a in answers.items() if isinstance(a, BaseException)}
    if broken:
        worker, exc = next(iter(broken.items()))
        raise ClusterError(
            address,
            f"{len(broken)} of {len(answers)} workers cannot run gsl-swarm ({worker}: {type(exc).__name__}: "
            f"{exc}); install the same gsl-swarm on every worker (docs/cluster.md)",
        )
    here = _versions()
    for worker, theirs in sorted(answers.items()):
        if tuple(theirs) != here:
            print(
                f"gsl-bench: warning: worker {worker} has Python {theirs[0]}, gsl-swarm {theirs[1]}; "
                f"this host has Python {here[0]}, gsl-swarm {here[1]}",
                file=sys.stderr,
            )
    threads = sum(client.nthreads().values())
    note = "" if answers else "; the runs wait for workers to join"
    print(f"gsl-bench: {address}: {len(answers)} workers, {threads} threads{note}", file=sys.stderr)


def run_cluster(specs: list, address: str, cache_dir: str | None, writer, progress, tasks: SweepTasks) -> None:
    """Run ``specs`` on the Dask scheduler at ``address``, each finished row written through
    ``writer`` and ``progress`` as it completes. ``cache_dir`` goes to the tasks as an absolute
    path (a relative one is taken from here, not from each worker's working directory).

    Ctrl-C or SIGTERM (KeyboardInterrupt) cancels the futures and closes the client; the rows
    written so far stay. Raises ClusterError for an unreachable or lost scheduler."""
    cache = os.path.abspath(cache_dir) if cache_dir else None
    client = connect(address)
    try:
        check_workers(client, address, tasks)
        _warm(client, specs, cache, tasks)
        _drive(client, address, specs, cache, writer, progress, tasks)
    finally:
        _close(client)


def _close(client) -> None:
    # a client closed while it reconnects to a lost scheduler logs the cancelled reconnection's
    # traceback; the sweep has said what happened
    log = logging.getLogger("distributed.client")
    level = log.level
    log.setLevel(logging.CRITICAL)
    try:
        client.close(timeout=CLOSE_TIMEOUT_S)
    except Exception:  # noqa: BLE001 - a scheduler already gone: nothing is left to release
        pass
    finally:
        log.setLevel(level)


def _submit(client, kind: str, fn, spec, cache_dir: str | None, tasks: SweepTasks):
    return client.submit(
        in_task,
        fn,
        tasks.limit_threads,
        spec,
        cache_dir,
        key=f"gsl-bench-{kind}-{uuid.uuid4().hex}",
        pure=False,
        retries=RETRIES,
    )


def _warm(client, specs: list, cache_dir: str | None, tasks: SweepTasks) -> None:
    """Each map's wind and plume tables, once, before its runs (as the local pool does). With a
    cache on a shared file system every worker then loads them; otherwise each worker builds its
    own on its first run of the map."""
    from distributed import as_completed

    warm: dict[tuple[str, str], Any] = {}
    for spec in specs:
        warm.setdefault((spec.map, spec.plume), spec)  # each plume model has its own table
    futures = {_submit(client, "warm", tasks.warm, spec, cache_dir, tasks): spec for spec in warm.values()}
    try:
        for _ in as_completed(list(futures), loop=client.loop):
            pass
    except BaseException:
        client.cancel(list(futures))
        raise
    for future, spec in futures.items():
        if future.status == "error":
            # the runs of this map will fail on their own and be recorded; say why once here
            exc = future.exception()
            print(f"gsl-bench: preparing map {spec.map} failed: {type(exc).__name__}: {exc}", file=sys.stderr)


def _drive(client, address: str, specs: list, cache_dir: str | None, writer, progress, tasks: SweepTasks) -> None:
    from distributed import as_completed

    pending: dict[Any, Any] = {}
    queue: Iterator = iter(specs)
    done = as_completed(loop=client.loop)

    def top_up() -> None:
        # a bounded queue keeps submission order ≈ execution order and a trial's runs together;
        # the bound follows the cluster's threads as workers join and leave
        limit = IN_FLIGHT_PER_THREAD * max(1, sum(client.nthreads().values()))
        while len(pending) < limit:
            spec = next(queue, None)
            if spec is None:
                return
            future = _submit(client, "run", tasks.run, spec, cache_dir, tasks)
            pending[future] = spec
            done.add(future)

    try:
        top_up()
        for future in done:
            spec = pending.pop(future)
            row = _row(future, spec, address, tasks)
            writer.write(row)
            tasks.report(row, spec, progress)
            progress.update(row)
            top_up()
    except BaseException:
        # Ctrl-C, SIGTERM or a lost scheduler: drop the queued runs; a run already executing on a
        # worker finishes there (a thread cannot be stopped) and its result is discarded
        client.cancel(list(pending))
        raise


def _row(future, spec, address: str, tasks: SweepTasks) -> dict:
    """The future's row; a failed row once Dask has given up on the task (KilledWorker: its
    workers died ``allowed-failures`` + 1 times, or it raised ``RETRIES`` + 1 times)."""
    if future.status == "finished":
        return future.result()
    if future.status == "error":
        exc = future.exception()
        return tasks.failed(spec, f"worker died: {type(exc).__name__}: {exc}")
    # cancelled, not by us: the client lost the scheduler (and with it every task)
    raise ClusterError(
        address, f"lost the scheduler (task {future.status}); the finished rows are kept, a rerun resumes"
    )
