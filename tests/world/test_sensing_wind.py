"""The world's wind in every sensing: ``Sensing.wind_mps`` is the steady field at each sample's
position, (K, 2), and looking it up takes no draws (every run stays bit-identical)."""

from __future__ import annotations

import numpy as np
import pytest
from world_helpers import sheared_channel

from world.filaments import FilamentParams
from world.simulation import World, WorldParams

SPEC, WIND = sheared_channel()
PARAMS = WorldParams(gas=FilamentParams(release_ppm_m2ps=10.0), warm_up_s=10.0)
STARTS = np.array([[1.0, 1.0, 0.0], [1.0, 0.6, 0.0], [1.5, 1.4, np.pi]])
SOURCE = (5.0, 1.0)
CMD = np.array([[0.27, 0.1], [0.2, 0.3], [0.1, -0.2]])


def world(seed: int = 3) -> World:
    return World(SPEC, WIND, SOURCE, STARTS, np.random.default_rng(seed), PARAMS)


def test_sense_returns_the_wind_at_every_sample_position():
    w = world()
    assert w.sense(0).wind_mps.shape == (0, 2)  # nothing sampled yet
    for k in range(8):
        w.step(CMD, 0.3)  # 3 sub-steps
        for m in range(3):
            if (k + m) % 2:
                continue  # some robots skip a tick: their next sensing has more samples
            s = w.sense(m)
            assert s.wind_mps.shape == (len(s.sample_t_s), 2) and s.wind_mps.dtype == np.float64
            assert np.array_equal(s.wind_mps, WIND.velocity_at(s.positions_m))
    moved = w.sense(0)  # skipped the last tick
    assert len(moved.sample_t_s) == 3 and len(np.unique(moved.wind_mps[:, 0])) > 1  # it varies along the path
    assert w.sense(0).wind_mps.shape == (0, 2)


def test_the_wind_takes_no_draws_and_changes_no_concentration():
    """Two worlds of one seed, sensed at different cadences: the same concentration samples, the
    same gas and the same generator state — the wind lookup draws nothing — and a sensing's wind
    does not depend on when it is drained."""
    a, b = world(5), world(5)
    conc_a, conc_b, wind_a, wind_b = [], [], [], []
    for k in range(20):
        for w in (a, b):
            w.step(CMD * (1 + k % 2), 0.2)
        state = a._rng.bit_generator.state
        sa = a.sense(2)
        assert a._rng.bit_generator.state == state
        conc_a.append(sa.concentration_ppm)
        wind_a.append(sa.wind_mps)
        if k % 5 == 4:
            sb = b.sense(2)
            conc_b.append(sb.concentration_ppm)
            wind_b.append(sb.wind_mps)
    assert np.array_equal(np.concatenate(conc_a), np.concatenate(conc_b))
    assert np.array_equal(np.concatenate(wind_a), np.concatenate(wind_b))
    assert np.array_equal(a.gas.positions_m, b.gas.positions_m)
    assert a._rng.random() == b._rng.random()


def test_a_restored_world_senses_the_same_wind():
    a = world(1)
    for _ in range(4):
        a.step(CMD, 0.2)
    b = world(8)
    b.restore(a.snapshot())
    sa, sb = a.sense(0), b.sense(0)
    assert len(sa.sample_t_s) == 8
    assert np.array_equal(sa.wind_mps, sb.wind_mps) and np.array_equal(sa.concentration_ppm, sb.concentration_ppm)


@pytest.mark.parametrize("points", [np.zeros((0, 2)), np.array([[-1.0, -1.0], [10.0, 5.0]])])
def test_the_lookup_is_the_fields_own(points):
    """Off the map (clamped) and for no points, the world's lookup is velocity_at's."""
    w = world()
    w._buffers[0] = [(0.1, x, y, 0.0) for x, y in points]
    s = w.sense(0)
    assert np.array_equal(s.wind_mps, WIND.velocity_at(points).reshape(-1, 2))
