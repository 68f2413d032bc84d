"""Product-of-experts fusion in log space (paper eq. 8)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm import fusion
from swarm.grids import BeliefGrid


def random_beliefs(seed: int, m: int, n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [np.log(rng.dirichlet(np.full(n, 0.5)) + 1e-300) for _ in range(m)]


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(1, 6), n=st.integers(1, 300))
def test_poe_equals_normalized_product(seed, m, n):
    logs = random_beliefs(seed, m, n)
    product = np.prod([np.exp(b) for b in logs], axis=0)
    expected = product / product.sum()
    assert np.allclose(fusion.probabilities(fusion.fuse(logs)), expected, rtol=1e-9, atol=1e-300)


def test_fuse_is_bit_identical_for_the_same_inputs_and_order():
    logs = random_beliefs(3, 5, 1000)
    a = fusion.fuse(logs)
    b = fusion.fuse([x.copy() for x in logs])
    assert a.tobytes() == b.tobytes()


@pytest.mark.parametrize("copies", [1, 2, 5])
def test_map_of_identical_beliefs_is_unchanged(copies):
    log_b = random_beliefs(11, 1, 500)[0]
    assert fusion.map_index(fusion.fuse([log_b] * copies)) == fusion.map_index(log_b)


def test_entropy_of_uniform_is_log_n():
    n = 952
    assert fusion.entropy_nats(np.zeros(n)) == pytest.approx(math.log(n), rel=1e-12)
    assert fusion.entropy_nats(np.full(n, -7.0)) == pytest.approx(math.log(n), rel=1e-12)


def test_entropy_of_a_delta_is_zero_and_ignores_zero_cells():
    log_b = np.full(10, -np.inf)
    log_b[4] = 0.0
    assert fusion.entropy_nats(log_b) == 0.0
    log_b[7] = 0.0
    assert fusion.entropy_nats(log_b) == pytest.approx(math.log(2))


def test_minus_inf_cells_stay_zero_without_nan():
    a = np.array([0.0, -np.inf, -1.0, -np.inf])
    b = np.array([-np.inf, -np.inf, -2.0, 0.0])
    fused = fusion.fuse([a, b])
    assert not np.isnan(fused).any()
    assert np.array_equal(np.isneginf(fused), [True, True, False, True])
    assert fusion.probabilities(fused).tolist() == [0.0, 0.0, 1.0, 0.0]
    assert fusion.map_index(fused) == 2


def test_normalize_log_sums_to_one_on_peaked_beliefs():
    log_b = np.array([-1e4, -1e4 - 1.0, -2e4, -np.inf])
    p = fusion.probabilities(log_b)
    assert p.sum() == pytest.approx(1.0)
    assert p[0] / p[1] == pytest.approx(math.e)


def test_map_ties_go_to_the_lowest_index():
    assert fusion.map_index(np.array([-1.0, 0.0, 0.0, -np.inf, 0.0])) == 1


@pytest.mark.parametrize(
    "bad",
    [
        np.full(5, -np.inf),
        np.array([0.0, np.nan]),
        np.array([0.0, np.inf]),
        np.zeros((2, 2)),
        np.zeros(0),
    ],
)
def test_invalid_log_beliefs_are_rejected(bad):
    with pytest.raises(ValueError):
        fusion.normalize_log(bad)


def test_fuse_rejects_disjoint_support_mismatched_shapes_and_nothing():
    with pytest.raises(ValueError, match="share no cell"):
        fusion.fuse([np.array([0.0, -np.inf]), np.array([-np.inf, 0.0])])
    with pytest.raises(ValueError, match="shape"):
        fusion.fuse([np.zeros(3), np.zeros(4)])
    with pytest.raises(ValueError, match="no beliefs"):
        fusion.fuse([])


def test_registry_names_the_rule():
    assert fusion.FUSION_RULES["product-of-experts"] is fusion.fuse


def spread_grid() -> BeliefGrid:
    free = np.ones((12, 16), dtype=bool)
    free[:, 8] = False  # a wall down the middle, with a gap
    free[5:7, 8] = True
    return BeliefGrid(0.2, free)


def test_spreading_a_belief_keeps_it_on_the_candidates_and_a_zero_spread_is_the_belief():
    grid = spread_grid()
    rng = np.random.default_rng(4)
    log_b = np.log(rng.dirichlet(np.full(grid.n_candidates, 0.3)) + 1e-300)
    assert np.array_equal(fusion.spread_belief(log_b, grid, 0.0), fusion.normalize_log(log_b))
    spread = fusion.spread_belief(log_b, grid, 0.3)
    assert spread.shape == (grid.n_candidates,)
    assert np.exp(spread).sum() == pytest.approx(1.0)
    assert fusion.entropy_nats(spread) > fusion.entropy_nats(log_b)


def test_a_spread_point_belief_is_a_disk_that_grows_with_sigma_and_holds_its_cell():
    grid = spread_grid()
    centre = int(grid.index_grid()[6, 3])
    log_b = np.full(grid.n_candidates, -np.inf)
    log_b[centre] = 0.0
    assert fusion.credible_region(log_b).tolist() == [centre]
    areas = []
    for sigma in (0.1, 0.2, 0.4, 0.8):
        region = fusion.credible_region(fusion.spread_belief(log_b, grid, sigma))
        assert centre in region.tolist()
        xy = grid.centers_m()[region] - grid.centers_m()[centre]
        # the 90 % region of a 2-D Gaussian is the disk of radius σ·√(2 ln 10) (cells add one cell)
        assert np.max(np.hypot(*xy.T)) <= sigma * math.sqrt(2 * math.log(10)) + grid.cell_size_m * 1.5
        areas.append(region.size)
    assert areas == sorted(areas) and areas[-1] > areas[0]
