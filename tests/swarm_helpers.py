"""Helpers of the Zenoh integration tests: swarm-up in the background with its log, process
checks with deadlines."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

VOLATILE = (
    "wall_s",
    "loop_wall_s",
    "launcher_wall_s",
    "runtime",
    "robots_reported",
    "belief_latency_ms",
    "messages_late",
)


class SwarmUp:
    """swarm-up in the background, its stderr collected line by line."""

    def __init__(self, *args: str, cache_dir: Path, out: Path):
        self.out = out
        env = dict(os.environ, GSL_SWARM_CACHE=str(cache_dir), PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tools.launcher", "--json", "--no-figure", "--out", str(out), *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        self.lines: list[str] = []
        self.stdout: list[str] = []
        self._cv = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self._out_reader = threading.Thread(target=lambda: self.stdout.extend(self.proc.stdout), daemon=True)
        self._out_reader.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            with self._cv:
                self.lines.append(line.rstrip("\n"))
                self._cv.notify_all()

    def wait_for_line(self, pattern: str, timeout_s: float, start: int = 0) -> re.Match:
        """The first line (from line ``start`` on) that matches ``pattern``, waiting up to ``timeout_s``."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while True:
                for line in self.lines[start:]:
                    if m := rx.search(line):
                        return m
                left = deadline - time.monotonic()
                if left <= 0 or (self.proc.poll() is not None and not self._reader.is_alive()):
                    raise AssertionError(
                        f"no line matching {pattern!r} within {timeout_s} s:\n" + "\n".join(self.lines[-40:])
                    )
                self._cv.wait(timeout=min(left, 1.0))

    def child_pids(self) -> dict[str, int]:
        m = self.wait_for_line(r"swarm-up: started (.*)", 180)
        return {name: int(pid) for name, pid in re.findall(r"(\w+(?: \d+(?:-\d+)?)?) \(pid (\d+)\)", m.group(1))}

    def finish(self, timeout_s: float) -> tuple[int, dict | None]:
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            raise
        self._reader.join(timeout=5)
        self._out_reader.join(timeout=5)
        stdout = "".join(self.stdout).strip()
        record = json.loads(stdout) if stdout else None  # with --json, stdout is the record alone
        return self.proc.returncode, record

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    # a zombie still answers kill(0) until its parent reaps it
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] == "Z"
    except FileNotFoundError:
        return True


def wait_gone(pids, timeout_s: float = 20.0) -> list[int]:
    deadline = time.monotonic() + timeout_s
    left = list(pids)
    while left and time.monotonic() < deadline:
        left = [p for p in left if not _gone(p)]
        if left:
            time.sleep(0.05)  # polling process state, with a deadline
    for p in left:  # never leave anything behind, even when the test fails
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return left


def run_swarm_up(args, cache_dir: Path, cwd: Path, timeout_s: float = 240.0) -> tuple[int, str, str, list[int]]:
    """swarm-up ``args`` to its end (killed after ``timeout_s``): (return code, stdout, stderr, the
    PIDs of its children still alive after it, each killed). The children are read off its
    ``swarm-up: started …`` line."""
    env = dict(os.environ, GSL_SWARM_CACHE=str(cache_dir), PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.launcher", "--no-figure", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=cwd,
    )
    try:
        stdout, stderr = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        stdout, stderr = proc.communicate()
    m = re.search(r"swarm-up: started (.*)", stderr)
    left = wait_gone([int(p) for p in re.findall(r"\(pid (\d+)\)", m.group(1))] if m else [])
    return proc.returncode, stdout, stderr, left
