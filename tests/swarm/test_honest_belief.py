"""What makes the fused belief honest and the stop safe: the correlation time that tempers the
rank likelihood (swarm/estimator.py), the credible region every record carries, and the radius
stopping rule (swarm/robot.py), which cannot stop on a diffuse belief."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm import fusion
from swarm.estimator import EstimatorParams, RankEstimator, integrated_autocorrelation
from swarm.grids import BeliefGrid
from swarm.methods.rank import mass_within

GRID = BeliefGrid(cell_size_m=0.2, free=np.ones((20, 50), dtype=bool))


def ar1(phi: float, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    e = rng.normal(size=n)
    x = np.zeros(n)
    for k in range(1, n):
        x[k] = phi * x[k - 1] + e[k]
    return x


def test_correlation_time_of_white_noise_is_one_and_of_an_ar1_series_its_theory():
    assert integrated_autocorrelation(np.random.default_rng(0).normal(size=4000)) < 1.2
    for phi in (0.5, 0.8):
        theory = (1 + phi) / (1 - phi)  # 1 + 2 Σ φ^k
        got = integrated_autocorrelation(ar1(phi, 40_000, 1))
        assert abs(got - theory) / theory < 0.15, (phi, got, theory)


def test_correlation_time_edge_cases():
    assert integrated_autocorrelation(np.zeros(50)) == 1.0  # constant: no variance
    assert integrated_autocorrelation(np.array([1.0, 2.0, 3.0])) == 1.0  # too short to say
    # a series that repeats each value k times is worth about 1/k of its readings
    blocks = np.repeat(np.random.default_rng(2).normal(size=400), 10)
    assert 7.0 < integrated_autocorrelation(blocks) < 13.0
    # an alternating series has τ ≈ 0 before the clip: never below 1 (one reading is worth one)
    assert integrated_autocorrelation((-1.0) ** np.arange(10)) == 1.0
    # by hand for 0 0 0 1 1 1: ρ_1 = 1/2, ρ_2 = 0, ρ_3 = −1/2, so Γ_0 = 3/2, Γ_1 < 0 and τ = −1 + 2·3/2
    assert integrated_autocorrelation(np.repeat([0.0, 1.0], 3)) == pytest.approx(2.0, rel=1e-12)


def history(seed: int, n: int, n_e: int):
    rng = np.random.default_rng(seed)
    source = rng.integers(n_e)
    predictions = rng.gamma(1.0, 1.0, size=(n, n_e)).astype(np.float32)
    z = np.repeat(predictions[::5, source], 5)[:n] + rng.normal(0, 0.05, n)  # parked: 5 readings per spot
    return z, predictions


def test_tempering_divides_the_likelihood_by_the_correlation_time_and_keeps_the_map():
    z, predictions = history(0, 150, 30)
    plain = RankEstimator(30, EstimatorParams(temper="none"))
    tempered = RankEstimator(30, EstimatorParams(temper="autocorr", temper_exponent=1.0))
    default = RankEstimator(30, EstimatorParams())  # exponent 0.35
    for estimator in (plain, tempered, default):
        estimator.add_many(z, predictions)
    tau = tempered.correlation_time()
    assert tau > 1.5  # the repeated readings are correlated
    np.testing.assert_allclose(tempered.log_likelihood(), plain.log_likelihood() / tau, rtol=1e-12)
    np.testing.assert_allclose(default.log_likelihood(), plain.log_likelihood() / tau**0.35, rtol=1e-12)
    assert np.argmax(tempered.log_belief()) == np.argmax(plain.log_belief())
    assert fusion.entropy_nats(tempered.log_belief()) > fusion.entropy_nats(plain.log_belief())


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(2, 120),
    knots=st.lists(st.floats(0.01, 100.0), min_size=2, max_size=12),
    temper=st.sampled_from(["none", "autocorr"]),
    ties=st.sampled_from(["mid", "max"]),
)
def test_any_increasing_transform_of_one_robots_readings_leaves_its_belief_unchanged(seed, n, knots, temper, ties):
    """The rank feature's invariance (paper §3.1): a robot's belief is the same whatever strictly
    increasing curve its unit applies (a random piecewise-linear one here), tempered or not."""
    z, predictions = history(seed, n, 12)
    xs = np.linspace(z.min() - 1.0, z.max() + 1.0, len(knots))
    ys = np.cumsum(knots)  # strictly increasing
    transformed = np.interp(z, xs, ys) * 1e3 + 7.0
    params = EstimatorParams(temper=temper, rank_ties=ties, rank_tolerance=0.0 if ties == "max" else 0.3)
    a, b = RankEstimator(12, params), RankEstimator(12, params)
    a.add_many(z, predictions)
    b.add_many(transformed, predictions)
    np.testing.assert_array_equal(a.log_belief(), b.log_belief())


def test_credible_region_is_the_fewest_most_probable_cells_holding_the_mass():
    uniform = np.zeros(1000)
    assert fusion.credible_region(uniform, 0.9).size == 900
    peaked = np.full(1000, -50.0)
    peaked[17] = 0.0
    assert fusion.credible_region(peaked, 0.9).tolist() == [17]
    rng = np.random.default_rng(3)
    for _ in range(20):
        log_b = np.log(rng.dirichlet(np.full(200, 0.3)))
        cells = fusion.credible_region(log_b, 0.9)
        p = fusion.probabilities(log_b)
        assert p[cells].sum() >= 0.9 - 1e-9
        # one cell fewer (the least probable of the region) would not hold the mass
        assert p[cells].sum() - p[cells].min() < 0.9
        assert p[cells].min() >= np.delete(p, cells).max(initial=0.0)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), concentration=st.sampled_from([0.01, 0.1, 1.0, 10.0]))
def test_the_radius_rule_cannot_hold_on_a_belief_whose_credible_region_is_wider_than_its_disk(seed, concentration):
    """If stop_mass of the belief lies within r of its MAP, the stop_mass credible region fits in
    the cells of that disk; so a belief spread wider than the disk can never end a mission."""
    rng = np.random.default_rng(seed)
    log_b = np.log(rng.dirichlet(np.full(GRID.n_candidates, concentration)) + 1e-300)
    radius, mass = 0.5, 0.9
    centers = GRID.centers_m()
    disk = int(np.sum(np.hypot(*(centers - centers[fusion.map_index(log_b)]).T) <= radius + 1e-9))
    if mass_within(log_b, GRID, radius) >= mass:
        assert fusion.credible_region(log_b, mass).size <= disk
    if fusion.credible_region(log_b, mass).size > disk:
        assert mass_within(log_b, GRID, radius) < mass


def test_a_uniform_belief_is_far_from_the_stop():
    assert mass_within(np.zeros(GRID.n_candidates), GRID, 0.5) < 0.03
    assert math.isclose(mass_within(np.zeros(GRID.n_candidates), GRID, 100.0), 1.0)
