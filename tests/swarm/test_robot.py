"""Robot.step scripted without a world: the iteration logic of docs/robot-core.md (share on arrival, decide
when every belief is in or after a timeout, declare), driven by a toy plume and a toy motion model."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from swarm.grids import BeliefGrid, OccupancyGrid, PredictionTable
from swarm.methods.rank import mass_within
from swarm.params import RobotParams
from swarm.robot import DECLARED, MOVING, WAITING, Observation, Robot
from swarm.sensor import SensorParams
from swarm.wire import BeliefMessage, StateMessage, Wire

W, H = 4.0, 2.0
GRID = BeliefGrid(cell_size_m=0.2, free=np.ones((10, 20), dtype=bool))
OCC = OccupancyGrid(cell_size_m=0.05, solid=np.zeros((40, 80), dtype=bool))
SOURCE = 14  # candidate index of the toy source


def toy_table() -> PredictionTable:
    """A plume blowing west from each candidate: exp(−along/2)·exp(−across²/0.1) on 0.1 m cells."""
    ny, nx = 20, 40
    xs, ys = np.meshgrid((np.arange(nx) + 0.5) * 0.1, (np.arange(ny) + 0.5) * 0.1)
    c = GRID.centers_m()
    along = c[None, None, :, 0] - xs[..., None]
    across = ys[..., None] - c[None, None, :, 1]
    values = np.where(along >= 0, np.exp(-along / 2.0) * np.exp(-(across**2) / 0.1), 0.0)
    return PredictionTable(cell_size_m=0.1, shape=(ny, nx), values=values.reshape(ny * nx, -1).astype(np.float32))


TABLE = toy_table()
SENSOR = SensorParams(calibrated=True)
WIRE = Wire(GRID.free, GRID.cell_size_m)  # messages travel as on the network: encoded, then decoded


def unicycle(pose, cmd, dt):
    v, w = cmd
    x, y, th = pose
    return np.array(
        [
            np.clip(x + v * math.cos(th) * dt, 0.1, W - 0.1),
            np.clip(y + v * math.sin(th) * dt, 0.1, H - 0.1),
            th + w * dt,
        ]
    )


def fly(robots, poses, inbox_filter=lambda msg, receiver: True, t_max=400.0, dt=0.2, gain=10.0):
    inboxes = {r.id: [] for r in robots}
    t = 0.0
    while t < t_max and not all(r.phase == DECLARED for r in robots):
        outs = {}
        for r in robots:
            pos = poses[r.id][:2]
            truth = float(TABLE.predict(pos[None])[0, SOURCE]) * gain
            obs = Observation(
                t_s=t,
                pose=poses[r.id],
                sample_t_s=np.array([t - 0.1, t]),
                positions_m=np.array([pos, pos]),
                concentration_ppm=np.array([truth, truth]),
            )
            outs[r.id] = r.step(obs, inboxes[r.id])
            inboxes[r.id] = []
        for sender, out in outs.items():
            for msg in out.outbox:
                msg = WIRE.decode(WIRE.key_for(msg), WIRE.encode(msg))
                for r in robots:
                    if r.id != sender and inbox_filter(msg, r.id):
                        inboxes[r.id].append(msg)
            poses[sender] = unicycle(poses[sender], out.command, dt)
        t += dt
    return t


PARAMS = RobotParams(
    min_iterations=2, max_iterations=6, entropy_threshold_nats=0.5, share_timeout_s=40.0, goal_timeout_s=30.0
)


def make(robot_id, team, params=PARAMS, seed=0, method="belief-sharing"):
    return Robot(robot_id, team, params, GRID, OCC, TABLE, SENSOR, np.random.default_rng(seed), method=method)


def _distance_to_source(xy) -> float:
    return float(np.hypot(*(np.asarray(xy, dtype=float) - GRID.centers_m()[SOURCE])))


def test_lone_robot_iterates_and_declares_the_source():
    # 20 iterations, not the toy's 6: at the default tempering a lone robot's ~20 noise-free readings
    # after 6 iterations leave its MAP two cells off (0.45 m, declared at the cap); with room for the
    # radius rule it declares by that rule, after ~70 readings
    params = replace(PARAMS, max_iterations=20)
    robot = make(0, (0,), params)
    poses = {0: np.array([0.5, 1.0, 0.0])}
    t = fly([robot], poses)
    assert robot.phase == DECLARED and t < 400.0
    assert params.min_iterations <= robot.iteration <= params.max_iterations
    # the radius rule, not the cap, ended it: 90 % of the last fused belief within 0.5 m of its MAP
    assert mass_within(robot.history[-1].fused_log_belief, GRID, params.stop_radius_m) >= params.stop_mass
    # the declared cell is a candidate centre, and the toy source's (2.9, 0.1) m or a neighbour of
    # it: a noise-free (calibrated) sensor ranks exactly as the source's predictions do (today it
    # is the neighbour (2.9, 0.3) m)
    assert any(np.allclose(robot.declared_xy, c) for c in GRID.centers_m())
    assert _distance_to_source(robot.declared_xy) <= GRID.cell_size_m + 1e-9, robot.declared_xy
    assert len(robot.readings) > 10
    # iteration 0 allocates from the prior: the goal is the centroid of the whole (free) map, (2, 1) m,
    # snapped to one of the four candidate centres around it
    assert robot.history[0].peers_used == (0,)
    assert robot.history[0].entropy_nats == pytest.approx(math.log(GRID.n_candidates))
    assert np.hypot(*(robot.history[0].goal_xy - [W / 2, H / 2])) < 0.15


def test_the_radius_rule_never_stops_on_a_diffuse_belief():
    """No gas anywhere: every reading ties, the belief stays wide (only cells whose plume would
    have reached the path lose weight), and the radius rule keeps
    the robot searching to the end of its budget; the entropy rule with a loose threshold would
    declare on the same belief at once (so the check can fail)."""
    poses = {0: np.array([0.5, 1.0, 0.0])}
    searching = make(0, (0,), replace(PARAMS, stop_rule="radius", min_iterations=0, max_iterations=500))
    fly([searching], poses, t_max=200.0, gain=0.0)
    assert searching.phase != DECLARED and len(searching.history) >= 3
    assert max(mass_within(h.fused_log_belief, GRID, 0.5) for h in searching.history) < 0.5
    loose_rule = replace(
        PARAMS, stop_rule="entropy", min_iterations=0, entropy_threshold_nats=math.log(GRID.n_candidates) + 1
    )
    loose = make(0, (0,), loose_rule)
    fly([loose], {0: np.array([0.5, 1.0, 0.0])}, t_max=200.0, gain=0.0)
    assert loose.phase == DECLARED and len(loose.history) == 1


def test_team_fuses_the_same_belief_and_splits_the_map():
    robots = [make(0, (0, 1), seed=1), make(1, (0, 1), seed=2)]
    poses = {0: np.array([0.5, 0.5, 0.0]), 1: np.array([0.5, 1.5, 0.0])}
    fly(robots, poses)
    h0, h1 = robots[0].history, robots[1].history
    assert len(h0) == len(h1) >= 2
    for a, b in zip(h0, h1):
        assert a.peers_used == b.peers_used == (0, 1)
        assert np.array_equal(a.fused_log_belief, b.fused_log_belief)
        if a.allocation is not None:
            assert np.array_equal(a.allocation.labels, b.allocation.labels)
            assert set(np.unique(a.allocation.labels[a.allocation.labels >= 0])) <= {0, 1}
    assert np.array_equal(robots[0].declared_xy, robots[1].declared_xy)
    assert _distance_to_source(robots[0].declared_xy) <= GRID.cell_size_m + 1e-9, robots[0].declared_xy


def test_silent_peer_is_waited_for_only_until_the_timeout():
    quick = replace(PARAMS, goal_timeout_s=3.0, share_timeout_s=5.0)
    robots = [make(0, (0, 1), quick), make(1, (0, 1), quick)]
    poses = {0: np.array([0.5, 0.5, 0.0]), 1: np.array([0.5, 1.5, 0.0])}
    # robot 1's beliefs never reach robot 0
    fly(
        robots,
        poses,
        inbox_filter=lambda msg, receiver: not (receiver == 0 and isinstance(msg, BeliefMessage)),
        t_max=60.0,
    )
    first = robots[0].history[0]
    assert first.peers_used == (0,)
    assert first.t_s >= quick.share_timeout_s - 1e-9


def test_share_timeout_must_outlast_a_trip():
    with pytest.raises(ValueError, match="share_timeout_s must exceed goal_timeout_s"):
        RobotParams(goal_timeout_s=60.0, share_timeout_s=30.0)


def test_robot_publishes_its_state_and_waits_while_sharing():
    robot = make(0, (0, 1))
    obs = Observation(
        t_s=0.0,
        pose=np.array([0.5, 1.0, 0.0]),
        sample_t_s=np.array([0.0]),
        positions_m=np.array([[0.5, 1.0]]),
        concentration_ppm=np.array([0.0]),
    )
    out = robot.step(obs, [])
    kinds = [type(m) for m in out.outbox]
    assert BeliefMessage in kinds and StateMessage in kinds
    assert robot.phase == WAITING and np.array_equal(out.command, np.zeros(2))
    # the peer's iteration-0 belief arrives: the team decides and the robot starts moving
    peer = BeliefMessage(1, 1, 0.0, 0, np.array([0.5, 0.3, 0.0]), robot.local_belief())
    out = robot.step(replace(obs, t_s=0.2, sample_t_s=np.array([0.2])), [peer])
    assert robot.phase == MOVING and robot.iteration == 1


def test_wrong_sized_peer_belief_is_dropped_and_counted():
    robot = make(0, (0, 1))
    bad = BeliefMessage(1, 1, 0.0, 0, np.zeros(3), np.zeros(5))
    obs = Observation(
        t_s=0.0,
        pose=np.array([0.5, 1.0, 0.0]),
        sample_t_s=np.zeros(0),
        positions_m=np.zeros((0, 2)),
        concentration_ppm=np.zeros(0),
    )
    robot.step(obs, [bad])
    assert robot.messages_malformed == 1 and robot.phase == WAITING
