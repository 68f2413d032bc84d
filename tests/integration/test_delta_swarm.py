"""Delta beliefs (docs/protocol.md §4.1) in both runtimes: swarm-up's processes over Zenoh on
loopback (multicast scouting off, explicit endpoints: tests/swarm_helpers.py) give the batch
runtime's own record and trajectories for the same seed with ``robot.belief_delta`` on, loss-free
and at 30 % link loss, where receivers miss references and recovery serves whole beliefs.

Every process is started by ``swarm-up`` and ended by its PID; waits have deadlines."""

from __future__ import annotations

import numpy as np
import pytest
from swarm_helpers import VOLATILE, wait_gone

from tools.batch import run_mission
from tools.mission import MissionConfig, apply_overrides

pytestmark = pytest.mark.zenoh

DELTA = ("--set", "robot.belief_delta=true")


def _strip(record: dict) -> dict:
    return {k: v for k, v in record.items() if k not in VOLATILE}


@pytest.mark.parametrize("loss", [0.0, 0.3])
def test_a_delta_swarm_equals_its_batch_run(swarm, warm_cache, loss):
    args = ["--map", "wind_tunnel", "--seed", "100", "--max-time-s", "300", *DELTA]
    if loss:
        args += ["--link-loss", str(loss)]
    run = swarm(*args)
    pids = run.child_pids()
    rc, record = run.finish(timeout_s=240)
    assert rc == 0, "\n".join(run.lines[-40:])
    assert wait_gone(pids.values()) == []
    config = apply_overrides(
        MissionConfig(map="wind_tunnel", seed=100, max_time_s=300.0, link_loss=loss), {"robot.belief_delta": True}
    )
    batch_record, mission = run_mission(config, cache_dir=warm_cache)
    methods = [r.method for r in mission.robots]
    assert sum(len(m.delta_log) for m in methods) > 0  # deltas were sent
    if loss:
        assert sum(m.delta_misses for m in methods) > 0  # and some had to be recovered whole
    assert record["runtime"] == "swarm" and record["config"]["robot"]["belief_delta"] is True
    assert _strip(record) == _strip(batch_record)
    poses = np.load(run.out / "trajectory.npz")["poses"]
    expected = np.stack([np.array(t) for t in mission.trajectories], axis=1)
    assert np.array_equal(poses, expected)
    assert record["messages_malformed"] == 0
