"""Kinematics: speed limit, and no robot ever inside an obstacle or overlapping another."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from world.kinematics import BodyParams, clearance_m, move_robots
from world.maps import resolve_map

SPEC = resolve_map("wind_tunnel")
PARAMS = BodyParams()


def test_straight_line_at_the_speed_limit():
    poses = np.array([[1.0, 1.0, 0.0]])
    res = move_robots(SPEC, poses, np.array([[5.0, 0.0]]), 1.0)
    assert res.poses[0, 0] == pytest.approx(1.27)
    assert res.distance_m[0] == pytest.approx(0.27)
    assert not res.collided[0]
    back = move_robots(SPEC, poses, np.array([[-5.0, 0.0]]), 1.0)
    assert back.poses[0, 0] == pytest.approx(0.73)


def test_arc_is_exact_unicycle_motion():
    # a quarter circle of radius v/w ends at (x + R, y + R) when starting east
    v, w = 0.2, 0.5
    t = (math.pi / 2) / w
    res = move_robots(SPEC, np.array([[1.0, 1.0, 0.0]]), np.array([[v, w]]), t)
    R = v / w
    assert res.poses[0, :2] == pytest.approx([1.0 + R, 1.0 + R], abs=1e-9)
    assert res.poses[0, 2] == pytest.approx(math.pi / 2)


def test_robot_stops_at_an_obstacle():
    # driving east into the north wall's west face at x = 3.75 (it spans y 1.5-4)
    poses = np.array([[3.5, 3.0, 0.0]])
    for _ in range(20):
        res = move_robots(SPEC, poses, np.array([[0.27, 0.0]]), 0.1)
        poses = res.poses
    assert res.collided[0]
    assert clearance_m(SPEC, *poses[0, :2]) >= PARAMS.radius_m
    assert poses[0, 0] < 3.75 - PARAMS.radius_m + 1e-9


def test_robots_do_not_overlap_head_on():
    poses = np.array([[2.0, 1.0, 0.0], [2.3, 1.0, math.pi]])
    for _ in range(30):
        poses = move_robots(SPEC, poses, np.array([[0.27, 0.0], [0.27, 0.0]]), 0.1).poses
    gap = math.hypot(*(poses[0, :2] - poses[1, :2]))
    assert gap >= 2 * PARAMS.radius_m


def test_mismatched_commands_are_an_error():
    with pytest.raises(ValueError, match="2 commands for 1 robots"):
        move_robots(SPEC, np.zeros((1, 3)) + 1, np.zeros((2, 2)), 0.1)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), dt=st.sampled_from([0.05, 0.1, 0.5, 1.0]))
def test_random_driving_never_violates_limits(seed, dt):
    rng = np.random.default_rng(seed)
    poses = np.array([[1.0, 1.0, 0.0], [1.0, 2.0, 0.0], [1.0, 3.0, 0.0]])
    for _ in range(25):
        cmd = np.column_stack([rng.uniform(-0.6, 0.6, 3), rng.uniform(-6, 6, 3)])
        before = poses.copy()
        res = move_robots(SPEC, poses, cmd, dt)
        poses = res.poses
        step = np.hypot(*(poses[:, :2] - before[:, :2]).T)
        assert (step <= PARAMS.max_speed_mps * dt + 1e-9).all()
        assert (res.distance_m <= PARAMS.max_speed_mps * dt + 1e-9).all()
        for m in range(3):
            assert clearance_m(SPEC, *poses[m, :2]) >= PARAMS.radius_m - 1e-12
            for k in range(m + 1, 3):
                assert math.hypot(*(poses[m, :2] - poses[k, :2])) >= 2 * PARAMS.radius_m - 1e-12
