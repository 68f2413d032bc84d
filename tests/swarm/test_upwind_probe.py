"""The upwind probe (``robot.probe_upwind_m``, swarm/methods/rank.py, docs/mismatch.md §10): off by
default; on, a team whose belief converges on a cell sends its robot nearest to the point upwind
of that cell there for one more iteration, and declares only on a cell within the stop radius of
one it probed from."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm import fusion
from swarm.methods.rank import mass_within
from swarm.params import RobotParams
from tools.mission import MissionConfig, apply_overrides


@pytest.mark.parametrize("bad", [-0.5, math.nan, math.inf])
def test_the_probe_is_off_by_default_and_a_bad_distance_is_refused(bad):
    assert RobotParams().probe_upwind_m == 0.0
    with pytest.raises(ValueError, match="probe_upwind_m"):
        RobotParams(probe_upwind_m=bad)


def _expected_probe(method, cell_xy: np.ndarray, distance_m: float) -> np.ndarray:
    """The candidate centre nearest to ``distance_m`` upwind of ``cell_xy`` along the nominal
    model's wind, computed here from the table, not by the method."""
    table = method.robot.table
    u = table.model_wind_mps[0, table.rows_at(cell_xy[None])[0]].astype(float)
    target = cell_xy - distance_m * u / np.hypot(*u)
    centers = method.grid.centers_m()
    return centers[np.argmin(np.hypot(*(centers - target).T))]


def _converged_on(method, h, cell: np.ndarray) -> bool:
    p = method.params
    on = np.array_equal(method.grid.centers_m()[fusion.map_index(h.fused_log_belief)], cell)
    return (
        on
        and h.iteration >= p.min_iterations
        and mass_within(h.fused_log_belief, method.grid, p.stop_radius_m) >= p.stop_mass
    )


def test_a_converged_team_probes_upwind_before_it_declares(wind_cache_dir):
    """Dev seed 5 on the wind tunnel: every robot probes from the same cells; at each probe, the
    team's nearest robot to the upwind point drives there; the declared cell lies within the stop
    radius of a probed one; and without the probe the team declares at its first convergence."""
    from tools.batch import run_mission

    base = MissionConfig(map="wind_tunnel", seed=5)
    record, mission = run_mission(apply_overrides(base, {"robot.probe_upwind_m": 1.0}), wind_cache_dir)
    plain, _ = run_mission(base, wind_cache_dir)
    methods = [r.method for r in sorted(mission.robots, key=lambda r: r.id)]
    probed = [np.array(m._probed) for m in methods]
    assert len(probed[0]) >= 1
    assert all(np.array_equal(p, probed[0]) for p in probed)
    declared = np.array([record["declared_xy_m"]])
    radius = methods[0].params.stop_radius_m
    assert np.min(np.hypot(*(probed[0] - declared).T)) <= radius + 1e-9
    for cell in probed[0]:
        expected = _expected_probe(methods[0], cell, 1.0)
        # the iteration that converged on this cell first: every robot's record of it has a goal
        at = [next(h for h in m.history if _converged_on(m, h, cell)) for m in methods]
        assert all(h.goal_xy is not None for h in at)
        assert sum(np.allclose(h.goal_xy, expected) for h in at) >= 1
    assert record["iterations"] > len(probed[0])
    assert plain["iterations"] < record["iterations"]
