"""The allocation's seed matching (swarm/allocation.py) on tied layouts: robots placed symmetrically
about the belief's symmetry axes, so that two assignments cost the same total distance. The
documented rule settles the tie: the solver sees the robots in canonical order (by x, then y), so
every robot, listing the team in whatever order, computes the same assignment."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from swarm.allocation import allocate
from swarm.grids import BeliefGrid

GRID = BeliefGrid(cell_size_m=1.0, free=np.ones((5, 5), dtype=bool))  # centres at 0.5 … 4.5 m


def belief_peaked_at(cells: list[tuple[int, int]]) -> np.ndarray:
    """Equal peaks on ``cells`` (j, i) over a uniform floor: the top-M seeds are the peaks, ranked
    by candidate index (ties to the lowest)."""
    img = np.ones(GRID.shape)
    for j, i in cells:
        img[j, i] = 5.0
    b = img[GRID.free]
    return b / b.sum()


LAYOUTS = {
    # peaks mirror-symmetric about x = 2.5, robots on that axis mirror-symmetric about y = 2.5:
    # every robot is sqrt(5) m from every seed
    "all-equal": ([(2, 1), (2, 3)], [(2.5, 0.5), (2.5, 4.5)]),
    # peaks on the axis x = 2.5, robots mirror-symmetric about it: both assignments sum to sqrt 2 + sqrt 10
    "mirror": ([(1, 2), (3, 2)], [(1.5, 0.5), (3.5, 0.5)]),
    # the same pair beside a third robot whose seed is clear
    "mirror-and-one": ([(1, 2), (3, 2), (4, 4)], [(1.5, 0.5), (3.5, 0.5), (4.5, 4.5)]),
}


def canonical_seed_of(robot_xy: np.ndarray, seed_xy: np.ndarray) -> np.ndarray:
    """The documented rule, written out: the assignment of least total distance as the solver
    finds it with the robots sorted by x, then y; seed index per robot in the listed order."""
    order = sorted(range(len(robot_xy)), key=lambda r: (robot_xy[r, 0], robot_xy[r, 1]))
    cost = np.hypot(*(robot_xy[order][:, None, :] - seed_xy[None, :, :]).transpose(2, 0, 1))
    rows, cols = linear_sum_assignment(cost)
    seed_of = np.empty(len(robot_xy), dtype=np.int64)
    seed_of[np.asarray(order)[rows]] = cols
    return seed_of


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_a_tied_matching_is_the_same_whatever_order_the_robots_are_listed_in(layout):
    peaks, robots = LAYOUTS[layout]
    belief = belief_peaked_at(peaks)
    xy = np.array(robots, dtype=float)
    ranked = sorted(int(GRID.index_grid()[j, i]) for j, i in peaks)  # the seeds, best first
    seed_xy = GRID.centers_m()[ranked]
    # the tie is real: another assignment costs the same total distance
    cost = np.hypot(*(xy[:, None, :] - seed_xy[None, :, :]).transpose(2, 0, 1))
    totals = {p: cost[np.arange(len(xy)), list(p)].sum() for p in itertools.permutations(range(len(xy)))}
    assert sum(np.isclose(t, min(totals.values()), rtol=0, atol=1e-12) for t in totals.values()) >= 2
    want_seed = np.asarray(ranked)[canonical_seed_of(xy, seed_xy)]  # candidate index per robot
    reference = allocate(belief, GRID, xy)
    np.testing.assert_array_equal(reference.seeds, want_seed)
    for order in itertools.permutations(range(len(xy))):
        listed = list(order)  # robot m of this listing is robot order[m] of the reference
        got = allocate(belief, GRID, xy[listed])
        np.testing.assert_array_equal(got.seeds, reference.seeds[listed])
        owner = np.where(got.labels >= 0, np.asarray(listed)[np.maximum(got.labels, 0)], -1)
        np.testing.assert_array_equal(owner, reference.labels)


def test_the_first_robot_by_x_then_y_takes_the_best_seed_when_every_cost_ties():
    """All four distances equal: the canonical order alone decides, the robot at the lower y (same
    x) takes the best-ranked seed, the lower candidate index, in either listing."""
    peaks, robots = LAYOUTS["all-equal"]
    belief = belief_peaked_at(peaks)
    best = int(GRID.index_grid()[2, 1])
    for xy in (np.array(robots), np.array(robots[::-1])):
        got = allocate(belief, GRID, xy)
        low = int(np.argmin(xy[:, 1]))
        assert got.seeds[low] == best
        assert got.labels[best] == low
