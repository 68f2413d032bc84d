"""Surge-cast (swarm/methods/surge_cast.py, docs/baseline-surge-cast.md): the state machine on
scripted gas and a constant wind (explore → surge upwind → cast to alternating sides with growing
amplitude → a second track from the tip → park, or → explore), surge goals that never lie in a
wall, recruitment to a peer's hit, the team's declaration only when every live robot has
converged, and short wind_tunnel missions (determinism, one localization)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from swarm.grids import BeliefGrid, OccupancyGrid, PredictionTable
from swarm.methods.surge_cast import CAST, EXPLORE, PARK, RECRUITED, SURGE, SurgeCast
from swarm.params import RobotParams, SurgeCastParams
from swarm.planner import segment_is_free
from swarm.robot import DECLARED, Observation, Robot
from swarm.sensor import SensorParams
from swarm.wire import MeasurementsMessage, StateMessage

# an 8 m × 6 m room of 0.05 m cells; a wall at x 6.0–6.3 m from the south side up to y = 3.5 m
SOLID = np.zeros((120, 160), dtype=bool)
SOLID[:70, 120:126] = True
OCC = OccupancyGrid(cell_size_m=0.05, solid=SOLID)
GRID = BeliefGrid(cell_size_m=0.5, free=np.ones((12, 16), dtype=bool))
TABLE = PredictionTable(cell_size_m=0.5, shape=(12, 16), values=np.zeros((192, 192), dtype=np.float32))
WEST = np.array([-0.5, 0.0])  # the wind blows west: upwind is +x
DT = 0.2


def toy_robot(robot_id: int = 0, team=(0,), **surge) -> SurgeCast:
    """A surge-cast robot's method (its robot: ``.robot``)."""
    params = RobotParams(surge=SurgeCastParams(**surge))
    sensor = SensorParams(calibrated=True)  # reads the true ppm: a hit is > 0.7 ppm (swarm/detection.py)
    rng = np.random.default_rng(np.random.SeedSequence(7, spawn_key=(4, robot_id)))
    robot = Robot(
        robot_id,
        tuple(team),
        params,
        GRID,
        OCC,
        TABLE,
        sensor,
        np.random.default_rng(robot_id),
        method="surge-cast",
        wind_rng=rng,
    )
    assert isinstance(robot.method, SurgeCast)
    return robot.method


class Flight:
    """One robot stepped through a scripted world: gas(t, xy) in ppm, a constant wind, unicycle
    motion from its commands; ``log`` holds (t, state, goal) after every step."""

    def __init__(self, robot: SurgeCast, xy, gas, wind=WEST):
        self.robot, self.gas, self.wind = robot, gas, np.asarray(wind, dtype=float)
        self.pose = np.array([xy[0], xy[1], 0.0])
        self.t = 0.0
        self.log: list[tuple[float, str, np.ndarray | None]] = []
        self.inbox: list = []
        self.alive: frozenset[int] | None = None

    def step(self) -> None:
        self.t = round(self.t + DT, 9)
        ts = np.array([self.t - DT / 2, self.t])
        xy = np.tile(self.pose[:2], (2, 1))
        c = np.array([self.gas(t, self.pose[:2]) for t in ts])
        obs = Observation(self.t, self.pose.copy(), ts, xy, c, np.tile(self.wind, (2, 1)))
        out = self.robot.robot.step(obs, self.inbox, alive=self.alive)
        self.inbox = []
        v, w = out.command
        x, y, th = self.pose
        self.pose = np.array([x + v * math.cos(th) * DT, y + v * math.sin(th) * DT, th + w * DT])
        goal = None if self.robot.robot.goal is None else self.robot.robot.goal.copy()
        self.log.append((self.t, self.robot.state, goal))

    def until(self, done, t_max: float) -> None:
        while not done() and self.t < t_max:
            self.step()


def states(robot: SurgeCast) -> list[str]:
    """The robot's states in order, repeats (a surge extended) merged."""
    out: list[str] = []
    for _, s in robot.transitions:
        if not out or out[-1] != s:
            out.append(s)
    return out


def cast_goals(flight: Flight) -> list[np.ndarray]:
    """The goals of the first cast's legs, in order."""
    goals: list[np.ndarray] = []
    started = False
    for _, state, goal in flight.log:
        if state == CAST:
            started = True
            if goal is not None and (not goals or np.hypot(*(goal - goals[-1])) > 1e-9):
                goals.append(goal)
        elif started:
            break
    return goals


# ------------------------------------------------------------------------------ state machine
def test_explore_surge_cast_then_explore_when_the_tip_has_no_gas():
    """Gas for a while wherever the robot is: it surges upwind; gas gone, it casts crosswind to
    alternating sides, each leg wider; back at the tip there is no gas, so a second cast fails
    without a hit and the robot explores again."""
    robot = toy_robot()
    fl = Flight(robot, (1.0, 3.0), lambda t, xy: 5.0 if 6.0 <= t < 14.0 else 0.0)
    fl.until(lambda: robot.state == SURGE, 10.0)
    assert robot.state == SURGE
    start = fl.pose[:2].copy()
    goal = robot.robot.goal
    assert goal is not None and goal[0] - start[0] == pytest.approx(1.0, abs=0.06) and abs(goal[1] - start[1]) < 0.06
    fl.until(lambda: robot.state == CAST, 30.0)
    # lost: lost_s after the last hit (the last reading in gas is at t = 13)
    assert 13.0 + 3.0 <= fl.t <= 13.0 + 3.0 + 1.0
    center = robot._cast_center.copy()  # where the robot noticed the loss
    cross = robot._cast_cross.copy()  # crosswind of the robot's own (noisy) wind estimate: ≈ +y
    assert cross[1] > 0.99
    assert np.hypot(*(center - fl.pose[:2])) < 0.06  # (the robot moved on for one step)
    fl.until(lambda: robot.state == EXPLORE, 200.0)
    assert states(robot) == [EXPLORE, SURGE, CAST, RECRUITED, CAST, EXPLORE]
    p = robot.params.surge
    legs = cast_goals(fl)
    assert len(legs) == p.n_casts
    for k, leg in enumerate(legs):
        off = float((leg - center) @ cross)
        assert np.allclose(leg, center + off * cross, atol=1e-6)  # crosswind of the point of loss
        assert math.copysign(1.0, off) == (1.0 if k % 2 == 0 else -1.0)  # left of upwind first, then across
        assert abs(off) == pytest.approx(p.cast_m * p.cast_growth**k, abs=0.03)  # each leg wider
    assert robot.candidate is None


def test_a_tip_two_tracks_agree_on_becomes_the_candidate_and_a_lone_robot_declares_it():
    """A plume that ends at x = 3 m (gas west of it): the robot surges up to the end, casts,
    goes back to the tip, tracks again to the same end, parks there and, alone, declares."""
    robot = toy_robot()
    fl = Flight(robot, (1.0, 3.0), lambda t, xy: 5.0 if xy[0] < 3.0 else 0.0)
    fl.until(lambda: robot.phase == DECLARED, 300.0)
    # back at the tip it may cast a leg before its next reading calls the hit that sends it upwind
    assert states(robot)[:4] == [EXPLORE, SURGE, CAST, RECRUITED] and SURGE in states(robot)[4:]
    assert PARK in states(robot) and robot.candidate_own
    assert robot.declared_xy is not None
    assert abs(robot.declared_xy[0] - 3.0) < 0.35
    xy, declared = robot.estimate()
    assert declared and np.array_equal(xy, robot.declared_xy)


def test_calm_air_gives_no_surge():
    robot = toy_robot()
    fl = Flight(robot, (1.0, 3.0), lambda t, xy: 5.0, wind=(0.01, 0.0))  # below min_wind_mps
    fl.until(lambda: False, 20.0)
    assert robot.upwind() is None and SURGE not in states(robot)


# ---------------------------------------------------------------------------------- walls
def test_surge_goals_never_lie_in_a_wall():
    robot = toy_robot()
    inflated = robot.robot.inflated
    rng = np.random.default_rng(3)
    checked = 0
    while checked < 300:
        xy = rng.uniform([0.1, 0.1], [7.9, 5.9])
        if not robot.is_free(xy):
            continue
        a = rng.uniform(-math.pi, math.pi)
        goal, free_m = robot.ray(xy, np.array([math.cos(a), math.sin(a)]), robot.params.surge.surge_m)
        assert robot.is_free(goal) and free_m <= robot.params.surge.surge_m + 1e-9
        assert segment_is_free(inflated.solid, inflated.cell_size_m, xy, goal)
        checked += 1


def test_a_surge_into_the_wall_stops_before_it_and_a_corner_ends_the_track():
    # just west of the wall, the wind out of it: the goal is the last free point on the way
    # (explore_m tiny: the robot stays put until its detector has the readings for a hit)
    robot = toy_robot(explore_m=0.01)
    fl = Flight(robot, (5.5, 1.5), lambda t, xy: 5.0)
    fl.until(lambda: robot.state == SURGE, 10.0)
    goal = robot.robot.goal
    assert goal is not None and robot.is_free(goal)
    assert 5.5 < goal[0] < 6.0 - robot.robot.radius_m and abs(goal[1] - fl.pose[1]) < 0.05
    assert fl.pose[0] + robot.params.surge.surge_m > 6.0  # the line met the wall
    # in the corner the wall makes with the south side, the wind out of the corner: blocked
    # upwind (and 30° and 60° either side) while in gas ends the track at once
    robot = toy_robot(recheck=False, explore_m=0.01)
    fl = Flight(robot, (5.82, 0.18), lambda t, xy: 5.0, wind=(-0.5, 0.5))
    fl.until(lambda: robot.state == PARK, 10.0)
    assert robot.state == PARK and SURGE not in states(robot)
    assert robot.candidate is not None and np.hypot(*(robot.candidate - [5.82, 0.18])) < 0.1


def test_a_hit_during_a_cast_sends_the_robot_back_to_surge_upwind():
    """Scripted: gas, then none (the robot casts), then gas again while it casts: the next hit
    ends the cast at once and the robot surges upwind from where it is."""
    robot = toy_robot()
    back_s: list[float] = []

    def gas(t, xy):
        if 6.0 <= t < 10.0:
            return 5.0
        if robot.state == CAST and not back_s:
            back_s.append(t)  # the first reading in the cast: gas again
        return 5.0 if back_s and t >= back_s[0] else 0.0

    fl = Flight(robot, (1.0, 3.0), gas)
    fl.until(lambda: robot.state == CAST, 30.0)
    assert robot.state == CAST and states(robot) == [EXPLORE, SURGE, CAST]
    fl.until(lambda: robot.state != CAST, fl.t + 5.0)
    # the detector needs its readings to call the new hit; well within a leg, the robot surges
    assert robot.state == SURGE, states(robot)
    assert states(robot) == [EXPLORE, SURGE, CAST, SURGE]
    t_surge, _ = robot.transitions[-1]
    assert t_surge - back_s[0] < 2.0
    goal = robot.robot.goal
    assert goal is not None and goal[0] - fl.pose[0] > 0.5  # upwind (+x), about surge_m ahead
    assert abs(goal[1] - fl.pose[1]) < 0.1


# ------------------------------------------------------------------------------------- team
def peer_state(sender: int, t: float, xy, goal=None, status: str = "searching", seq: int = 1) -> StateMessage:
    pose = np.array([xy[0], xy[1], 0.0])
    g = np.asarray(xy if goal is None else goal, dtype=float)
    return StateMessage(sender, seq, t, 0, pose, g, status)


def test_an_exploring_robot_is_recruited_to_the_latest_peer_hit():
    robot = toy_robot(0, team=(0, 1))
    fl = Flight(robot, (1.0, 1.0), lambda t, xy: 0.0)
    fl.until(lambda: False, 3.0)
    assert robot.state == EXPLORE
    positions = np.array([[2.0, 4.0], [2.5, 4.2], [2.6, 4.3]])
    fl.inbox = [MeasurementsMessage(1, 5, fl.t, 1, positions, np.array([1.0, 1.0, 0.0]))]
    fl.step()
    assert robot.state == RECRUITED
    assert np.allclose(robot.robot.goal, [2.5, 4.2])  # the latest hit of the batch, not its miss
    fl.until(lambda: robot.state != RECRUITED, 60.0)
    assert robot.state == CAST and np.hypot(*(fl.pose[:2] - [2.5, 4.2])) < 0.2  # it got there, and casts


def parked_robot(team=(0, 1, 2)) -> Flight:
    """Robot 0 parked on its candidate near x = 3 m (the plume of the test above)."""
    robot = toy_robot(0, team=team)
    fl = Flight(robot, (1.0, 3.0), lambda t, xy: 5.0 if xy[0] < 3.0 else 0.0)
    fl.until(lambda: robot.state == PARK, 300.0)
    assert robot.state == PARK and robot.candidate is not None
    return fl


def fly_with_peers(fl: Flight, peers: dict[int, tuple], t_s: float) -> None:
    """Step ``fl`` for t_s, with each peer publishing (pose, goal[, status]) every 0.5 s."""
    end = fl.t + t_s
    while fl.t < end and fl.robot.phase != DECLARED:
        if round(fl.t / 0.5, 6) % 1 == 0:
            seq = round(fl.t * 10)  # increasing across calls: a robot keeps a peer's newest state
            fl.inbox = [peer_state(r, fl.t, *spec, seq=seq) for r, spec in peers.items()]
        fl.step()


def test_the_team_declares_only_when_every_live_robot_has_converged():
    fl = parked_robot()
    c = fl.robot.candidate
    assert c is not None
    # one peer beside the candidate, one far away: no declaration, however long
    fly_with_peers(fl, {1: (c + [0.2, 0.1], c + [0.2, 0.1]), 2: ((1.0, 1.0), (1.2, 1.0))}, 60.0)
    assert fl.robot.phase != DECLARED
    # both beside it: after hold_s the robot declares the centroid of the goals
    t0 = fl.t
    near = {1: (c + [0.2, 0.1], c + [0.2, 0.1]), 2: (c - [0.1, 0.2], c - [0.1, 0.2])}
    fly_with_peers(fl, near, 30.0)
    assert fl.robot.phase == DECLARED
    assert fl.t - t0 >= fl.robot.params.surge.hold_s
    expected = np.mean([fl.robot.candidate, c + [0.2, 0.1], c - [0.1, 0.2]], axis=0)
    assert np.allclose(fl.robot.declared_xy, expected, atol=1e-9)


def test_a_dead_peer_does_not_block_and_a_peer_declaration_is_followed():
    fl = parked_robot()
    c = fl.robot.candidate
    assert c is not None
    fl.alive = frozenset({0, 1})  # robot 2 is gone (the swarm's liveliness)
    fly_with_peers(fl, {1: (c + [0.1, 0.0], c + [0.1, 0.0]), 2: ((1.0, 1.0), (1.0, 1.0))}, 30.0)
    assert fl.robot.phase == DECLARED
    fl = parked_robot()
    fly_with_peers(fl, {1: ((5.0, 5.0), (5.2, 5.1), "declared"), 2: ((1.0, 1.0), (1.0, 1.0))}, 2.0)
    assert fl.robot.phase == DECLARED and np.allclose(fl.robot.declared_xy, [5.2, 5.1])


def test_a_robot_without_gas_joins_the_parked_peers_after_the_timeout():
    robot = toy_robot(0, team=(0, 1), explore_timeout_s=20.0, recruit=False)
    fl = Flight(robot, (1.0, 1.0), lambda t, xy: 0.0)
    fly_with_peers(fl, {1: ((5.0, 5.0), (5.0, 5.0))}, 30.0)  # a peer parked on its candidate
    assert robot.state == PARK and not robot.candidate_own
    assert robot.candidate is not None and np.allclose(robot.candidate, [5.0, 5.0])


def test_params_are_checked():
    with pytest.raises(ValueError, match="surge_m"):
        SurgeCastParams(surge_m=0.0)
    with pytest.raises(ValueError, match="n_casts"):
        SurgeCastParams(n_casts=0)
    with pytest.raises(ValueError, match="cast_growth"):
        SurgeCastParams(cast_growth=0.5)
    with pytest.raises(ValueError, match="recheck"):
        replace(SurgeCastParams(), recheck=1)


# ----------------------------------------------------------------------------------- missions
WIND_TUNNEL_SEED = 3  # a dev seed (0–9) where the calibrated team localizes


@pytest.mark.slow
def test_same_seed_same_record(wind_cache_dir):
    from tools.batch import run_mission
    from tools.mission import MissionConfig

    config = MissionConfig(map="wind_tunnel", seed=0, method="surge-cast", sensors="uncalibrated", max_time_s=40.0)
    a, ma = run_mission(config, cache_dir=wind_cache_dir)
    b, mb = run_mission(config, cache_dir=wind_cache_dir)
    strip = ("wall_s", "loop_wall_s")
    assert {k: v for k, v in a.items() if k not in strip} == {k: v for k, v in b.items() if k not in strip}
    assert [r.method.transitions for r in ma.robots] == [r.method.transitions for r in mb.robots]
    assert a["team_path_m"] > 0 and any(len(r.method.transitions) > 1 for r in ma.robots)


@pytest.mark.slow
def test_a_calibrated_wind_tunnel_mission_localizes(wind_cache_dir):
    from tools.batch import run_mission
    from tools.mission import MissionConfig

    config = MissionConfig(
        map="wind_tunnel", seed=WIND_TUNNEL_SEED, method="surge-cast", sensors="calibrated", max_time_s=400.0
    )
    record, mission = run_mission(config, cache_dir=wind_cache_dir)
    assert record["declared"] and record["success"], record["error_m"]
    assert all(r.phase == DECLARED for r in mission.robots)
