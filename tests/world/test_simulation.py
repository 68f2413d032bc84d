"""World composition: step/sense contract, determinism under a seed, sub-stepping."""

from __future__ import annotations

import numpy as np
import pytest

from world.filaments import FilamentParams
from world.flow import WindField
from world.maps import parse_map
from world.simulation import World, WorldParams

SPEED = 0.7


def empty_channel():
    doc = {
        "schema_version": 1,
        "name": "channel",
        "area": {"width_m": 6.0, "height_m": 2.0, "cell_size_m": 0.05},
        "inlets": [{"wall": "east", "start_m": 0.0, "end_m": 2.0, "speed_mps": SPEED}],
        "outlets": [{"wall": "west", "start_m": 0.0, "end_m": 2.0}],
        "source_region": {"x_min_m": 4.5, "y_min_m": 0.5, "x_max_m": 5.5, "y_max_m": 1.5},
        "start_region": {"x_min_m": 0.5, "y_min_m": 0.5, "x_max_m": 1.5, "y_max_m": 1.5},
    }
    spec = parse_map(doc, "channel.toml")
    ny, nx = spec.shape
    wind = WindField(
        cell_size_m=0.05,
        solid=np.zeros((ny, nx), bool),
        u_face_mps=np.full((ny, nx + 1), -SPEED),
        v_face_mps=np.zeros((ny + 1, nx)),
    )
    return spec, wind


SPEC, WIND = empty_channel()
PARAMS = WorldParams(gas=FilamentParams(release_ppm_m2ps=10.0), warm_up_s=10.0)
STARTS = np.array([[1.0, 1.0, 0.0], [1.0, 0.6, 0.0], [1.5, 1.4, np.pi]])
SOURCE = (5.0, 1.0)


def run(seed: int, n_steps: int = 30):
    world = World(SPEC, WIND, SOURCE, STARTS, np.random.default_rng(seed), PARAMS)
    cmd = np.array([[0.27, 0.0], [0.2, 0.3], [0.1, -0.2]])
    sensed = []
    for _ in range(n_steps):
        world.step(cmd, 0.1)
        sensed.append([world.sense(m) for m in range(3)])
    return world, sensed


def test_same_seed_same_run_other_seed_other_gas():
    a, sa = run(1)
    b, sb = run(1)
    c, sc = run(2)
    assert np.array_equal(a.poses, b.poses)
    assert np.array_equal(a.gas.positions_m, b.gas.positions_m)
    series = lambda s: np.array([[x.concentration_ppm for x in row] for row in s])  # noqa: E731
    assert np.array_equal(series(sa), series(sb))
    assert not np.array_equal(a.gas.positions_m, c.gas.positions_m)
    assert np.array_equal(a.poses, c.poses)  # kinematics do not depend on the gas


def test_sense_drains_and_reports_each_sub_step():
    world = World(SPEC, WIND, SOURCE, STARTS, np.random.default_rng(0), PARAMS)
    world.step(np.zeros((3, 2)), 1.0)
    s = world.sense(1)
    assert len(s.sample_t_s) == 10 and s.sample_t_s[-1] == pytest.approx(1.0)
    assert np.allclose(s.positions_m, STARTS[1, :2])
    assert (s.concentration_ppm >= 0).all()
    assert len(world.sense(1).sample_t_s) == 0
    assert len(world.sense(0).sample_t_s) == 10
    with pytest.raises(ValueError, match="no robot 3"):
        world.sense(3)


def test_robot_samples_follow_its_path_and_gas_reaches_downwind():
    world = World(
        SPEC,
        WIND,
        SOURCE,
        STARTS,
        np.random.default_rng(0),
        WorldParams(gas=FilamentParams(meander=False), warm_up_s=15.0),
    )
    world.step(np.array([[0.27, 0.0], [0.0, 0.0], [0.0, 0.0]]), 2.0)
    s = world.sense(0)
    assert np.allclose(np.diff(s.positions_m[:, 0]), 0.027)
    assert world.path_length_m[0] == pytest.approx(0.54)
    # the plume axis is y = 1: a robot on it at x = 1.5 m sees gas after the warm-up
    probe = world.concentration_at(np.array([[2.0, 1.0], [2.0, 1.9]]))
    assert probe[0] > 0 and probe[0] > probe[1]


def test_bad_start_is_rejected():
    with pytest.raises(ValueError, match="robot 0 starts"):
        World(SPEC, WIND, SOURCE, np.array([[0.02, 1.0, 0.0]]), np.random.default_rng(0), PARAMS)


def test_advancing_the_gas_ahead_of_time_changes_nothing(builtin_winds):
    """prepare_step (the swarm world does it while the robots think) keeps every draw in order."""
    from world.maps import resolve_map
    from world.physics import world_params
    from world.scenario import draw_source, draw_starts

    spec = resolve_map("office")
    params = world_params(spec)

    def world():
        rng = np.random.default_rng(11)
        source, starts = draw_source(spec, rng), draw_starts(spec, 3, rng, params.robot)
        return World(spec, builtin_winds["office"], source, starts, rng, params)

    a, b = world(), world()
    cmd_rng = np.random.default_rng(0)
    for k in range(120):
        cmd = cmd_rng.uniform([-0.1, -1.0], [0.27, 1.0], size=(3, 2))
        if k % 3:
            b.prepare_step(0.2)
            b.prepare_step(0.2)  # idempotent
        a.step(cmd, 0.2)
        b.step(cmd, 0.2)
        sa, sb = a.sense(k % 3), b.sense(k % 3)
        assert np.array_equal(sa.concentration_ppm, sb.concentration_ppm)
        assert np.array_equal(a.poses, b.poses)
    assert np.array_equal(a.gas.positions_m, b.gas.positions_m)
    b.prepare_step(0.2)
    with pytest.raises(ValueError, match="another step length"):
        b.step(np.zeros((3, 2)), 0.5)


def _fresh(seed: int) -> World:
    return World(SPEC, WIND, SOURCE, STARTS, np.random.default_rng(seed), PARAMS)


def _state(world: World):
    g = world.gas
    return (
        world.poses,
        world.path_length_m,
        world.collisions,
        world.t_s,
        g.positions_m,
        g.sigma2_m2,
        g.mass_ppm_m2,
        g.ids,
        g.meander_rad,
        g.release_accumulator,
        g.n_released,
    )


def _same(a, b) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("prepared", [False, True], ids=["plain", "after-prepare_step"])
def test_a_restored_snapshot_continues_bit_for_bit(prepared):
    """Step n ticks (readings left in the buffers, robot 2 not drained), snapshot, restore into a
    freshly built world — other seed, so nothing is inherited — and continue both: the same poses,
    gas, samples and generator draws."""
    cmd = np.array([[0.27, 0.0], [0.2, 0.3], [0.1, -0.2]])
    a = _fresh(1)
    for k in range(12):
        a.step(cmd, 0.1)
        if k % 3 == 0:
            a.sense(0)
        a.sense(1)
    if prepared:
        a.prepare_step(0.1)  # the gas of the next step is already drawn
    snap = a.snapshot()
    b = _fresh(7)
    b.restore(snap)
    assert _same(_state(a), _state(b))
    a.step(cmd, 0.1)  # the snapshot is a copy: stepping a does not change it
    c = _fresh(9)
    c.restore(snap)
    c.step(cmd, 0.1)
    b.step(cmd, 0.1)
    for k in range(15):
        for w in (a, b, c):
            if k == 5:
                w.prepare_step(0.1)
            w.step(cmd * (1 + k % 2), 0.1)
        assert _same(_state(a), _state(b)) and _same(_state(a), _state(c))
        for m in range(3):
            sa, sb, sc = a.sense(m), b.sense(m), c.sense(m)
            for x, y in ((sa, sb), (sa, sc)):
                assert np.array_equal(x.sample_t_s, y.sample_t_s) and np.array_equal(x.pose, y.pose)
                assert np.array_equal(x.concentration_ppm, y.concentration_ppm)
                assert np.array_equal(x.positions_m, y.positions_m)
    assert a._rng.random() == b._rng.random() == c._rng.random()


def test_a_snapshot_of_another_team_is_refused():
    snap = _fresh(1).snapshot()
    two = World(SPEC, WIND, SOURCE, STARTS[:2], np.random.default_rng(1), PARAMS)
    with pytest.raises(ValueError, match="3 robots, this world has 2"):
        two.restore(snap)
    del snap["arrays"]["gas.ids"]
    with pytest.raises(ValueError, match="incomplete"):
        _fresh(1).restore(snap)
