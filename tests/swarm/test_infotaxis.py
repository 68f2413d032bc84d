"""Infotaxis (swarm/methods/infotaxis.py, docs/baseline-infotaxis.md): the hit likelihood, the
expected-entropy functional against a hand computation, moves that never enter a wall, the stop
rule on a diffuse belief, the team's shared readings, and short lab missions (determinism, one
localization)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm import fusion
from swarm.grids import BeliefGrid, OccupancyGrid, PredictionTable
from swarm.methods.detecting import Hit
from swarm.methods.infotaxis import Infotaxis, expected_entropy_change, hit_probability, log_likelihood
from swarm.methods.rank import mass_within
from swarm.params import InfotaxisParams, RobotParams
from swarm.robot import DECLARED, Observation, Robot
from swarm.sensor import SensorParams
from swarm.wire import MeasurementsMessage, StateMessage

# a 3 m × 3 m room of 0.1 m cells, walled round, with an inner wall at x 1.5–1.6 m from y = 0 to 2 m
SOLID = np.zeros((30, 30), dtype=bool)
SOLID[[0, -1], :] = SOLID[:, [0, -1]] = True
SOLID[:20, 15] = True
OCC = OccupancyGrid(cell_size_m=0.1, solid=SOLID)
GRID = BeliefGrid(cell_size_m=0.5, free=np.ones((6, 6), dtype=bool))  # 36 candidates


def disc_table(radius_m: float = 0.6, ppm: float = 5.0) -> PredictionTable:
    """Each candidate's plume: ``ppm`` within ``radius_m`` of its centre, nothing elsewhere."""
    xs, ys = np.meshgrid((np.arange(30) + 0.5) * 0.1, (np.arange(30) + 0.5) * 0.1)
    pts = np.c_[xs.ravel(), ys.ravel()]
    d = np.hypot(*(pts[:, None, :] - GRID.centers_m()[None, :, :]).transpose(2, 0, 1))
    return PredictionTable(cell_size_m=0.1, shape=(30, 30), values=np.where(d <= radius_m, ppm, 0.0).astype(np.float32))


TABLE = disc_table()


def toy_robot(robot_id: int = 0, team=(0,), **infotaxis) -> Infotaxis:
    """An infotaxis robot's method (its robot: ``.robot``)."""
    params = RobotParams(infotaxis=InfotaxisParams(**infotaxis))
    sensor = SensorParams(calibrated=True)
    robot = Robot(
        robot_id, tuple(team), params, GRID, OCC, TABLE, sensor, np.random.default_rng(robot_id), method="infotaxis"
    )
    assert isinstance(robot.method, Infotaxis)
    return robot.method


def near(xy, radius_m: float = 0.6) -> np.ndarray:
    return np.hypot(*(GRID.centers_m() - np.asarray(xy)).T) <= radius_m


# ------------------------------------------------------------------------------------ likelihood
@pytest.mark.parametrize("hit", [True, False])
def test_a_hit_raises_the_candidates_that_predict_gas_there_and_a_miss_lowers_them(hit):
    robot = toy_robot()
    xy = np.array([0.75, 2.25])
    robot.observe(Hit(10.0, xy, 0, hit), robot.c_theta_ppm)
    assert robot.absorb() and not robot.absorb()  # absorbed once
    gas = near(xy)
    prior = -math.log(GRID.n_candidates)
    lb = robot.final_belief()
    assert 0 < gas.sum() < GRID.n_candidates
    if hit:
        assert np.all(lb[gas] > prior) and np.all(lb[~gas] < prior)
    else:
        assert np.all(lb[gas] < prior) and np.all(lb[~gas] > prior)
    # within each group the belief stays flat: the model predicts the same there
    assert np.ptp(lb[gas]) < 1e-12 and np.ptp(lb[~gas]) < 1e-12
    assert robot.final_entropy_nats == pytest.approx(fusion.entropy_nats(lb))


def test_the_epsilon_floor_keeps_the_likelihood_finite():
    eps, c_theta = 0.02, 0.7
    c = np.array([[0.0, 1e-6, 0.7, 1e6, 1e30]])
    p = hit_probability(c, c_theta, eps)
    assert np.all((p >= eps) & (p <= 1 - eps))
    assert p[0, 2] == pytest.approx(eps + (1 - 2 * eps) * (1 - math.exp(-1.0)))
    for hit in (True, False):
        ll = log_likelihood(c, np.array([hit]), c_theta, eps)
        assert np.all(np.isfinite(ll)) and np.all(ll >= math.log(eps) - 1e-12)
    # a hit where no candidate predicts gas, and a miss where every one predicts a lot, are the
    # same for every candidate: they teach nothing (the floor explains them)
    assert np.ptp(log_likelihood(np.zeros((1, 5)), np.array([True]), c_theta, eps)) == 0.0
    assert np.ptp(log_likelihood(np.full((1, 5), 1e6), np.array([False]), c_theta, eps)) == 0.0


def test_per_reading_thresholds_weigh_the_same_hit_differently():
    c = np.full((2, 3), 1.0)
    ll = log_likelihood(c, np.array([True, True]), np.array([[0.5], [5.0]]), 0.02)
    assert ll[0, 0] > ll[1, 0]  # a hit of a sensitive detector is likelier where c̄ = 1 ppm


@pytest.mark.parametrize("weight", [0.05, 1.0])
def test_the_update_is_the_tempered_posterior_over_cell_and_release_by_hand(weight):
    """Three readings (two hits, one miss, each with its own c_θ) into a uniform joint belief over
    3 release levels × 36 cells: log b(q, i) = w · Σ_k log P(o_k | q·ĉ_k,i) + const, by hand, then
    the cell marginal; the tempering weight w shows in the result."""
    robot = toy_robot(release_levels=3, release_min_ppm_m2ps=0.5, release_max_ppm_m2ps=2.0, weight=weight)
    readings = [((0.75, 2.25), True, 0.7), ((1.0, 2.0), True, 2.0), ((2.4, 0.6), False, 0.9)]
    for k, (xy, hit, theta) in enumerate(readings):
        robot.observe(Hit(float(k), np.array(xy), 0, hit), theta)
    assert robot.absorb()
    eps = robot.params.infotaxis.epsilon
    releases = np.array([0.5, 1.0, 2.0])
    np.testing.assert_allclose(robot.releases, releases)
    want = np.zeros((3, GRID.n_candidates))
    for q_i, q in enumerate(releases):
        for i in range(GRID.n_candidates):
            for xy, hit, theta in readings:
                c = TABLE.predict(np.array([xy]))[0, i] * q
                p_hit = eps + (1 - 2 * eps) * (1 - math.exp(-c / theta))
                want[q_i, i] += weight * math.log(p_hit if hit else 1 - p_hit)
    want -= np.logaddexp.reduce(want.ravel())
    np.testing.assert_allclose(robot.log_joint, want, atol=1e-9)
    marginal = np.logaddexp.reduce(want, axis=0)
    np.testing.assert_allclose(robot.final_belief(), marginal - np.logaddexp.reduce(marginal), atol=1e-9)


# ------------------------------------------------------------------------------------ functional
def _entropy(q):
    return -sum(x * math.log(x) for x in q if x > 0)


@pytest.mark.parametrize("weight", [1.0, 0.5])
@pytest.mark.parametrize("found_first", [False, True])
def test_expected_entropy_change_matches_a_hand_computation(weight, found_first):
    b = [0.7, 0.3]
    p = [0.9, 0.2]  # the hit probability at the move's end for each candidate
    s = _entropy(b)
    p_hit = b[0] * p[0] + b[1] * p[1]  # 0.69
    post_hit = [b[0] * p[0] ** weight, b[1] * p[1] ** weight]
    post_miss = [b[0] * (1 - p[0]) ** weight, b[1] * (1 - p[1]) ** weight]
    s_hit = _entropy([x / sum(post_hit) for x in post_hit])
    s_miss = _entropy([x / sum(post_miss) for x in post_miss])
    p_found = b[0] if found_first else 0.0
    want = -p_found * s + (1 - p_found) * (p_hit * (s_hit - s) + (1 - p_hit) * (s_miss - s))
    got = expected_entropy_change(
        np.log(np.array(b)) + 3.0,  # any normalization
        np.array([p]),
        np.array([[found_first, False]]),
        weight,
    )
    assert got.shape == (1,) and got[0] == pytest.approx(want, rel=1e-12)
    if weight == 1.0 and not found_first:
        # the full-trust case is minus the mutual information of source and outcome: ≤ 0
        assert got[0] < 0


def test_a_certain_belief_expects_no_information_and_a_move_onto_the_source_finds_it():
    lb = np.log(np.array([1.0, 1e-300]))
    got = expected_entropy_change(lb, np.array([[0.5, 0.5], [0.9, 0.1]]), np.zeros((2, 2), bool), 1.0)
    assert np.allclose(got, 0.0, atol=1e-12)
    lb = np.log(np.array([0.5, 0.5]))
    found = expected_entropy_change(lb, np.array([[0.5, 0.5]]), np.array([[True, True]]), 1.0)
    assert found[0] == pytest.approx(-math.log(2))  # P_F = 1: the whole entropy goes


# ------------------------------------------------------------------------------------- moves
def _segment_clear(a, b) -> bool:
    """No point of the segment a→b lies in a solid cell of the map (sampled every 1 cm)."""
    for t in np.linspace(0.0, 1.0, 101):
        x, y = a + (b - a) * t
        if SOLID[int(y // 0.1), int(x // 0.1)]:
            return False
    return True


def test_a_move_never_ends_in_or_crosses_a_wall():
    robot = toy_robot()
    starts = [np.array([x, y]) for x in np.arange(0.25, 3.0, 0.2) for y in np.arange(0.25, 3.0, 0.2)]
    starts = [p for p in starts if robot.is_free(p)]
    assert len(starts) > 20
    for start in starts:
        ends = robot.candidate_moves(start)
        assert np.array_equal(ends[0], start)  # staying comes first
        for end in ends[1:]:
            assert robot.is_free(end) and _segment_clear(start, end), (start, end)
    # just west of the inner wall the move east is not offered, the ones along the wall are
    ends = robot.candidate_moves(np.array([1.3, 1.0]))
    assert not any(end[0] > 1.5 for end in ends)
    assert any(np.allclose(end, [1.3, 1.6]) for end in ends)


def test_the_chosen_goal_is_free_and_reachable_whatever_the_belief():
    rng = np.random.default_rng(3)
    robot = toy_robot()
    pose = np.array([1.3, 1.0, 0.0])
    for _ in range(20):
        robot.set_belief(rng.normal(0.0, 3.0, GRID.n_candidates))
        robot.decide(Observation(0.0, pose, np.zeros(0), np.zeros((0, 2)), np.zeros(0)))
        assert robot.robot.goal is not None and robot.is_free(robot.robot.goal)
        if robot.robot._path is not None:
            assert all(_segment_clear(a, b) for a, b in zip(robot.robot._path[:-1], robot.robot._path[1:]))
        assert robot.last_delta_s is not None and np.all(np.isfinite(robot.last_delta_s))


def test_a_peer_near_a_move_discounts_it():
    robot = toy_robot(0, (0, 1), separation_m=1.0)
    here = np.array([0.75, 2.25])
    ends = robot.candidate_moves(here)
    assert np.all(robot.separation_factor(ends) == 1.0)
    peer_goal = ends[1]
    robot.robot._receive([StateMessage(1, 1, 0.0, 0, np.array([2.5, 0.5, 0.0]), peer_goal.copy(), "searching")])
    f = robot.separation_factor(ends)
    assert f[1] == 0.0 and np.all((f >= 0) & (f <= 1))
    d = np.hypot(*(ends - peer_goal).T)
    assert np.allclose(f, np.minimum(1.0, d / 1.0))


# ------------------------------------------------------------------------------------ stopping
def test_the_robot_never_declares_on_a_diffuse_belief():
    robot = toy_robot(min_decisions=0)
    assert not robot.converged()  # uniform
    two = np.full(GRID.n_candidates, -50.0)
    two[[0, GRID.n_candidates - 1]] = 0.0  # half the mass in each far corner
    robot.set_belief(two)
    assert not robot.converged()
    one = np.full(GRID.n_candidates, -50.0)
    one[14] = 0.0
    robot.set_belief(one)
    assert robot.converged()  # the same rule declares a concentrated belief
    # flown without any gas (only misses, which every candidate explains alike at first) it keeps searching
    robot = toy_robot(min_decisions=0)
    pose = np.array([0.75, 0.75, 0.0])
    for k in range(300):
        t = 0.2 * (k + 1)
        obs = Observation(t, pose, np.array([t]), pose[None, :2], np.array([0.0]))
        out = robot.robot.step(obs, [])
        pose = pose + np.array(
            [out.command[0] * 0.2 * math.cos(pose[2]), out.command[0] * 0.2 * math.sin(pose[2]), 0.0]
        )
        pose[2] += out.command[1] * 0.2
        assert robot.phase != DECLARED
        assert mass_of_map(robot) < robot.params.stop_mass
    assert robot.decisions > 3 and len(robot.history) == robot.decisions


def mass_of_map(robot) -> float:
    return mass_within(robot.final_belief(), GRID, robot.params.stop_radius_m)


def test_a_peer_batch_gives_the_same_belief_as_the_readings_own():
    """The team shares hits and misses with the threshold each was judged by, so the same readings
    make the same belief on every robot."""
    a, b = toy_robot(0, (0, 1)), toy_robot(1, (0, 1))
    pose = np.array([0.75, 0.75, 0.0])
    sent = []
    for k in range(40):
        t = 1.0 * (k + 1)
        obs = Observation(t, pose, np.array([t]), pose[None, :2], np.array([3.0 if k % 3 else 0.0]))
        sent += [m for m in a.robot.step(obs, []).outbox if isinstance(m, MeasurementsMessage)]
    sent += a.batch(1e9)  # the last readings' batch
    a.absorb()
    assert sent and all(np.all(np.abs(m.values) == pytest.approx(a.c_theta_ppm)) for m in sent)
    b.robot._receive(sent + sent[:1])  # a recovered duplicate is taken once
    b.absorb()
    own = [h for h in a.detections if h.robot == 0]
    assert [h.hit for h in b.detections] == [h.hit for h in own]
    assert np.allclose(b.final_belief(), a.final_belief(), atol=1e-12)


# ------------------------------------------------------------------------------------ missions
LAB_SEED = 9  # a dev seed (0–9) where the calibrated team localizes (declared at 159 s, 0.17 m off)


@pytest.mark.slow
def test_same_seed_same_record(wind_cache_dir):
    from tools.batch import run_mission
    from tools.mission import MissionConfig

    config = MissionConfig(map="lab", seed=LAB_SEED, method="infotaxis", sensors="uncalibrated", max_time_s=40.0)
    a, mission = run_mission(config, cache_dir=wind_cache_dir)
    b, _ = run_mission(config, cache_dir=wind_cache_dir)
    strip = ("wall_s", "loop_wall_s")
    assert {k: v for k, v in a.items() if k not in strip} == {k: v for k, v in b.items() if k not in strip}
    assert a["team_path_m"] > 0 and all(r.method.decisions > 0 for r in mission.robots)


@pytest.mark.slow
def test_an_uncalibrated_lab_mission_localizes(wind_cache_dir):
    """Dev seed 9 (the rate unknown): declared at 237 s within 0.25 m (docs/baselines.md's figure)."""
    from tools.batch import run_mission
    from tools.mission import MissionConfig

    config = MissionConfig(map="lab", seed=LAB_SEED, method="infotaxis", sensors="uncalibrated", max_time_s=300.0)
    record, mission = run_mission(config, cache_dir=wind_cache_dir)
    assert record["declared"] and record["success"], record["error_m"]
    lead = mission.robots[0]
    assert record["final_entropy"] == pytest.approx(lead.final_entropy_nats, abs=1e-4)
    assert lead.history and lead.history[-1].allocation is None
