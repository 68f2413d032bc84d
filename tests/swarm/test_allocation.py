"""Informative region allocation (paper §3.3) on the built-in maps' belief grids."""

from __future__ import annotations

from collections import deque
from functools import cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from swarm.allocation import (
    ALLOCATION_METHODS,
    AllocationParams,
    allocate,
    candidate_neighbours,
)
from swarm.grids import BeliefGrid
from world.geometry import rasterize
from world.maps import builtin_map_names, resolve_map

MAPS = builtin_map_names()


@cache
def belief_grid(name: str) -> BeliefGrid:
    return BeliefGrid(0.2, ~rasterize(resolve_map(name), 0.2).solid)


def random_belief(grid: BeliefGrid, seed: int) -> np.ndarray:
    """A mixture of a few Gaussian blobs over a floor, sometimes with zeroed cells: diffuse,
    peaked, multi-modal and tied beliefs all occur."""
    rng = np.random.default_rng(seed)
    c = grid.centers_m()
    b = np.full(len(c), rng.choice([0.0, 1e-6, 1e-3]))
    for _ in range(rng.integers(1, 4)):
        mu = c[rng.integers(len(c))]
        width = rng.uniform(0.2, 3.0)
        b += rng.uniform(0.2, 1.0) * np.exp(-np.sum((c - mu) ** 2, axis=1) / (2 * width**2))
    if rng.random() < 0.3:
        b[rng.random(len(b)) < 0.2] = 0.0
    if rng.random() < 0.2:
        b = np.round(b / b.max(), 1)  # many exact ties
    if b.sum() == 0:
        b[:] = 1.0
    return b / b.sum()


def random_robots(grid: BeliefGrid, seed: int, m: int) -> np.ndarray:
    rng = np.random.default_rng(seed + 1)
    return grid.centers_m()[rng.choice(grid.n_candidates, m, replace=False)] + rng.uniform(-0.1, 0.1, (m, 2))


def connected(grid: BeliefGrid, members: np.ndarray) -> bool:
    """Connectivity through the allocation's own moves (8-connected, no corner cutting)."""
    adjacency = candidate_neighbours(grid)
    inside = set(members.tolist())
    seen = {members[0]}
    queue = deque([members[0]])
    while queue:
        for c in adjacency[queue.popleft()]:
            if c in inside and c not in seen:
                seen.add(c)
                queue.append(c)
    return len(seen) == len(inside)


cases = st.tuples(st.sampled_from(MAPS), st.integers(0, 2**31 - 1), st.integers(1, 8))


@settings(max_examples=60, deadline=None)
@given(case=cases)
def test_allocation_invariants(case):
    name, seed, m = case
    grid = belief_grid(name)
    b = random_belief(grid, seed)
    params = AllocationParams()
    a = allocate(b, grid, random_robots(grid, seed, m), params)

    n_e = grid.n_candidates
    assert a.labels.shape == a.active.shape == a.unreachable.shape == (n_e,)
    assert a.seeds.shape == (m,)
    assert ((a.labels >= -1) & (a.labels < m)).all()
    # seeds: the top-M active cells (top-M overall when fewer are active), ties to the lowest index
    above = b > params.threshold(n_e)
    pool = np.flatnonzero(above) if above.sum() >= m else np.arange(n_e)
    expected = pool[np.lexsort((pool, -b[pool]))][:m]
    assert sorted(a.seeds.tolist()) == sorted(expected.tolist())
    assert np.array_equal(a.active, above | np.isin(np.arange(n_e), a.seeds))
    # each robot's region holds its own seed, only active cells, and is connected
    assert np.array_equal(a.labels[a.seeds], np.arange(m))
    assert a.active[a.labels >= 0].all()
    for r in range(m):
        members = a.region(r)
        assert connected(grid, members)
        region_img = grid.to_image((a.labels == r).astype(float), fill=0.0) > 0
        assert ndimage.label(region_img, structure=np.ones((3, 3)))[1] == 1  # 8-connected
        if not a.relaxed:
            assert len(members) <= a.cap_cells
    assert a.cap_cells == pytest.approx(params.alpha * a.active.sum() / m)
    # every active cell is assigned unless no region can reach it through active cells
    assert np.array_equal(a.unreachable, a.active & (a.labels < 0))
    adjacency = candidate_neighbours(grid)
    for c in np.flatnonzero(a.unreachable):
        assert all(a.labels[d] < 0 for d in adjacency[c])


@settings(max_examples=30, deadline=None)
@given(case=cases, perm_seed=st.integers(0, 2**31 - 1))
def test_allocation_is_deterministic_and_independent_of_robot_order(case, perm_seed):
    name, seed, m = case
    grid = belief_grid(name)
    b = random_belief(grid, seed)
    xy = random_robots(grid, seed, m)
    a = allocate(b, grid, xy)
    again = allocate(b.copy(), grid, xy.copy())
    assert np.array_equal(a.labels, again.labels) and np.array_equal(a.seeds, again.seeds)
    assert a.relaxed == again.relaxed

    perm = np.random.default_rng(perm_seed).permutation(m)  # robot k of the new list is old perm[k]
    p = allocate(b, grid, xy[perm])
    assert np.array_equal(p.seeds, a.seeds[perm])
    assert np.array_equal(np.where(p.labels >= 0, perm[np.maximum(p.labels, 0)], -1), a.labels)
    assert np.array_equal(p.active, a.active) and p.relaxed == a.relaxed


def test_seeds_go_to_the_nearest_robots():
    grid = belief_grid("wind_tunnel")
    c = grid.centers_m()
    b = sum(np.exp(-np.sum((c - peak) ** 2, axis=1) / 0.02) for peak in ([8.1, 2.1], [1.5, 2.1]))
    b /= b.sum()
    a = allocate(b, grid, np.array([[9.0, 2.0], [1.0, 2.0]]))
    seed_xy = c[a.seeds]
    assert seed_xy[0][0] > 5 and seed_xy[1][0] < 5


def line_grid(n: int) -> BeliefGrid:
    return BeliefGrid(0.2, np.ones((1, n), dtype=bool))


def test_cap_is_relaxed_when_a_region_is_hemmed_in():
    # a 1 x 10 corridor whose two best cells are its first two: region 0 is walled in by region 1,
    # which stops at the cap (1.5·10/2 = 7.5 cells), so the last cells need the cap lifted
    grid = line_grid(10)
    b = np.linspace(1.0, 0.5, 10)
    a = allocate(b / b.sum(), grid, np.array([[0.1, 0.1], [0.3, 0.1]]))
    assert a.relaxed
    assert (a.labels >= 0).all()
    assert a.labels.tolist() == [0] + [1] * 9


def test_cap_holds_when_regions_can_balance():
    grid = line_grid(10)
    b = np.ones(10)
    b[0] = b[9] = 2.0
    a = allocate(b / b.sum(), grid, np.array([[0.1, 0.1], [1.9, 0.1]]))
    assert not a.relaxed
    assert a.labels.tolist() == [0] * 5 + [1] * 5


def test_active_components_without_a_seed_are_unreachable():
    grid = line_grid(9)
    b = np.array([5, 4, 0, 0, 0, 0, 0, 3, 3], dtype=float)
    a = allocate(b / b.sum(), grid, np.array([[0.1, 0.1]]))
    assert a.labels.tolist() == [0, 0, -1, -1, -1, -1, -1, -1, -1]
    assert np.flatnonzero(a.unreachable).tolist() == [7, 8]


def test_fewer_active_cells_than_robots_take_the_top_cells_overall():
    grid = line_grid(6)
    b = np.zeros(6)
    b[3] = 1.0
    a = allocate(b, grid, np.array([[0.1, 0.1], [0.7, 0.1], [0.3, 0.1]]))
    assert sorted(a.seeds.tolist()) == [0, 1, 3]
    assert a.seeds.tolist() == [0, 3, 1]  # each seed to the robot standing on it
    assert a.active.sum() == 3 and not a.unreachable.any()


def test_regions_do_not_connect_across_an_obstacle_corner():
    free = np.array([[True, False], [False, True]])
    grid = BeliefGrid(0.2, free)
    a = allocate(np.array([0.6, 0.4]), grid, np.array([[0.1, 0.1]]))
    assert a.labels.tolist() == [0, -1]
    assert a.unreachable.tolist() == [False, True]


@pytest.mark.parametrize("bad", [{"epsilon": -0.1}, {"alpha": 0.9}, {"alpha": float("nan")}])
def test_params_are_validated(bad):
    with pytest.raises(ValueError, match="AllocationParams"):
        AllocationParams(**bad)


def test_bad_inputs_are_rejected():
    grid = line_grid(4)
    with pytest.raises(ValueError, match="candidates"):
        allocate(np.ones(3) / 3, grid, np.zeros((1, 2)))
    with pytest.raises(ValueError, match="robots"):
        allocate(np.ones(4) / 4, grid, np.zeros((5, 2)))
    with pytest.raises(ValueError, match="non-negative"):
        allocate(np.array([1.0, -0.5, 0.25, 0.25]), grid, np.zeros((1, 2)))


def test_registry_names_the_method():
    assert ALLOCATION_METHODS["region-bfs"] is allocate
