"""The bumper (swarm/robot.py, ``Robot._bumper``): a robot whose map lacks an obstacle the world has
stalls against it, learns it from its own odometry, replans and gets on; a stall against a peer
teaches nothing; ``bump_stall_steps`` 0 turns it off. The robot flies a test method that only goes
to one goal (the method is irrelevant to motion), in the world's own kinematics."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from knowledge.build import belief_grid
from swarm import methods
from swarm.grids import OccupancyGrid, PredictionTable
from swarm.methods.base import Method
from swarm.params import RobotParams
from swarm.robot import Observation, Robot
from swarm.sensor import SensorParams
from swarm.wire import StateMessage
from world.geometry import rasterize
from world.kinematics import BodyParams, move_robots
from world.maps import MapSpec, parse_map

DT = 0.2  # the batch runtime's control period
BODY = BodyParams()
K = RobotParams().bump_stall_steps


def spec(width_m: float, height_m: float, obstacles=()) -> MapSpec:
    return parse_map(
        {
            "schema_version": 1,
            "name": "bump",
            "area": {"width_m": width_m, "height_m": height_m, "cell_size_m": 0.05},
            "obstacles": [dict(zip(("x_min_m", "y_min_m", "x_max_m", "y_max_m"), ob)) for ob in obstacles],
            "inlets": [{"wall": "west", "start_m": 0.0, "end_m": height_m, "speed_mps": 0.5}],
            "outlets": [{"wall": "east", "start_m": 0.0, "end_m": height_m}],
            "source_region": {"x_min_m": width_m - 0.5, "y_min_m": 0.1, "x_max_m": width_m - 0.1, "y_max_m": 0.5},
            "start_region": {"x_min_m": 0.1, "y_min_m": 0.1, "x_max_m": 0.5, "y_max_m": 0.5},
        }
    )


# the room as the robots know it, and the truth: the same room with a table in the way
ROOM = spec(4.0, 2.0)
TABLE_RECT = (1.8, 0.6, 2.2, 1.4)
TRUTH = spec(4.0, 2.0, [TABLE_RECT])
# a corridor the truth closes with a wall from side to side: no way through
CORRIDOR = spec(3.0, 0.6)
CLOSED = spec(3.0, 0.6, [(1.5, 0.0, 1.6, 0.6)])


class GoTo(Method):
    """Goes to ``robot.test_goal`` once; ``arrived`` is what ``drive`` said at the last step."""

    name = "test-go-to"
    label = "Go to one goal (a test's method)"
    short = "GT"

    def __init__(self, robot, wind_rng=None):
        super().__init__(robot, wind_rng)
        self.arrived = False
        self._started = False

    def take(self, t_s, pos, value):
        pass

    def receive(self, msg):
        return True

    def advance(self, obs, rejoined):
        robot = self.robot
        if not self._started:
            self._started = True
            robot.go_to(obs.pose, robot.test_goal)  # type: ignore[attr-defined]
        command, self.arrived = robot.drive(obs)
        return command, []

    def final_belief(self):
        n = self.robot.grid.n_candidates
        return np.full(n, -math.log(n))


@pytest.fixture(autouse=True)
def go_to_method():
    methods.register(GoTo)
    yield
    methods.unregister(GoTo.name)


def make_robot(model: MapSpec, goal, robot_id: int = 0, team=(0,), **params) -> Robot:
    grid = belief_grid(model, 0.2)
    occupancy = OccupancyGrid(cell_size_m=model.cell_size_m, solid=rasterize(model).solid)
    table = PredictionTable(cell_size_m=0.2, shape=grid.shape, values=np.zeros((grid.free.size, grid.n_candidates)))
    robot = Robot(
        robot_id,
        tuple(team),
        RobotParams(**params),
        grid,
        occupancy,
        table,
        SensorParams(calibrated=True),
        np.random.default_rng(0),
        method=GoTo.name,
        radius_m=BODY.radius_m,
    )
    robot.test_goal = np.asarray(goal, dtype=float)  # type: ignore[attr-defined]
    return robot


@dataclass
class Flight:
    """What a flight saw: per step, the command and whether the position stayed put."""

    t_s: float = 0.0
    poses: list[np.ndarray] = field(default_factory=list)
    stalled: list[bool] = field(default_factory=list)  # v > 0 commanded and no motion
    bumps: list[int] = field(default_factory=list)  # robot.bumps after each step

    def longest_stall(self, after: int = 0) -> int:
        run = best = 0
        for s in self.stalled[after:]:
            run = run + 1 if s else 0
            best = max(best, run)
        return best


def fly(robot: Robot, truth: MapSpec, start, budget_s: float, others=(), inbox=lambda t: []) -> Flight:
    """Step the robot in the truth's kinematics (``others``: poses of standing robots) until its
    method says it arrived or the budget is spent."""
    poses = np.array([start, *others], dtype=float).reshape(-1, 3)
    standing = np.zeros((len(poses) - 1, 2))
    flight = Flight()
    t = 0.0
    while t < budget_s:
        obs = Observation(
            t_s=t,
            pose=poses[0].copy(),
            sample_t_s=np.zeros(0),
            positions_m=np.zeros((0, 2)),
            concentration_ppm=np.zeros(0),
        )
        out = robot.step(obs, inbox(t))
        flight.bumps.append(robot.bumps)
        if robot.method.arrived:  # type: ignore[attr-defined]
            break
        before = poses[0, :2].copy()
        poses = move_robots(truth, poses, np.vstack([out.command, standing]), DT, BODY).poses
        flight.stalled.append(bool(out.command[0] > 0 and math.hypot(*(poses[0, :2] - before)) < 1e-4))
        flight.poses.append(poses[0].copy())
        t += DT
    flight.t_s = t
    return flight


def first_bump(flight: Flight) -> int:
    return next(k for k, b in enumerate(flight.bumps) if b >= 1)


def test_a_robot_learns_a_table_its_map_lacks_and_drives_round_it():
    robot = make_robot(ROOM, (3.4, 1.0))
    known = robot.occupancy.solid.copy()
    flight = fly(robot, TRUTH, (0.6, 1.0, 0.0), budget_s=120.0)
    # it arrived, well before the budget (the straight trip is 10 s; each bump costs K periods)
    assert robot.method.arrived and flight.t_s < 60.0, (flight.t_s, robot.bumps)
    assert math.hypot(*(flight.poses[-1][:2] - (3.4, 1.0))) < 0.1
    assert robot.bumps >= 1
    # after its first bump it never pushes for more than K periods in a row (each stall is a bump)
    assert flight.longest_stall(after=first_bump(flight)) <= K
    # what it learned lies on the table, or next to it (a stall while grazing a face puts the
    # contact point, ahead along the heading, up to a body radius off it), and its map only grew
    learned = robot.occupancy.solid & ~known
    assert learned.any() and not (known & ~robot.occupancy.solid).any()
    h = ROOM.cell_size_m
    off = BODY.radius_m + h
    x0, y0, x1, y1 = TABLE_RECT
    for j, i in np.argwhere(learned):
        x, y = (i + 0.5) * h, (j + 0.5) * h
        assert x0 - off <= x <= x1 + off and y0 - off <= y <= y1 + off, (x, y)
    assert robot.inflated.solid[learned].all()


def test_the_map_it_learns_on_is_its_own():
    a = make_robot(ROOM, (3.4, 1.0))
    b = Robot(
        1,
        (0, 1),
        RobotParams(),
        a.grid,
        a.occupancy,  # the same map object, as the build hands every robot the knowledge's
        a.table,
        SensorParams(calibrated=True),
        np.random.default_rng(1),
        method=GoTo.name,
        radius_m=BODY.radius_m,
    )
    shared = a.occupancy.solid.copy()
    fly(a, TRUTH, (0.6, 1.0, 0.0), budget_s=60.0)
    assert a.bumps >= 1
    assert np.array_equal(b.occupancy.solid, shared) and not b.inflated.solid[a.occupancy.solid & ~shared].all()


def test_a_goal_inside_the_learned_obstacle_is_given_up():
    # the goal lies just behind the table's west face, where the first bump's cells are
    robot = make_robot(ROOM, (1.85, 1.0))
    flight = fly(robot, TRUTH, (0.6, 1.0, 0.0), budget_s=60.0)
    assert robot.bumps == 1 and robot.method.arrived, (robot.bumps, flight.t_s)
    assert flight.longest_stall() == K  # the bump's own K periods, then it stopped
    assert flight.t_s < 10.0


def test_a_wall_across_the_corridor_ends_the_trip():
    # no way round: the robot learns the wall bump by bump until no path is left, then gives up
    robot = make_robot(CORRIDOR, (2.6, 0.3))
    flight = fly(robot, CLOSED, (0.4, 0.3, 0.0), budget_s=120.0)
    assert robot.method.arrived and robot.bumps >= 1, (robot.bumps, flight.t_s)
    assert flight.poses[-1][0] < 1.5  # still on its side of the wall
    assert flight.longest_stall(after=first_bump(flight)) <= K
    assert flight.t_s < 60.0


def peer_state(pose, t_s: float = 0.0) -> StateMessage:
    return StateMessage(1, 1 + int(t_s / DT), t_s, 0, np.asarray(pose, dtype=float), np.full(2, np.nan), "searching")


def test_a_stall_against_a_peer_learns_nothing():
    # a peer stands in the way on an empty map; its state messages say where it is
    peer = (1.5, 1.0, math.pi)
    robot = make_robot(ROOM, (3.4, 1.0), team=(0, 1))
    known = robot.occupancy.solid.copy()
    flight = fly(robot, ROOM, (0.6, 1.0, 0.0), budget_s=20.0, others=[peer], inbox=lambda t: [peer_state(peer, t)])
    assert flight.longest_stall() > 2 * K  # it did push against the peer (no traffic rule here)
    assert robot.bumps == 0 and np.array_equal(robot.occupancy.solid, known)
    # the same peer, its last known pose a little stale (it came from 0.3 m west of the contact
    # point's side): still within reach, still no obstacle
    stale = (1.45, 1.25, 0.0)
    robot = make_robot(ROOM, (3.4, 1.0), team=(0, 1))
    fly(robot, ROOM, (0.6, 1.0, 0.0), budget_s=20.0, others=[peer], inbox=lambda t: [peer_state(stale, t)])
    assert robot.bumps == 0


def test_a_peer_out_of_reach_does_not_excuse_an_obstacle():
    far = (3.5, 0.3, 0.0)  # a peer across the room: the table is still learned
    robot = make_robot(ROOM, (3.4, 1.0), team=(0, 1))
    assert math.hypot(far[0] - 1.85, far[1] - 1.0) > robot.bump_reach_m()
    flight = fly(robot, TRUTH, (0.6, 1.0, 0.0), budget_s=120.0, others=[far], inbox=lambda t: [peer_state(far, t)])
    assert robot.bumps >= 1 and robot.method.arrived, (robot.bumps, flight.t_s)


def test_bump_stall_steps_zero_turns_the_bumper_off():
    robot = make_robot(ROOM, (3.4, 1.0), bump_stall_steps=0)
    known = robot.occupancy.solid.copy()
    flight = fly(robot, TRUTH, (0.6, 1.0, 0.0), budget_s=30.0)
    # today's behaviour: it pushes against the table to the end of the budget
    assert robot.bumps == 0 and not robot.method.arrived
    assert np.array_equal(robot.occupancy.solid, known)
    assert flight.longest_stall() > 50


@pytest.mark.parametrize("bad", [-1, 1.5, True])
def test_bump_stall_steps_is_a_count(bad):
    with pytest.raises(ValueError, match="bump_stall_steps"):
        RobotParams(bump_stall_steps=bad)


def test_the_same_flight_twice_is_the_same():
    runs = []
    for _ in range(2):
        robot = make_robot(ROOM, (3.4, 1.0))
        flight = fly(robot, TRUTH, (0.6, 1.0, 0.0), budget_s=120.0)
        runs.append((np.array(flight.poses), robot.bumps, robot.occupancy.solid.copy()))
    assert np.array_equal(runs[0][0], runs[1][0]) and runs[0][1] == runs[1][1]
    assert np.array_equal(runs[0][2], runs[1][2])
