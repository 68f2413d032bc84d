"""Compile the numerical kernels once, at install (``make``'s install step runs this).

The estimator's, the gas model's and the planner's kernels are numba functions cached beside
their sources (``cache=True``). A process that finds no cache compiles them itself, about 25 s
on a 2-core machine, and every process of a first swarm does so at once (``make demo``: the
world and three robots). One short batch mission of each method on the default map, in one
process, writes the cache that every later process loads; it also solves and caches the default
map's wind. Nothing it flies is kept.
"""

from __future__ import annotations

import sys
import time

from swarm.methods import method_names
from tools.batch import run_mission
from tools.cli import show_progress_logs
from tools.mission import MissionConfig

WARM_UP_MISSION_S = 20.0  # simulated seconds: every kernel of a method runs within its first iterations


def main(argv: list[str] | None = None) -> int:
    del argv
    show_progress_logs(verbose=False, quiet=False)  # the first wind solve says so
    t0 = time.perf_counter()
    for method in method_names():
        run_mission(MissionConfig(method=method, max_time_s=WARM_UP_MISSION_S))
    took = time.perf_counter() - t0
    print(f"warm-kernels: the numerical kernels compiled and cached in {took:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
