"""Goal rule, inflation, A* paths, the waypoint controller, and the traffic rule in a doorway."""

from __future__ import annotations

import heapq
import itertools
import math
from functools import cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.allocation import allocate
from swarm.grids import BeliefGrid, OccupancyGrid
from swarm.planner import (
    ControllerParams,
    Manoeuvre,
    WaypointController,
    _astar,
    inflate,
    plan_among_robots,
    plan_path,
    region_goal,
    segment_is_free,
)
from world.geometry import rasterize
from world.kinematics import clearance_m, move_robots
from world.maps import builtin_map_names, parse_map, resolve_map

MAPS = builtin_map_names()
RADIUS_M = 0.07


@cache
def occupancy(name: str) -> OccupancyGrid:
    spec = resolve_map(name)
    return OccupancyGrid(spec.cell_size_m, rasterize(spec).solid)


@cache
def inflated(name: str) -> OccupancyGrid:
    return inflate(occupancy(name))


def dense(path: np.ndarray, step_m: float = 0.005) -> np.ndarray:
    pts = []
    for a, b in itertools.pairwise(path):
        n = max(2, math.ceil(np.hypot(*(b - a)) / step_m) + 1)
        pts.append(a + np.linspace(0, 1, n)[:, None] * (b - a))
    return np.vstack(pts)


def free_point(grid: OccupancyGrid, rng: np.random.Generator) -> np.ndarray:
    cells = np.argwhere(~grid.solid)
    j, i = cells[rng.integers(len(cells))]
    return (np.array([i, j]) + rng.uniform(0, 1, 2)) * grid.cell_size_m


# ----------------------------------------------------------------------------------- inflation
def test_inflation_keeps_the_body_off_every_obstacle():
    spec = resolve_map("office")
    grid = inflated("office")
    h = grid.cell_size_m
    j, i = np.nonzero(~grid.solid)
    for x, y in zip((i + 0.5) * h, (j + 0.5) * h):
        assert clearance_m(spec, x, y) >= RADIUS_M + 0.05 - 1e-9
    # and it is not much more than that: cells just beyond the margin stay free
    assert (~grid.solid).sum() > 0.8 * (~occupancy("office").solid).sum()


def test_inflation_grows_the_outer_walls():
    grid = inflate(OccupancyGrid(0.05, np.zeros((20, 30), dtype=bool)), 0.12)
    assert grid.solid[:, :2].all() and grid.solid[:2, :].all() and grid.solid[-2:, :].all()
    assert not grid.solid[3:-3, 3:-3].any()


# ---------------------------------------------------------------------------------------- paths
@settings(max_examples=40, deadline=None)
@given(name=st.sampled_from(MAPS), seed=st.integers(0, 2**31 - 1))
def test_paths_never_enter_inflated_obstacles(name, seed):
    rng = np.random.default_rng(seed)
    grid = inflated(name)
    spec = resolve_map(name)
    start, goal = free_point(occupancy(name), rng), free_point(occupancy(name), rng)
    path = plan_path(grid, start, goal)
    assert path is not None, "the built-in maps are connected"
    assert path.shape[1] == 2 and len(path) >= 2
    h = grid.cell_size_m
    pts = dense(path)
    # after the snap of a start/goal lying inside the inflation, every point is in a free cell
    cells_j = np.floor(pts[:, 1] / h).astype(int)
    cells_i = np.floor(pts[:, 0] / h).astype(int)
    assert not grid.solid[cells_j, cells_i].any()
    assert all(segment_is_free(grid.solid, h, a, b) for a, b in itertools.pairwise(path))
    assert min(clearance_m(spec, x, y) for x, y in pts) >= RADIUS_M
    assert np.hypot(*(path[-1] - goal)) < 0.2


def test_astar_goes_around_the_wind_tunnel_walls():
    grid = inflated("wind_tunnel")
    path = plan_path(grid, (1.0, 1.0), (9.0, 3.0))
    assert path is not None
    assert np.allclose(path[0], (1.0, 1.0)) and np.allclose(path[-1], (9.0, 3.0))
    length = np.sum(np.hypot(*np.diff(path, axis=0).T))
    assert length > np.hypot(8.0, 2.0) + 0.1  # the straight line is blocked by both walls
    assert len(path) <= 8  # shortcut to a few waypoints
    # the S: it must pass below the north wall (x 3.75-4.25) and above the south wall (6.75-7.25)
    pts = dense(path)
    assert pts[np.abs(pts[:, 0] - 4.0) < 0.25, 1].max() < 1.5
    assert pts[np.abs(pts[:, 0] - 7.0) < 0.25, 1].min() > 2.5


def test_no_path_is_none_and_robots_are_planned_around():
    grid = inflated("wind_tunnel")
    # a wall of robots across the gap below the north wall closes it
    wall = [(4.0, y) for y in np.arange(0.1, 1.6, 0.2)]
    assert plan_path(grid, (1.0, 1.0), (9.0, 3.0), blocked_xy=wall) is None
    path = plan_path(grid, (1.0, 1.0), (3.0, 1.0), blocked_xy=[(2.0, 1.0)])
    pts = dense(path)
    assert np.hypot(pts[:, 0] - 2.0, pts[:, 1] - 1.0).min() >= 0.19 - 0.05 / math.sqrt(2)
    with pytest.raises(ValueError, match="outside"):
        plan_path(grid, (-1.0, 1.0), (3.0, 1.0))


def test_start_and_goal_inside_the_inflation_are_snapped():
    grid = inflated("wind_tunnel")
    path = plan_path(grid, (0.02, 0.02), (4.0, 3.0))  # a corner / inside the north wall
    assert path is not None
    assert np.hypot(*(path[0] - (0.02, 0.02))) < 0.2
    assert np.hypot(*(path[-1] - (4.0, 3.0))) < 0.4 and not (3.75 < path[-1][0] < 4.25 and path[-1][1] > 1.5)


# ----------------------------------------------------------------------------------------- goal
@settings(max_examples=30, deadline=None)
@given(name=st.sampled_from(MAPS), seed=st.integers(0, 2**31 - 1), m=st.integers(1, 6))
def test_goal_lies_in_the_robots_own_region(name, seed, m):
    rng = np.random.default_rng(seed)
    grid = BeliefGrid(0.2, ~rasterize(resolve_map(name), 0.2).solid)
    c = grid.centers_m()
    b = sum(np.exp(-np.sum((c - c[rng.integers(len(c))]) ** 2, axis=1) / rng.uniform(0.1, 4)) for _ in range(3)) + 1e-4
    b /= b.sum()
    xy = c[rng.choice(len(c), m, replace=False)]
    a = allocate(b, grid, xy)
    index = {tuple(p): k for k, p in enumerate(c)}
    for r in range(m):
        goal = region_goal(b, a.labels, r, grid)
        assert a.labels[index[goal]] == r


def test_goal_is_the_weighted_centroid_snapped_into_a_non_convex_region():
    grid = BeliefGrid(0.2, np.ones((5, 5), dtype=bool))
    labels = -np.ones(25, dtype=int)
    ring = [k for k in range(25) if k // 5 in (0, 4) or k % 5 in (0, 4)]  # a hollow square
    labels[ring] = 0
    b = np.ones(25) / 25
    goal = region_goal(b, labels, 0, grid)
    assert labels[[tuple(p) for p in grid.centers_m()].index(goal)] == 0
    # an uneven weight pulls the goal: all mass on one cell puts the goal there
    b = np.zeros(25)
    b[24] = 1.0
    assert region_goal(b, labels, 0, grid) == pytest.approx((0.9, 0.9))
    with pytest.raises(ValueError, match="no region"):
        region_goal(b, labels, 1, grid)


# ----------------------------------------------------------------------------------- controller
def test_controller_turns_in_place_then_drives_and_stops_at_the_goal():
    ctl = WaypointController()
    path = np.array([[0.0, 0.0], [1.0, 0.0]])
    v, w, index, arrived = ctl.command((0.0, 0.0, math.pi), path, 0)
    assert v == 0.0 and abs(w) > 0 and index == 1 and not arrived
    v, w, _, _ = ctl.command((0.0, 0.0, 0.0), path, 1)
    assert v == pytest.approx(0.27) and w == 0.0
    v_near, _, _, _ = ctl.command((0.9, 0.0, 0.0), path, 1)
    assert 0 < v_near < 0.27
    assert ctl.command((0.97, 0.0, 1.0), path, 1) == (0.0, 0.0, 1, True)


def test_controller_follows_a_path_on_the_wind_tunnel():
    spec = resolve_map("wind_tunnel")
    path = plan_path(inflated("wind_tunnel"), (1.0, 1.0), (9.0, 3.0))
    ctl = WaypointController(ControllerParams())
    pose = np.array([[1.0, 1.0, math.pi / 2]])
    index, t = 0, 0.0
    while t < 80.0:
        v, w, index, arrived = ctl.command(pose[0], path, index)
        if arrived:
            break
        result = move_robots(spec, pose, [[v, w]], 0.1)
        assert not result.collided[0]
        pose = result.poses
        t += 0.1
    assert arrived and np.hypot(*(pose[0, :2] - (9.0, 3.0))) <= 0.05
    assert t < 1.3 * np.sum(np.hypot(*np.diff(path, axis=0).T)) / 0.27 + 10


# -------------------------------------------------------------------------------------- traffic
def doorway_map(wall_thickness_m: float):
    """4 m × 2 m, a wall across the middle with a 0.4 m gap: room for one robot at a time."""
    x0 = 2.0 - wall_thickness_m / 2
    return parse_map(
        {
            "schema_version": 1,
            "name": "doorway",
            "area": {"width_m": 4.0, "height_m": 2.0, "cell_size_m": 0.05},
            "obstacles": [
                {"x_min_m": x0, "y_min_m": 0.0, "x_max_m": x0 + wall_thickness_m, "y_max_m": 0.8},
                {"x_min_m": x0, "y_min_m": 1.2, "x_max_m": x0 + wall_thickness_m, "y_max_m": 2.0},
            ],
            "inlets": [{"wall": "east", "start_m": 0.0, "end_m": 2.0, "speed_mps": 0.5}],
            "outlets": [{"wall": "west", "start_m": 0.0, "end_m": 2.0}],
            "source_region": {"x_min_m": 3.0, "y_min_m": 0.5, "x_max_m": 3.5, "y_max_m": 1.5},
            "start_region": {"x_min_m": 0.5, "y_min_m": 0.5, "x_max_m": 1.0, "y_max_m": 1.5},
        },
        "test.toml",
    )


def drive_team(spec, poses, goals, t_max_s: float, dt_s: float = 0.1, replan_every: int = 5):
    """Every robot runs the traffic rule every replan_every steps (in id order, on the poses of
    that moment) and the controller every step; returns the time each robot first reached its goal."""
    grid = inflate(OccupancyGrid(spec.cell_size_m, rasterize(spec).solid))
    ctl = WaypointController()
    poses = np.array(poses, dtype=float)
    goals = np.array(goals, dtype=float)
    m = len(poses)
    plans, index = [None] * m, [0] * m
    reached = [None] * m
    manoeuvres = set()
    t, step = 0.0, 0
    while t < t_max_s and any(r is None for r in reached):
        if step % replan_every == 0:
            for k in range(m):
                others = [n for n in range(m) if n != k]
                plans[k] = plan_among_robots(grid, k, poses[k, :2], goals[k], others, poses[others, :2], goals[others])
                index[k] = 0
                manoeuvres.add(plans[k].manoeuvre)
        commands = np.zeros((m, 2))
        for k in range(m):
            if plans[k].path is not None:
                v, w, index[k], _ = ctl.command(poses[k], plans[k].path, index[k])
                commands[k] = (v, w)
        poses = move_robots(spec, poses, commands, dt_s).poses
        t += dt_s
        step += 1
        for k in range(m):
            if reached[k] is None and np.hypot(*(poses[k, :2] - goals[k])) <= 0.06:
                reached[k] = t
    return reached, manoeuvres


@pytest.mark.parametrize("wall_thickness_m", [0.2, 1.0])
@pytest.mark.parametrize("swap", [False, True])
def test_two_robots_pass_through_one_doorway_from_opposite_sides(wall_thickness_m, swap):
    spec = doorway_map(wall_thickness_m)
    poses = [(1.0, 1.0, 0.0), (3.0, 1.0, math.pi)]
    goals = [(3.3, 1.0), (0.7, 1.0)]  # head-on through the same gap
    if swap:
        poses, goals = poses[::-1], goals[::-1]  # the other robot has right of way
    reached, manoeuvres = drive_team(spec, poses, goals, t_max_s=60.0)
    assert all(r is not None for r in reached), f"stuck: reached at {reached}"
    assert max(reached) < 40.0
    assert Manoeuvre.RETREAT in manoeuvres  # someone did have to give way


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), wall_thickness_m=st.sampled_from([0.2, 0.6, 1.0]))
def test_random_head_on_doorway_crossings_never_deadlock(seed, wall_thickness_m):
    rng = np.random.default_rng(seed)
    spec = doorway_map(wall_thickness_m)
    west = (0.4, 2.0 - wall_thickness_m / 2 - 0.15)
    east = (2.0 + wall_thickness_m / 2 + 0.15, 3.6)

    def spot(xs):
        return rng.uniform(*xs), rng.uniform(0.4, 1.6)

    poses = [(*spot(west), rng.uniform(-math.pi, math.pi)), (*spot(east), rng.uniform(-math.pi, math.pi))]
    goals = [spot(east), spot(west)]
    reached, _ = drive_team(spec, poses, goals, t_max_s=90.0)
    assert all(r is not None for r in reached), f"stuck: reached at {reached}"


def test_yield_rule_is_by_id():
    grid = inflate(OccupancyGrid(0.05, rasterize(doorway_map(1.0)).solid))
    a, b = (1.45, 1.0), (2.3, 1.0)  # at the mouth of a 1 m corridor, and in it
    ga, gb = (3.3, 1.0), (0.7, 1.0)
    low = plan_among_robots(grid, 0, a, ga, [1], [b], [gb])
    high = plan_among_robots(grid, 1, b, gb, [0], [a], [ga])
    assert low.manoeuvre is Manoeuvre.GO or low.manoeuvre is Manoeuvre.WAIT
    assert high.manoeuvre is Manoeuvre.RETREAT and high.yielding_to == 0


# ------------------------------------------------- the compiled search is the pure-Python one
def _reference_astar(free, start, goal):
    """The pure-Python A* the compiled kernel replaced (issue 29), kept to compare against."""
    ny, nx = free.shape
    w = nx + 2
    pad = np.zeros((ny + 2, nx + 2), dtype=bool)
    pad[1:-1, 1:-1] = free
    ok = pad.ravel().tolist()
    s = (start[0] + 1) * w + start[1] + 1
    g_node = (goal[0] + 1) * w + goal[1] + 1
    gj, gi = divmod(g_node, w)
    straight = ((1, 0), (-1, 0), (w, 0), (-w, 0))
    diagonal = ((w + 1, w, 1), (w - 1, w, -1), (-w + 1, -w, 1), (-w - 1, -w, -1))

    def heuristic(n):
        j, i = divmod(n, w)
        dx, dy = abs(i - gi), abs(j - gj)
        return dx + dy + (math.sqrt(2.0) - 2.0) * min(dx, dy)

    cost, parent, closed = {s: 0.0}, {s: -1}, set()
    heap = [(heuristic(s), 0.0, s)]
    while heap:
        _, g, n = heapq.heappop(heap)
        if n in closed:
            continue
        if n == g_node:
            cells = []
            while n >= 0:
                j, i = divmod(n, w)
                cells.append((j - 1, i - 1))
                n = parent[n]
            return cells[::-1]
        closed.add(n)
        moves = [(n + d, 1.0) for d, _ in straight if ok[n + d]]
        moves += [(n + d, math.sqrt(2.0)) for d, a, b in diagonal if ok[n + d] and ok[n + a] and ok[n + b]]
        for m, step in moves:
            g2 = g + step
            if m not in closed and g2 < cost.get(m, math.inf):
                cost[m] = g2
                parent[m] = n
                heapq.heappush(heap, (g2 + heuristic(m), g2, m))
    return None


def _reference_segment_is_free(blocked, h, a_xy, b_xy):
    a, b = np.asarray(a_xy, dtype=float), np.asarray(b_xy, dtype=float)
    d = b - a
    cuts = [np.array([0.0, 1.0])]
    for axis in (0, 1):
        if d[axis] != 0.0:
            lo, hi = sorted((a[axis], b[axis]))
            cuts.append((np.arange(math.ceil(lo / h), math.floor(hi / h) + 1) * h - a[axis]) / d[axis])
    t = np.unique(np.clip(np.concatenate(cuts), 0.0, 1.0))
    mids = 0.5 * (t[:-1] + t[1:]) if len(t) > 1 else t
    pts = a + mids[:, None] * d
    i, j = np.floor(pts[:, 0] / h).astype(np.int64), np.floor(pts[:, 1] / h).astype(np.int64)
    ny, nx = blocked.shape
    if (i < 0).any() or (j < 0).any() or (i >= nx).any() or (j >= ny).any():
        return False
    return not blocked[j, i].any()


def test_the_compiled_search_finds_the_pure_python_paths_and_lines_of_sight():
    """Equal tie-breaking, equal floating point: every path and every line-of-sight answer is the
    one the pure-Python planner gave, so no committed trajectory changes (test_results_regenerate)."""
    rng = np.random.default_rng(29)
    seen_none = seen_path = 0
    for _ in range(60):
        ny, nx = int(rng.integers(3, 30)), int(rng.integers(3, 40))
        free = rng.random((ny, nx)) > rng.uniform(0.0, 0.45)
        cells = np.argwhere(free)
        if len(cells) < 2:
            continue
        s, g = (tuple(int(v) for v in cells[k]) for k in rng.choice(len(cells), 2, replace=False))
        want = _reference_astar(free, s, g)
        assert _astar(free, s, g) == want
        seen_none += want is None
        seen_path += want is not None
        h = float(rng.choice([0.05, 0.1, 0.2]))
        for _k in range(20):
            a = rng.uniform(-0.2, 1.1, 2) * (nx * h, ny * h)
            b = rng.uniform(-0.2, 1.1, 2) * (nx * h, ny * h)
            if rng.random() < 0.2:
                b[int(rng.integers(2))] = a[0] if rng.random() < 0.5 else b[0]  # axis-parallel pieces
            assert segment_is_free(~free, h, a, b) == _reference_segment_is_free(~free, h, a, b)
    assert seen_none and seen_path
