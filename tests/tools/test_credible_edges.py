"""The record's credible-region fields (tools/mission/record.py: ``credible_fields``,
``source_cell``) on a hand-made belief: the 90 % region's area is its cell count times the cell
area, and a source on a cell edge or corner belongs to the cell above and to the right of it
(floor of x / h and y / h), so it is inside the region only when that cell is."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from swarm import fusion
from swarm.grids import BeliefGrid
from tools.mission import MissionConfig, record
from tools.mission.record import credible_fields, source_cell
from world.maps import resolve_map

H = 0.5
belief_grid = record.belief_grid  # the very grid credible_fields builds (wherever it is defined)


def cell_index(grid: BeliefGrid, j: int, i: int) -> int:
    index = int(grid.index_grid()[j, i])
    assert index >= 0, (j, i)
    return index


@pytest.fixture
def small_grid():
    """4 rows × 6 columns of 0.5 m; cell (j=2, i=4) is not a candidate."""
    free = np.ones((4, 6), dtype=bool)
    free[2, 4] = False
    return BeliefGrid(cell_size_m=H, free=free)


@pytest.mark.parametrize(
    "xy, ji",
    [
        ((1.0, 0.5), (1, 2)),  # the corner of cells (0, 1), (0, 2), (1, 1), (1, 2)
        ((1.0, 0.7), (1, 2)),  # on a vertical edge
        ((1.2, 0.5), (1, 2)),  # on a horizontal edge
        ((0.999, 0.499), (0, 1)),  # just below and left of that corner
        ((1.49, 0.99), (1, 2)),  # the upper right of a cell: rounding would give (2, 3)
        ((1.01, 0.51), (1, 2)),
        ((0.0, 0.0), (0, 0)),  # the map's origin
        ((3.0, 2.0), (3, 5)),  # the map's far corner: the last cell, not one past it
        ((2.05, 1.3), (2, 3)),  # in the non-candidate cell (2, 4): the nearest candidate centre
    ],
)
def test_the_source_cell_is_the_floor_of_its_coordinates(small_grid, xy, ji):
    assert source_cell(small_grid, xy) == cell_index(small_grid, *ji)


# a 2 × 2 block of cells in the wind tunnel at 0.5 m holding 95 % of the belief, 85 % in three of them
BLOCK = ((5, 2, 0.40), (5, 3, 0.30), (6, 2, 0.15), (6, 3, 0.10))


@pytest.fixture(scope="module")
def region():
    config = MissionConfig(map="wind_tunnel", belief_cell_m=H)
    grid = belief_grid(resolve_map(config.map), H)
    p = np.full(grid.n_candidates, 0.05 / (grid.n_candidates - len(BLOCK)))
    block = [cell_index(grid, j, i) for j, i, _ in BLOCK]
    p[block] = [q for _, _, q in BLOCK]
    cells = fusion.credible_region(np.log(p), 0.9)
    assert sorted(cells.tolist()) == sorted(block)  # 0.85 is short of 90 %: all four cells
    return config, SimpleNamespace(credible_cells=cells)


@pytest.mark.parametrize(
    "xy, inside",
    [
        ((1.0, 2.5), True),  # the block's lower-left corner: cell (5, 2)
        ((1.5, 3.0), True),  # the block's centre, a corner of all four: cell (6, 3)
        ((1.999, 3.499), True),  # just inside the upper-right corner: cell (6, 3)
        ((2.0, 3.5), False),  # the upper-right corner: cell (7, 4), outside
        ((2.0, 3.0), False),  # on the right edge: cell (6, 4)
        ((1.3, 3.5), False),  # on the top edge: cell (7, 2)
        ((0.999, 2.7), False),  # just left of the left edge: cell (5, 1)
        ((1.2, 2.4999), False),  # just below the bottom edge: cell (4, 2)
    ],
)
def test_credible_area_and_whether_it_holds_a_source_on_a_cell_edge(region, xy, inside):
    config, report = region
    fields = credible_fields(config, report, xy)
    assert fields == {"credible_area_m2": 4 * H * H, "credible_contains_source": inside}


def test_no_region_or_a_region_off_the_grid_gives_no_fields(region):
    config, _ = region
    nothing = {"credible_area_m2": None, "credible_contains_source": None}
    assert credible_fields(config, SimpleNamespace(credible_cells=np.array([], dtype=np.int64)), (1, 1)) == nothing
    off = belief_grid(resolve_map(config.map), H).n_candidates
    assert credible_fields(config, SimpleNamespace(credible_cells=np.array([0, off])), (1, 1)) == nothing
