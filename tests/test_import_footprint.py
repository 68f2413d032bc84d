"""The robot role stays light (issue 29, docs/benchmarks-footprint.md): what ``swarm-robot``
imports before it reads its flags, and what a robot built from the mission's knowledge holds,
leave out the heavy modules it does not need (scipy.optimize, scipy.ndimage, scipy.sparse and the
rest of scipy's packages, matplotlib, torch, the MCAP / Foxglove recorder), and its prediction
table is a read-only map of the cache file. No timings here: those are the benchmark's."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HEAVY = (
    "scipy.optimize",
    "scipy.ndimage",
    "scipy.sparse",
    "scipy.sparse.linalg",
    "scipy.special",
    "scipy.linalg",
    "scipy.spatial",
    "scipy.stats",
    "matplotlib",
    "torch",
    "mcap",
    "foxglove",
    "foxglove_websocket",
    "PIL",
)
NUMBA_START_UP = {"scipy.linalg"}  # what numba imports at the first call of a compiled function


def _modules_after(code: str) -> set[str]:
    proc = subprocess.run(
        [sys.executable, "-c", code + "\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return set(json.loads(proc.stdout.strip().splitlines()[-1]))


def test_the_robot_role_imports_none_of_the_heavy_modules():
    modules = _modules_after("import tools.swarm_cli, swarm.node.adapter")
    assert "tools.swarm_cli" in modules and "swarm.node.adapter" in modules
    assert sorted(m for m in HEAVY if m in modules) == []


def test_a_built_robot_that_allocates_and_plans_still_has_none(wind_cache_dir):
    """Build the knowledge (its table solved into the session's cache first, in this process),
    then in a fresh process load it as a robot does, build robot 0, allocate regions and plan a
    path: scipy's linear_sum_assignment and labelling run, their packages stay out; the table is
    read-only and maps the cache file."""
    from tools.mission import MissionConfig, mission_knowledge

    mission_knowledge(MissionConfig(map="office"), wind_cache_dir)  # solve here (imports scipy)
    code = f"""
import numpy as np
from swarm.allocation import AllocationParams, allocate
from swarm.planner import plan_path
from tools.mission import MissionConfig, build_robot, mission_knowledge
config = MissionConfig(map="office")
knowledge = mission_knowledge(config, {str(wind_cache_dir)!r})
robot = build_robot(config, 0, knowledge)
grid = knowledge.grid
belief = np.full(grid.n_candidates, 1.0 / grid.n_candidates)
centres = grid.centers_m()
allocation = allocate(belief, grid, centres[[0, len(centres) // 2, -1]], AllocationParams())
assert len(allocation.labels) == grid.n_candidates
assert plan_path(robot.inflated, centres[0], centres[-1]) is not None
values = knowledge.table.values
assert not values.flags.writeable
base = values
while base is not None and not isinstance(base, np.memmap):
    base = base.base
assert base is not None and str(base.filename).endswith(".npz")
"""
    modules = _modules_after(code)
    assert "scipy.optimize._lsap" in modules and "scipy.ndimage._ni_label" in modules
    # the planner's search is compiled (numba), and numba's start-up imports scipy.linalg, as the
    # estimator's first reading always did: not a module this robot would otherwise go without
    assert "numba" in modules
    assert sorted(m for m in HEAVY if m in modules and m not in NUMBA_START_UP) == []


def test_numba_start_up_is_what_brings_scipy_linalg():
    """Why the test above lets scipy.linalg in: the first call of any compiled function imports it."""
    before = _modules_after("import numba")
    after = _modules_after("import numba\n@numba.njit\ndef f(x):\n    return x + 1\nf(1)")
    assert after >= NUMBA_START_UP and not NUMBA_START_UP & before
