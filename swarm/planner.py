"""Motion for one robot: its goal in its region (paper eq. 10), a collision-free grid path (A*), a
waypoint controller, and the traffic rule by which two robots never deadlock."""

from __future__ import annotations

import enum
import heapq
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np

from swarm.grids import BeliefGrid, OccupancyGrid
from swarm.scipy_ext import label4

ROBOT_RADIUS_M = 0.07
"""Khepera IV body radius."""
INFLATION_MARGIN_M = 0.05
"""Clearance kept beyond the body. It must exceed half a cell diagonal of the 0.05 m map (0.035 m)
so that every point of a free cell, not only its centre, keeps the body off the obstacles."""
MAX_SPEED_MPS = 0.27

_SQRT2 = math.sqrt(2.0)


# ------------------------------------------------------------------------------------------ goal
def region_goal(belief: np.ndarray, labels: np.ndarray, m: int, grid: BeliefGrid) -> tuple[float, float]:
    """Robot m's goal: the belief-weighted centroid of its region (paper eq. 10), snapped to the
    nearest candidate centre of that region (a non-convex region's centroid may lie outside it).

    belief: (N_e,) probabilities; labels: (N_e,) robot index per candidate (−1 unassigned).
    A region whose cells all have zero belief uses the unweighted centroid. Distance ties go to
    the lowest candidate index. Raises ValueError when robot m has no cells.
    """
    b = np.asarray(belief, dtype=float)
    lab = np.asarray(labels)
    if b.shape != (grid.n_candidates,) or lab.shape != b.shape:
        raise ValueError(f"region_goal: belief {b.shape} and labels {lab.shape} must both be ({grid.n_candidates},)")
    members = np.flatnonzero(lab == m)
    if len(members) == 0:
        raise ValueError(f"region_goal: robot {m} has no region")
    centers = grid.centers_m()[members]
    w = b[members]
    total = w.sum()
    centroid = (w @ centers) / total if total > 0 else centers.mean(axis=0)
    nearest = int(np.argmin(np.sum((centers - centroid) ** 2, axis=1)))
    x, y = centers[nearest]
    return float(x), float(y)


def far_goal(
    belief: np.ndarray, labels: np.ndarray, m: int, grid: BeliefGrid, origin_xy, min_leg_m: float
) -> tuple[float, float] | None:
    """A goal at least ``min_leg_m`` from ``origin_xy`` for a robot whose centroid goal is closer:
    the most probable cell of robot m's region that far away, else the most probable assigned cell
    of any region, else None. Ties go to the lowest candidate index. So a team whose belief has
    stopped changing keeps sensing along paths through the likely cells instead of re-sampling
    the spot it is parked on."""
    b = np.asarray(belief, dtype=float)
    lab = np.asarray(labels)
    centers = grid.centers_m()
    far = np.hypot(*(centers - np.asarray(origin_xy, dtype=float)[:2]).T) >= min_leg_m
    for pool in (far & (lab == m), far & (lab >= 0)):
        if pool.any():
            best = int(np.flatnonzero(pool)[np.argmax(b[pool])])
            return float(centers[best, 0]), float(centers[best, 1])
    return None


# ------------------------------------------------------------------------------------ inflation
def inflate(occupancy: OccupancyGrid, radius_m: float = ROBOT_RADIUS_M + INFLATION_MARGIN_M) -> OccupancyGrid:
    """Grow the obstacles and the outer walls by ``radius_m``.

    A cell is blocked when its centre is closer than ``radius_m`` to a solid cell or to the area's
    border, so a robot whose centre stays in free cells keeps at least radius_m − h/√2 from every
    obstacle. Returns an OccupancyGrid of the same cells whose ``solid`` (ny, nx) bool is the
    inflated map; pass it to :func:`plan_path`.
    """
    if not (radius_m >= 0 and math.isfinite(radius_m)):
        raise ValueError(f"inflate: radius_m must be finite and >= 0, got {radius_m}")
    h = occupancy.cell_size_m
    k = math.ceil(radius_m / h) + 1
    d = np.arange(-k, k + 1)
    gap_x = np.maximum(np.abs(d)[None, :] - 0.5, 0.0) * h
    gap_y = np.maximum(np.abs(d)[:, None] - 0.5, 0.0) * h
    structure = np.hypot(gap_x, gap_y) < radius_m  # centre-to-square distance of each offset
    ny, nx = occupancy.shape
    padded = np.ones((ny + 2 * k, nx + 2 * k), dtype=bool)  # the border counts as wall
    padded[k:-k, k:-k] = occupancy.solid
    # scipy.ndimage.binary_dilation(padded, structure)[k:-k, k:-k], exactly: the structure is
    # symmetric and no offset of it reaches past the padding (without scipy.ndimage's import)
    grown = np.zeros((ny, nx), dtype=bool)
    for dj, di in zip(*np.nonzero(structure)):
        grown |= padded[dj : dj + ny, di : di + nx]
    return OccupancyGrid(cell_size_m=h, solid=grown)


def _robot_disks(shape: tuple[int, int], h: float, blocked_xy: np.ndarray, radius_m: float) -> np.ndarray:
    """(ny, nx) bool: cells whose centre lies within radius_m of any of the points (N, 2)."""
    ny, nx = shape
    out = np.zeros(shape, dtype=bool)
    for x, y in blocked_xy:
        i0, i1 = max(0, int((x - radius_m) / h) - 1), min(nx, int((x + radius_m) / h) + 2)
        j0, j1 = max(0, int((y - radius_m) / h) - 1), min(ny, int((y + radius_m) / h) + 2)
        if i0 >= i1 or j0 >= j1:
            continue
        xc = (np.arange(i0, i1) + 0.5) * h
        yc = (np.arange(j0, j1) + 0.5) * h
        out[j0:j1, i0:i1] |= np.hypot(xc[None, :] - x, yc[:, None] - y) < radius_m
    return out


# ---------------------------------------------------------------------------------------- paths
def segment_is_free(
    blocked: np.ndarray, cell_size_m: float, a_xy: Sequence[float] | np.ndarray, b_xy: Sequence[float] | np.ndarray
) -> bool:
    """True when the segment a–b (m) crosses only free cells of ``blocked`` (ny, nx).

    Exact: the segment is cut where it crosses cell edges and the cell of every piece is
    checked. A segment that only touches a blocked cell at a corner point counts as free."""
    a = np.asarray(a_xy, dtype=float).reshape(2)
    b = np.asarray(b_xy, dtype=float).reshape(2)
    return bool(_segment_free(np.ascontiguousarray(blocked, dtype=np.bool_), float(cell_size_m), a, b))


@numba.njit(cache=True)
def _segment_free(blocked: np.ndarray, h: float, a: np.ndarray, b: np.ndarray) -> bool:
    """segment_is_free's kernel: the parameters t in [0, 1] where the segment crosses a cell edge
    (k·h on either axis), sorted and unique; the cell of the midpoint of every piece between two
    of them must be inside the grid and free. The same floating-point steps as the NumPy version
    it replaced, so every answer (and every path planned with it) is the same."""
    d = b - a
    cuts = [0.0, 1.0]
    for axis in range(2):
        if d[axis] != 0.0:
            lo, hi = min(a[axis], b[axis]), max(a[axis], b[axis])
            for k in range(int(np.ceil(lo / h)), int(np.floor(hi / h)) + 1):
                cuts.append((k * h - a[axis]) / d[axis])
    t = np.unique(np.minimum(np.maximum(np.array(cuts), 0.0), 1.0))
    mids = 0.5 * (t[:-1] + t[1:]) if len(t) > 1 else t
    ny, nx = blocked.shape
    ii = np.floor((a[0] + mids * d[0]) / h)
    jj = np.floor((a[1] + mids * d[1]) / h)
    if (ii < 0).any() or (jj < 0).any() or (ii >= nx).any() or (jj >= ny).any():
        return False
    hits = 0
    for k in range(len(mids)):
        hits += blocked[int(jj[k]), int(ii[k])]
    return hits == 0


def _nearest_free(free: np.ndarray, h: float, xy: np.ndarray) -> tuple[int, int] | None:
    """The free cell whose centre is nearest to xy (ties to the lowest row-major index)."""
    cells = np.argwhere(free)
    if len(cells) == 0:
        return None
    centers = (cells[:, ::-1] + 0.5) * h
    k = int(np.argmin(np.sum((centers - xy) ** 2, axis=1)))
    return int(cells[k, 0]), int(cells[k, 1])


def _astar(free: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> list[tuple[int, int]] | None:
    """A* over the 8-connected free cells (diagonals cost √2 and may not cut a blocked corner),
    octile heuristic; returns the cells from start to goal or None."""
    ny, nx = free.shape
    w = nx + 2
    pad = np.zeros((ny + 2, nx + 2), dtype=np.bool_)
    pad[1:-1, 1:-1] = free
    s = (start[0] + 1) * w + start[1] + 1
    g_node = (goal[0] + 1) * w + goal[1] + 1
    nodes = _astar_nodes(pad.ravel(), w, s, g_node)
    if len(nodes) == 0:
        return None
    return [(int(n // w) - 1, int(n % w) - 1) for n in nodes]


@numba.njit(cache=True)
def _octile(n: int, w: int, gj: int, gi: int) -> float:
    j, i = n // w, n % w
    dx, dy = abs(i - gi), abs(j - gj)
    return dx + dy + (_SQRT2 - 2.0) * min(dx, dy)


@numba.njit(cache=True)
def _astar_nodes(ok: np.ndarray, w: int, s: int, g_node: int) -> np.ndarray:
    """_astar's kernel on the padded grid's flat cells ``ok``: the nodes from ``s`` to ``g_node``
    (empty when there is no path). Its heap holds (f, g, node) and pops them in tuple order,
    straight moves are pushed before diagonal ones, as in the pure-Python search it replaced, so
    ties break the same way and the path is the same."""
    gj, gi = g_node // w, g_node % w
    cost = np.full(ok.size, np.inf)
    parent = np.full(ok.size, -1, dtype=np.int64)
    closed = np.zeros(ok.size, dtype=np.bool_)
    cost[s] = 0.0
    straight = (1, -1, w, -w)
    diagonal = ((w + 1, w, 1), (w - 1, w, -1), (-w + 1, -w, 1), (-w - 1, -w, -1))
    heap = [(_octile(s, w, gj, gi), 0.0, s)]
    while len(heap) > 0:
        _, g, n = heapq.heappop(heap)
        if closed[n]:
            continue
        if n == g_node:
            path = [n]
            while parent[n] >= 0:
                n = parent[n]
                path.append(n)
            return np.array(path[::-1], dtype=np.int64)
        closed[n] = True
        for d in straight:
            m = n + d
            if ok[m] and not closed[m] and g + 1.0 < cost[m]:
                cost[m] = g + 1.0
                parent[m] = n
                heapq.heappush(heap, (g + 1.0 + _octile(m, w, gj, gi), g + 1.0, m))
        for d, da, db in diagonal:
            m = n + d
            if ok[m] and ok[n + da] and ok[n + db] and not closed[m] and g + _SQRT2 < cost[m]:
                cost[m] = g + _SQRT2
                parent[m] = n
                heapq.heappush(heap, (g + _SQRT2 + _octile(m, w, gj, gi), g + _SQRT2, m))
    return np.zeros(0, dtype=np.int64)


def _shortcut(blocked: np.ndarray, h: float, points: np.ndarray) -> np.ndarray:
    """Line-of-sight shortcutting: from each kept point jump to the farthest following point in
    sight before the first one that is not."""
    kept = [0]
    anchor = 0
    last = len(points) - 1
    while anchor < last:
        nxt = anchor + 1
        while nxt < last and segment_is_free(blocked, h, points[anchor], points[nxt + 1]):
            nxt += 1
        kept.append(nxt)
        anchor = nxt
    return points[kept]


def plan_path(
    inflated: OccupancyGrid,
    start_xy: Sequence[float] | np.ndarray,
    goal_xy: Sequence[float] | np.ndarray,
    blocked_xy: Sequence[Sequence[float]] | np.ndarray = (),
    blocked_radius_m: float = 2 * ROBOT_RADIUS_M + INFLATION_MARGIN_M,
) -> np.ndarray | None:
    """A collision-free path from start to goal, or None when none exists.

    inflated: the map from :func:`inflate`. blocked_xy: (N, 2) other robots' positions in m;
    cells within ``blocked_radius_m`` of them (centre to centre: two bodies plus the margin) are
    planned around. A start or goal inside the inflation (or another robot's disk) is moved to the
    nearest free cell; then A* runs on the 8-connected grid without corner cutting, and the cell
    path is shortcut to the few waypoints in line of sight of each other.

    Returns (K, 2) waypoints in m, K ≥ 2 (the first the start, exact when it lies in a free
    cell; the last the goal, exact likewise), every segment inside free cells. None means no path
    exists — a normal outcome next to other robots, so it is a value, not an exception. Raises
    ValueError for a start or goal outside the map.
    """
    h = inflated.cell_size_m
    ny, nx = inflated.shape
    start = np.asarray(start_xy, dtype=float).reshape(2)
    goal = np.asarray(goal_xy, dtype=float).reshape(2)
    for name, p in (("start", start), ("goal", goal)):
        if not (np.isfinite(p).all() and 0 <= p[0] <= nx * h and 0 <= p[1] <= ny * h):
            raise ValueError(f"plan_path: {name} {tuple(p)} lies outside the {nx * h} x {ny * h} m map")
    blocked = inflated.solid.copy()
    others = np.asarray(blocked_xy, dtype=float).reshape(-1, 2)
    if len(others):
        blocked |= _robot_disks(blocked.shape, h, others, blocked_radius_m)
    free = ~blocked

    def cell_of(p: np.ndarray) -> tuple[int, int]:
        return min(int(p[1] // h), ny - 1), min(int(p[0] // h), nx - 1)

    ends = []
    for p in (start, goal):
        c = cell_of(p)
        exact = bool(free[c])
        if not exact:
            nearest = _nearest_free(free, h, p)
            if nearest is None:
                return None
            c = nearest
        ends.append((c, exact))
    (s_cell, s_exact), (g_cell, g_exact) = ends
    components = label4(free)  # 4-connected = 8-connected without corner cutting
    if components[s_cell] != components[g_cell]:
        return None
    cells = _astar(free, s_cell, g_cell)
    if cells is None:
        return None
    points = (np.array(cells, dtype=float)[:, ::-1] + 0.5) * h
    if s_exact:
        points[0] = start
    if g_exact:
        points[-1] = goal
    if len(points) == 1:
        points = np.vstack([points, points])
    return _shortcut(blocked, h, points)


# ----------------------------------------------------------------------------------- controller
@dataclass(frozen=True)
class ControllerParams:
    """Gains and limits of the waypoint follower (differential drive)."""

    max_speed_mps: float = MAX_SPEED_MPS
    max_turn_rate_radps: float = 2.5
    heading_gain_per_s: float = 3.0
    turn_in_place_rad: float = 0.5  # beyond this heading error the robot only turns
    waypoint_tolerance_m: float = 0.05  # an intermediate waypoint counts as passed this close
    goal_tolerance_m: float = 0.05
    slowdown_distance_m: float = 0.3  # speed falls linearly to the goal from this distance
    min_speed_mps: float = 0.03  # so the slow-down never stalls short of the goal

    def __post_init__(self):
        for name in (
            "max_speed_mps",
            "max_turn_rate_radps",
            "heading_gain_per_s",
            "turn_in_place_rad",
            "waypoint_tolerance_m",
            "goal_tolerance_m",
            "slowdown_distance_m",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"ControllerParams.{name} must be positive, got {getattr(self, name)}")
        if not 0 <= self.min_speed_mps <= self.max_speed_mps:
            raise ValueError(f"ControllerParams.min_speed_mps must lie in [0, max_speed_mps], got {self.min_speed_mps}")


def _wrap(angle_rad: float) -> float:
    return math.atan2(math.sin(angle_rad), math.cos(angle_rad))


class WaypointController:
    """Follows a waypoint path: turn towards the next waypoint, drive when roughly aligned.

    Stateless: the only memory is the waypoint index the caller passes back in.
    """

    def __init__(self, params: ControllerParams = ControllerParams()):
        self.params = params

    def command(
        self, pose: Sequence[float] | np.ndarray, path: np.ndarray, index: int
    ) -> tuple[float, float, int, bool]:
        """pose: (x_m, y_m, heading_rad); path: (K, 2) waypoints in m; index: the waypoint being
        driven to. Returns (linear_mps, angular_radps, new_index, arrived); at arrival the command
        is (0, 0)."""
        p = self.params
        pts = np.asarray(path, dtype=float).reshape(-1, 2)
        if len(pts) == 0:
            return 0.0, 0.0, 0, True
        x, y, heading = (float(v) for v in pose[:3])
        last = len(pts) - 1
        index = min(max(int(index), 0), last)
        while index < last and math.hypot(pts[index, 0] - x, pts[index, 1] - y) <= p.waypoint_tolerance_m:
            index += 1
        dx, dy = pts[index, 0] - x, pts[index, 1] - y
        distance = math.hypot(dx, dy)
        final = index == last
        if final and distance <= p.goal_tolerance_m:
            return 0.0, 0.0, index, True
        error = _wrap(math.atan2(dy, dx) - heading)
        omega = max(-p.max_turn_rate_radps, min(p.max_turn_rate_radps, p.heading_gain_per_s * error))
        if abs(error) > p.turn_in_place_rad:
            return 0.0, omega, index, False
        v = p.max_speed_mps * math.cos(error)
        if final:
            v = min(v, max(p.min_speed_mps, p.max_speed_mps * distance / p.slowdown_distance_m))
        return v, omega, index, False


# -------------------------------------------------------------------------------------- traffic
@dataclass(frozen=True)
class TrafficParams:
    """How a robot treats the others. sense_distance_m: robots closer than this (centre to
    centre) are planned around; retreat_distance_m: the least distance a yielding robot backs away
    to from the robot it yields to, and retreat_step_m how much farther each replan takes it,
    when that robot's goal is unknown; parked_distance_m: a robot this close to its goal counts as
    parked there."""

    robot_radius_m: float = ROBOT_RADIUS_M
    margin_m: float = INFLATION_MARGIN_M
    sense_distance_m: float = 1.0
    retreat_distance_m: float = 0.8
    retreat_step_m: float = 0.3
    parked_distance_m: float = 0.1

    @property
    def blocked_radius_m(self) -> float:
        """Closest planned approach of two robot centres: two bodies and the margin."""
        return 2 * self.robot_radius_m + self.margin_m


class Manoeuvre(enum.Enum):
    GO = "go"  # follow the path to the goal
    WAIT = "wait"  # hold position: the path is blocked and the blocker gives way
    RETREAT = "retreat"  # follow the path away from the robot this one yields to


@dataclass(frozen=True, eq=False)
class TrafficPlan:
    """manoeuvre; path: (K, 2) waypoints for GO and RETREAT, None for WAIT; yielding_to: the id
    of the robot this one retreats from (RETREAT only)."""

    manoeuvre: Manoeuvre
    path: np.ndarray | None
    yielding_to: int | None = None


def _distance_to_polyline(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Distance (N,) from each point (N, 2) to the polyline (K, 2)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    a, b = path[:-1], path[1:]
    ab = b - a
    length2 = np.maximum(np.sum(ab * ab, axis=1), 1e-18)
    rel = pts[:, None, :] - a[None, :, :]
    t = np.clip(np.sum(rel * ab[None], axis=2) / length2[None], 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.min(np.hypot(*(pts[:, None, :] - closest).transpose(2, 0, 1)), axis=1)


def _retreat_target(
    free: np.ndarray, h: float, start_xy: np.ndarray, wanted: np.ndarray, away_xy: np.ndarray
) -> np.ndarray | None:
    """The first ``wanted`` free cell in breadth-first order (8-connected, no corner cutting)
    from the robot's cell; failing that, the reachable cell farthest from away_xy if it is at
    least a cell farther than the robot is now. None when backing away is impossible."""
    ny, nx = free.shape
    s = (min(int(start_xy[1] // h), ny - 1), min(int(start_xy[0] // h), nx - 1))
    if not free[s]:
        nearest = _nearest_free(free, h, start_xy)
        if nearest is None:
            return None
        s = nearest
    ok = free.tolist()
    want = (wanted & free).tolist()
    seen = np.zeros(free.shape, dtype=bool).tolist()
    seen[s[0]][s[1]] = True
    queue = deque([s])
    order = []
    while queue:
        j, i = queue.popleft()
        if want[j][i]:
            return np.array([(i + 0.5) * h, (j + 0.5) * h])
        order.append((j, i))
        for dj, di in ((0, 1), (1, 0), (0, -1), (-1, 0), (1, 1), (1, -1), (-1, -1), (-1, 1)):
            j2, i2 = j + dj, i + di
            if not (0 <= j2 < ny and 0 <= i2 < nx) or seen[j2][i2] or not ok[j2][i2]:
                continue
            if dj and di and not (ok[j + dj][i] and ok[j][i + di]):
                continue
            seen[j2][i2] = True
            queue.append((j2, i2))
    reach = (np.array(order, dtype=float)[:, ::-1] + 0.5) * h
    d = np.hypot(reach[:, 0] - away_xy[0], reach[:, 1] - away_xy[1])
    k = int(np.argmax(d))
    if d[k] < float(np.hypot(*(start_xy - away_xy))) + h:
        return None
    return reach[k]


def plan_among_robots(
    inflated: OccupancyGrid,
    robot_id: int,
    start_xy: Sequence[float] | np.ndarray,
    goal_xy: Sequence[float] | np.ndarray,
    other_ids: Sequence[int],
    other_xy: Sequence[Sequence[float]] | np.ndarray,
    other_goals_xy: Sequence[Sequence[float]] | np.ndarray | None = None,
    params: TrafficParams = TrafficParams(),
) -> TrafficPlan:
    """Plan to the goal around the other robots, with the yield rule that prevents deadlock.

    other_ids: (N,) ids of the other robots; other_xy: (N, 2) their positions in m;
    other_goals_xy: (N, 2) their goals (as shared in their state), or None if unknown. Called at
    the planning rate (e.g. every 0.5 s while another robot is within sense distance):

    1. Plan around every robot within ``sense_distance_m`` (disks of ``blocked_radius_m``).
       A path → GO, unless a lower-id robot stands on the goal (then as in 3, that robot being a
       blocker); a goal under a higher-id robot is approached to the nearest free cell.
    2. No path even on the empty map → WAIT (the goal is unreachable; nothing to yield about).
    3. Otherwise robots block the way. The blockers are the nearby robots lying on the path this
       robot would take on the empty map (all nearby robots if none does). If every blocker has
       a higher id, this robot has right of way: WAIT. Otherwise it yields to the nearest
       lower-id blocker (ties to the lower id) and RETREATs to the first free cell, breadth-first
       from where it stands, that is off that robot's way: clear of its empty-map path to its
       goal when the goal is known, else ``retreat_distance_m`` from it and ``retreat_step_m``
       farther than now, so a yielding robot keeps backing off, corridor or not, for as long as
       it is in the way.

    0. (Before all this, when the goals are known.) A robot parked at its goal
       (``parked_distance_m``) that stands on the empty-map path of a nearby robot still
       travelling RETREATs off that robot's way, whatever the ids; it returns to its goal once
       the way is clear.

    Of two robots blocking each other exactly one, the higher id, gives way, so they never wait on
    each other; a parked robot gives way to a travelling one. A robot that cannot back off at all
    (a dead end) WAITs.
    """
    start = np.asarray(start_xy, dtype=float).reshape(2)
    ids = [int(k) for k in other_ids]
    xy = np.asarray(other_xy, dtype=float).reshape(-1, 2)
    if len(ids) != len(xy):
        raise ValueError(f"plan_among_robots: {len(ids)} ids for {len(xy)} positions")
    goals = None if other_goals_xy is None else np.asarray(other_goals_xy, dtype=float).reshape(-1, 2)
    if goals is not None and len(goals) != len(xy):
        raise ValueError(f"plan_among_robots: {len(goals)} goals for {len(xy)} positions")
    near = [k for k in range(len(ids)) if float(np.hypot(*(xy[k] - start))) < params.sense_distance_m]
    near_xy = xy[near]
    radius = params.blocked_radius_m
    goal = np.asarray(goal_xy, dtype=float).reshape(2)
    taken = [k for k in near if float(np.hypot(*(xy[k] - goal))) < radius]
    path = plan_path(inflated, start, goal, near_xy, radius)
    parked = float(np.hypot(*(start - goal))) < params.parked_distance_m
    if parked and goals is not None and path is not None:
        # a robot at its goal steps off the way of any nearby robot still travelling
        travelling = [k for k in near if float(np.hypot(*(xy[k] - goals[k]))) >= params.parked_distance_m]
        in_way_of = [
            k
            for k in travelling
            if (way := plan_path(inflated, xy[k], goals[k])) is not None
            and _distance_to_polyline(start[None], way)[0] < _clearance_m(params, inflated)
        ]
        if in_way_of:
            k = min(in_way_of, key=lambda k: (float(np.hypot(*(xy[k] - start))), ids[k]))
            return _retreat(inflated, start, near_xy, k, ids, xy, goals, params)
    if path is not None and not any(ids[k] < robot_id for k in taken):
        return TrafficPlan(Manoeuvre.GO, path)
    empty = plan_path(inflated, start, goal)
    if empty is None or not near:
        return TrafficPlan(Manoeuvre.WAIT, None)
    on_way = _distance_to_polyline(near_xy, empty) < _clearance_m(params, inflated)
    blockers = sorted(set(taken) | {k for k, hit in zip(near, on_way) if hit}) or near
    priority = [k for k in blockers if ids[k] < robot_id]
    if not priority:
        return TrafficPlan(Manoeuvre.WAIT, None)
    yield_to = min(priority, key=lambda k: (float(np.hypot(*(xy[k] - start))), ids[k]))
    return _retreat(inflated, start, near_xy, yield_to, ids, xy, goals, params)


def _clearance_m(params: TrafficParams, inflated: OccupancyGrid) -> float:
    """How far a robot must stand from another's path to be out of its way: the planning disk
    plus two cells, one for the disk's cell quantization, one for stopping within the
    controller's tolerance short of a target."""
    return params.blocked_radius_m + 2 * inflated.cell_size_m


def _retreat(
    inflated: OccupancyGrid,
    start: np.ndarray,
    near_xy: np.ndarray,
    yield_to: int,
    ids: list[int],
    xy: np.ndarray,
    goals: np.ndarray | None,
    params: TrafficParams,
) -> TrafficPlan:
    """RETREAT off the way of robot ``yield_to`` (an index into ids/xy/goals), or WAIT if impossible."""
    radius = params.blocked_radius_m
    away = xy[yield_to]

    h = inflated.cell_size_m
    ny, nx = inflated.shape
    free = ~(inflated.solid | _robot_disks(inflated.shape, h, near_xy, radius))
    jj, ii = np.mgrid[0:ny, 0:nx]
    centers = np.stack([(ii.ravel() + 0.5) * h, (jj.ravel() + 0.5) * h], axis=1)
    from_away = np.hypot(centers[:, 0] - away[0], centers[:, 1] - away[1])
    their_way = None
    if goals is not None:
        their_way = plan_path(inflated, away, goals[yield_to])
    if their_way is not None:
        clear_m = _clearance_m(params, inflated)
        wanted = (_distance_to_polyline(centers, their_way) >= clear_m) & (from_away >= clear_m)
    else:
        here = float(np.hypot(*(start - away)))
        wanted = from_away >= max(params.retreat_distance_m, here + params.retreat_step_m)
    target = _retreat_target(free, h, start, wanted.reshape(ny, nx), away)
    if target is None:
        return TrafficPlan(Manoeuvre.WAIT, None)
    retreat = plan_path(inflated, start, target, near_xy, radius)
    if retreat is None:
        return TrafficPlan(Manoeuvre.WAIT, None)
    return TrafficPlan(Manoeuvre.RETREAT, retreat, ids[yield_to])
