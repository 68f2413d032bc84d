"""Informative region allocation (paper §3.3): split the active cells of the fused belief into one
connected, balanced region per robot, the same on every robot that computes it."""

from __future__ import annotations

import heapq
import math
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from swarm.grids import BeliefGrid
from swarm.scipy_ext import linear_sum_assignment  # scipy's, without scipy.optimize's import

# 8-neighbourhood in a fixed order (E, N, W, S, then the diagonals) so the growth is reproducible
_STEPS = ((0, 1), (1, 0), (0, -1), (-1, 0), (1, 1), (1, -1), (-1, -1), (-1, 1))


@dataclass(frozen=True)
class AllocationParams:
    """epsilon: activity threshold in units of the uniform belief: a cell is active when
    b > epsilon / N_e. alpha: the soft cap on a region's size, |C_m| ≤ alpha·N_active/M (eq. 9's
    companion in §3.3; the paper asks alpha > 1, alpha = 1 is an exact equal split)."""

    epsilon: float = 0.1
    alpha: float = 1.5

    def __post_init__(self):
        if not (math.isfinite(self.epsilon) and self.epsilon >= 0.0):
            raise ValueError(f"AllocationParams.epsilon must be a finite number >= 0, got {self.epsilon}")
        if not (math.isfinite(self.alpha) and self.alpha >= 1.0):
            raise ValueError(f"AllocationParams.alpha must be a finite number >= 1, got {self.alpha}")

    def threshold(self, n_candidates: int) -> float:
        """The absolute activity threshold ε for a belief over ``n_candidates`` cells."""
        return self.epsilon / n_candidates


@dataclass(frozen=True, eq=False)
class Allocation:
    """The regions of one allocation.

    labels: (N_e,) int, the robot index owning each candidate, −1 for inactive or unassigned cells.
    seeds: (M,) int, the candidate index of each robot's seed cell.
    active: (N_e,) bool, cells with b > ε (plus the seeds, when fewer than M cells are above ε).
    unreachable: (N_e,) bool, active cells no seed's region can reach through active cells; they
        stay unassigned (label −1).
    relaxed: True when the soft cap had to be lifted to assign every reachable active cell.
    cap_cells: the soft cap α·N_active/M.
    """

    labels: np.ndarray
    seeds: np.ndarray
    active: np.ndarray
    unreachable: np.ndarray
    relaxed: bool
    cap_cells: float

    def region(self, m: int) -> np.ndarray:
        """Candidate indices of robot m's region, ascending."""
        return np.flatnonzero(self.labels == m)


def candidate_neighbours(grid: BeliefGrid) -> list[list[int]]:
    """For each candidate, the candidate indices of its 8-connected neighbours in a fixed order
    (E, N, W, S, then the diagonals). A diagonal step counts only when both cells it passes
    between are candidates, so a region never connects across an obstacle's corner."""
    free = grid.free
    ny, nx = free.shape
    pad = np.zeros((ny + 2, nx + 2), dtype=bool)
    pad[1:-1, 1:-1] = free
    idx = np.full((ny + 2, nx + 2), -1, dtype=np.int64)
    idx[1:-1, 1:-1] = grid.index_grid()
    jj, ii = np.nonzero(free)
    jj, ii = jj + 1, ii + 1
    columns = []
    for dj, di in _STEPS:
        ok = pad[jj + dj, ii + di]
        if dj and di:
            ok &= pad[jj + dj, ii] & pad[jj, ii + di]
        columns.append(np.where(ok, idx[jj + dj, ii + di], -1))
    table = np.stack(columns, axis=1).tolist()
    return [[c for c in row if c >= 0] for row in table]


def _top_cells(belief: np.ndarray, pool: np.ndarray, count: int) -> np.ndarray:
    """The ``count`` highest-belief candidates among ``pool`` (indices), ties to the lowest index."""
    order = pool[np.lexsort((pool, -belief[pool]))]
    return order[:count]


def _match(robot_xy: np.ndarray, seed_xy: np.ndarray) -> np.ndarray:
    """Seed index for each robot minimizing the total Euclidean distance.

    The solver sees the robots in a canonical order (by x, then y), so the matching does not
    depend on the order the robots were listed in; only robots at exactly the same position fall
    back to their list order.
    """
    m = len(robot_xy)
    canonical = np.lexsort((np.arange(m), robot_xy[:, 1], robot_xy[:, 0]))
    xy = robot_xy[canonical]
    cost = np.hypot(xy[:, None, 0] - seed_xy[None, :, 0], xy[:, None, 1] - seed_xy[None, :, 1])
    rows, cols = linear_sum_assignment(cost)
    seed_of = np.empty(m, dtype=np.int64)
    seed_of[canonical[rows]] = cols
    return seed_of


def _grow(adjacency: list[list[int]], active: np.ndarray, seeds: np.ndarray, cap: float) -> tuple[np.ndarray, bool]:
    """Multi-seed BFS over active cells; region r starts at seeds[r].

    One cell is added per step, to the smallest region that can still grow (ties to the lower r),
    taking the next unassigned active neighbour of the oldest cell in its BFS queue. A region at
    the cap stops; when every growable region is capped but cells remain reachable, the cap is
    lifted (relaxed) and growth goes on, still smallest first, until nothing reachable is left.
    Returns the region of every candidate (−1 unassigned) and whether the cap was lifted.
    """
    is_active = active.tolist()
    owner = [-1] * len(is_active)
    queues: list[deque[int]] = []
    sizes = [1] * len(seeds)
    for r, s in enumerate(seeds.tolist()):
        owner[s] = r
        queues.append(deque([s]))

    def next_cell(r: int) -> int | None:
        q = queues[r]
        while q:
            for c in adjacency[q[0]]:
                if is_active[c] and owner[c] < 0:
                    return c
            q.popleft()  # every neighbour taken: this cell is never useful again
        return None

    relaxed = False
    for phase, limit in enumerate((cap, math.inf)):
        heap = [(sizes[r], r) for r in range(len(seeds)) if sizes[r] + 1 <= limit]
        heapq.heapify(heap)
        while heap:
            _, r = heapq.heappop(heap)
            c = next_cell(r)
            if c is None:
                continue  # frontier exhausted: this region is done
            owner[c] = r
            queues[r].append(c)
            sizes[r] += 1
            relaxed = relaxed or phase == 1
            if sizes[r] + 1 <= limit:
                heapq.heappush(heap, (sizes[r], r))
        if all(next_cell(r) is None for r in range(len(seeds))):
            break
    return np.asarray(owner, dtype=np.int64), relaxed


def allocate(
    belief: np.ndarray, grid: BeliefGrid, robot_xy: np.ndarray, params: AllocationParams = AllocationParams()
) -> Allocation:
    """Allocate the active cells of ``belief`` to the robots (paper §3.3).

    belief: (N_e,) probabilities over the candidates of ``grid`` (the fused belief).
    robot_xy: (M, 2) robot positions in m, map frame; row m is robot m.

    Active cells are b > ε; the top-M active cells (ties to the lowest index) seed the regions —
    the top-M cells overall when fewer than M are active, and those seeds then count as active;
    seeds go to robots by the assignment of least total distance; regions grow by a multi-seed BFS
    over active cells (8-connected, no corner cutting), smallest region first, with the soft cap
    |C_m| ≤ α·N_active/M, lifted only if reachable active cells would otherwise be left over.
    Active cells in components without a seed stay unassigned and are flagged ``unreachable``.

    The result depends only on the belief, the grid and the set of robot positions: listing the
    robots in another order permutes the labels accordingly, and no robot has a notion of self.
    """
    b = np.asarray(belief, dtype=float)
    n_e = grid.n_candidates
    if b.shape != (n_e,):
        raise ValueError(f"allocate: belief has shape {b.shape}, the grid has {n_e} candidates")
    if not np.isfinite(b).all() or (b < 0).any():
        raise ValueError("allocate: belief must be finite and non-negative")
    xy = np.asarray(robot_xy, dtype=float)
    if xy.ndim != 2 or xy.shape[1] != 2 or not np.isfinite(xy).all():
        raise ValueError(f"allocate: robot_xy must be a finite (M, 2) array, got shape {xy.shape}")
    m = len(xy)
    if not 1 <= m <= n_e:
        raise ValueError(f"allocate: need 1 <= M <= N_e ({n_e}) robots, got {m}")

    active = b > params.threshold(n_e)
    pool = np.flatnonzero(active)
    if len(pool) < m:
        pool = np.arange(n_e)
    ranked_seeds = _top_cells(b, pool, m)  # region r grows from the r-th best seed
    active[ranked_seeds] = True
    n_active = int(active.sum())
    cap = params.alpha * n_active / m

    region_of, relaxed = _grow(candidate_neighbours(grid), active, ranked_seeds, cap)
    seed_of_robot = _match(xy, grid.centers_m()[ranked_seeds])
    robot_of_region = np.empty(m, dtype=np.int64)
    robot_of_region[seed_of_robot] = np.arange(m)
    labels = np.where(region_of >= 0, robot_of_region[np.maximum(region_of, 0)], -1)
    return Allocation(
        labels=labels,
        seeds=ranked_seeds[seed_of_robot],
        active=active,
        unreachable=active & (labels < 0),
        relaxed=relaxed,
        cap_cells=cap,
    )


AllocationMethod = Callable[[np.ndarray, BeliefGrid, np.ndarray, AllocationParams], Allocation]
"""An allocation method: (belief (N_e,), grid, robot_xy (M, 2), params) -> Allocation."""

ALLOCATION_METHODS: Mapping[str, AllocationMethod] = MappingProxyType({"region-bfs": allocate})
