"""The anemometer's weighing of an ensemble's plume models (swarm/wind_weighting.py)."""

import numpy as np
import pytest

from swarm.anemometer import AnemometerParams
from swarm.estimator import EnsembleEstimator, EstimatorParams
from swarm.grids import PredictionTable
from swarm.wind_weighting import WindWeighting, WindWeightParams, region_sigma_m

NY, NX, CELL = 4, 10, 0.5  # a 5 m × 2 m plume grid


def two_model_table(n_cells: int = 3) -> PredictionTable:
    """Model 0 blows east at 0.4 m/s, model 1 north at 0.4 m/s (the same gas columns for both)."""
    wind = np.zeros((2, NY * NX, 2), dtype=np.float32)
    wind[0, :, 0] = 0.4
    wind[1, :, 1] = 0.4
    values = np.ones((NY * NX, 2 * n_cells), dtype=np.float32)
    return PredictionTable(CELL, (NY, NX), values, (np.log(0.5), np.log(0.5)), wind)


def walk(weighting: WindWeighting, true_wind: np.ndarray, xs: np.ndarray, t0: float = 0.0) -> None:
    """Drive along y = 1 m through ``xs`` at 2 Hz samples, the world's wind ``true_wind`` everywhere."""
    t = t0 + 0.5 * np.arange(len(xs))
    positions = np.stack([xs, np.full(len(xs), 1.0)], axis=1)
    weighting.update(t, np.tile(true_wind, (len(xs), 1)), positions)


def test_the_model_whose_wind_is_read_wins_and_fits():
    w = WindWeighting(two_model_table(), WindWeightParams(on=True), np.random.default_rng(0))
    walk(w, np.array([0.0, 0.4]), np.linspace(0.2, 4.8, 40))
    assert w.n_counted >= 5
    assert w.log_likelihood[1] > w.log_likelihood[0] + 10
    assert w.fit() == pytest.approx(1.0, abs=0.1)


def test_a_wind_no_model_holds_gives_a_low_fit():
    w = WindWeighting(two_model_table(), WindWeightParams(on=True), np.random.default_rng(1))
    walk(w, np.array([-0.4, 0.0]), np.linspace(0.2, 4.8, 40))  # blowing west: neither model's
    fit = w.fit()
    assert fit is not None and fit < 0.0


def test_a_parked_robot_counts_one_reading():
    w = WindWeighting(two_model_table(), WindWeightParams(on=True, spacing_m=0.5), np.random.default_rng(2))
    walk(w, np.array([0.0, 0.4]), np.full(40, 2.0))
    assert w.n_counted == 1
    assert w.fit() is None  # fewer than three counted readings


def test_readings_are_counted_once_per_spacing():
    params = WindWeightParams(on=True, spacing_m=1.0, anemometer=AnemometerParams().without_noise())
    w = WindWeighting(two_model_table(), params, np.random.default_rng(3))
    walk(w, np.array([0.4, 0.0]), np.linspace(0.0, 4.5, 10))  # 0.5 m between samples
    assert w.n_counted == 5


def test_model_evidence_moves_the_ensemble_posterior_and_zero_evidence_changes_nothing():
    est = EnsembleEstimator(3, np.log([0.5, 0.5]), EstimatorParams())
    rng = np.random.default_rng(4)
    for _ in range(10):
        est.add(float(rng.random()), rng.random(6).astype(np.float32))
    before = est.log_belief().copy()
    est.set_model_evidence(np.zeros(2))
    np.testing.assert_array_equal(est.log_belief(), before)
    est.set_model_evidence(np.array([0.0, 30.0]))
    assert est.model_posterior()[1] > 0.99
    with pytest.raises(ValueError, match="model evidence"):
        est.set_model_evidence(np.array([0.0, np.nan]))


def test_bad_params_are_named():
    with pytest.raises(ValueError, match="spacing_m"):
        WindWeightParams(spacing_m=-1.0)
    with pytest.raises(ValueError, match="both be 0"):
        WindWeightParams(error_mps=0.0, error_relative=0.0)
    with pytest.raises(ValueError, match="model winds"):
        WindWeighting(
            PredictionTable(CELL, (NY, NX), np.ones((NY * NX, 3), np.float32)),
            WindWeightParams(),
            np.random.default_rng(0),
        )


def test_a_poor_wind_fit_weakens_the_gas_evidence_when_tempering_is_on():
    on = WindWeighting(two_model_table(), WindWeightParams(on=True, temper=True), np.random.default_rng(5))
    off = WindWeighting(two_model_table(), WindWeightParams(on=True), np.random.default_rng(5))
    assert on.evidence_weight() == 1.0  # no fit yet
    for w in (on, off):
        walk(w, np.array([-0.4, 0.0]), np.linspace(0.2, 4.8, 40))  # neither model's wind
    assert on.evidence_weight() == pytest.approx(0.1)  # the fit is below the floor
    assert off.evidence_weight() == 1.0


def test_the_evidence_weight_scales_the_gas_log_likelihood_exactly():
    from swarm.estimator import RankEstimator

    est = RankEstimator(4, EstimatorParams())
    rng = np.random.default_rng(6)
    for _ in range(12):
        est.add(float(rng.random()), rng.random(4).astype(np.float32))
    full = est.log_likelihood()
    est.set_evidence_weight(0.5)
    np.testing.assert_allclose(est.log_likelihood(), 0.5 * full)
    est.set_evidence_weight(1.0)
    np.testing.assert_array_equal(est.log_likelihood(), full)
    with pytest.raises(ValueError, match="evidence weight"):
        est.set_evidence_weight(0.0)


def test_the_regions_spread_is_the_scale_times_the_wind_error_and_off_without_either():
    assert region_sigma_m(1.0, None) == 0.0
    assert region_sigma_m(0.0, 0.4) == 0.0
    assert region_sigma_m(2.0, 0.5) == pytest.approx(1.0)
    assert region_sigma_m(2.0, 1.7) == pytest.approx(2.0)  # the error clipped at 1
    with pytest.raises(ValueError, match="region_m"):
        WindWeightParams(region_m=-1.0)
    with pytest.raises(ValueError, match="region_net"):
        WindWeightParams(region_net="yes")


def test_the_wind_error_is_the_root_of_one_minus_the_fit_and_net_of_the_instruments_noise():
    right = WindWeighting(two_model_table(), WindWeightParams(on=True), np.random.default_rng(5))
    walk(right, np.array([0.0, 0.4]), np.linspace(0.2, 4.8, 40))  # model 1's wind, read with noise
    raw, net = right.model_error(net=False), right.model_error(net=True)
    assert raw == pytest.approx(np.sqrt(1.0 - right.fit()))
    assert 0.0 <= net < raw < 0.2  # what is left is the noise, and net takes it out
    # a wind 45° off every model: an error of about 2 sin(22.5°) = 0.77 either way
    off = WindWeighting(two_model_table(), WindWeightParams(on=True), np.random.default_rng(6))
    walk(off, 0.4 * np.array([np.cos(np.pi / 4), np.sin(np.pi / 4)]), np.linspace(0.2, 4.8, 40))
    assert off.model_error(net=False) == pytest.approx(0.77, abs=0.08)
    assert off.model_error(net=True) < off.model_error(net=False)
    assert WindWeighting(two_model_table(), WindWeightParams(on=True), np.random.default_rng(7)).model_error() is None
