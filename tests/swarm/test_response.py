"""The response inversion (swarm/response.py): it recovers a known static signal through the
sensor's own lag, and its rank features do not depend on the unit's R0 or drift — the
heterogeneity the ranks must remove."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.estimator import rank_counts
from swarm.grids import BeliefGrid, OccupancyGrid, PredictionTable
from swarm.params import RobotParams
from swarm.response import ResponseInverter, ResponseParams, SensorType, resistance_ohm
from swarm.robot import Observation, Robot
from swarm.sensor import SensorParams, sensor_init, sensor_update

PARAMS = SensorParams()


def sensor_type(p: SensorParams) -> SensorType:
    return SensorType(p.tau_rise_s, p.tau_decay_s, p.load_ohm, p.supply_v)


def fly(concentration_at, params: SensorParams, seconds: int, dt_s: float = 0.1, seed: int = 0):
    """Readings (t, V) of one sensor fed concentration_at(t) every dt_s for ``seconds``."""
    rng = np.random.default_rng(seed)
    state = sensor_init(params, rng)
    times = np.round(np.arange(1, int(seconds / dt_s) + 1) * dt_s, 10)
    state, readings = sensor_update(state, times, np.array([concentration_at(t) for t in times]), params, rng)
    return readings.times_s, readings.values


def features(times, volts, params: SensorParams, window: int = 1) -> np.ndarray:
    inverter = ResponseInverter(ResponseParams(mode="invert", window_readings=window), sensor_type(params))
    return np.array([inverter.feature(float(t), float(v)) for t, v in zip(times, volts)])


def steady_resistance(c_ppm: float, params: SensorParams) -> float:
    return params.baseline_ohm * (1.0 + c_ppm / params.curve_scale_ppm) ** (-params.curve_exponent)


def test_the_inverse_recovers_a_static_signal_the_lag_hides():
    """Concentration steps every 20 s: the raw resistance is still far from its target long after
    each step (τ_decay 15.7 s), the inverted one is on it from the first full window."""
    clean = replace(PARAMS.without_noise(), drift_relative=0.0)
    levels = [0.0, 40.0, 5.0, 80.0, 0.0, 20.0]
    conc = lambda t: levels[min(int((t - 1e-9) // 20), len(levels) - 1)]  # noqa: E731
    times, volts = fly(conc, clean, 20 * len(levels))
    got = -features(times, volts, clean)
    raw = np.array([resistance_ohm(v, sensor_type(clean)) for v in volts])
    want = np.array([steady_resistance(conc(t), clean) for t in times])
    settled = np.array([(t % 20) >= 2.0 for t in times])  # a full window inside one level
    assert np.max(np.abs(got[settled] - want[settled]) / want[settled]) < 1e-6
    assert np.max(np.abs(raw[settled] - want[settled]) / want[settled]) > 0.3


def test_ranks_of_the_inverted_readings_follow_the_concentration_not_the_path_history():
    """A robot leaving a plume: the lagged readings still rank the first clean seconds above a
    weak plume later on; the inverted ones rank them as the concentrations do."""
    clean = replace(PARAMS.without_noise(), drift_relative=0.0)
    conc = lambda t: 60.0 if t <= 30 else (0.0 if t <= 45 else 2.0)  # noqa: E731
    times, volts = fly(conc, clean, 70)
    sel = np.array([(32 <= t <= 44) or (60 <= t <= 70) for t in times])
    truth = np.array([conc(t) for t in times])[sel]
    raw_rank = rank_counts(volts[sel])
    inv_rank = rank_counts(features(times, volts, clean)[sel])
    assert np.all(inv_rank[truth == 2.0].min() > inv_rank[truth == 0.0].max())
    assert not np.all(raw_rank[truth == 2.0].min() > raw_rank[truth == 0.0].max())


@settings(max_examples=30, deadline=None)
@given(st.sampled_from([100.0, 500.0, 1500.0, 37.0, 4200.0]), st.integers(0, 2), st.integers(1, 4))
def test_features_rank_the_same_whatever_the_units_r0(baseline_ohm, seed, window):
    """Two units of one type, R0 apart, in the same gas: the same ranks (noise and drift off, so
    the units differ only in R0). Within a constant level the features are equal up to rounding,
    so they are compared at 1e-9 of the unit's scale (rounding must not break ties differently)."""
    clean = replace(PARAMS.without_noise(), drift_relative=0.0)
    rng = np.random.default_rng(seed)
    pulses = rng.uniform(0, 50, 12)
    conc = lambda t: pulses[int(t // 10) % 12]  # noqa: E731
    ref = features(*fly(conc, clean, 120), clean, window)
    other = replace(clean, baseline_ohm=baseline_ohm)
    got = features(*fly(conc, other, 120), other, window)
    snap = lambda f, r0: np.round(f / r0, 9)  # noqa: E731
    np.testing.assert_array_equal(
        rank_counts(snap(got, baseline_ohm), 1.0, True), rank_counts(snap(ref, clean.baseline_ohm), 1.0, True)
    )


def test_mode_none_passes_readings_through_and_calibrated_readings_are_never_inverted():
    inverter = ResponseInverter(ResponseParams(mode="none"), sensor_type(PARAMS))
    assert [inverter.feature(t, v) for t, v in ((1.0, 2.5), (2.0, 2.7))] == [2.5, 2.7]
    assert ResponseParams().mode == "invert"  # the default, for uncalibrated robots
    # a calibrated robot under the default (inverting) params ranks the concentrations themselves
    grid = BeliefGrid(cell_size_m=0.5, free=np.ones((2, 4), dtype=bool))
    occupancy = OccupancyGrid(cell_size_m=0.05, solid=np.zeros((20, 40), dtype=bool))
    table = PredictionTable(cell_size_m=0.5, shape=(2, 4), values=np.eye(8, dtype=np.float32))
    robot = Robot(
        0,
        (0,),
        RobotParams(),
        grid,
        occupancy,
        table,
        SensorParams(calibrated=True),
        np.random.default_rng(0),
        method="belief-sharing",
    )
    assert robot.params.response.mode == "invert"
    conc = np.array([3.0, 0.5, 7.25, 1.0, 2.0])
    times = np.arange(1, 6, dtype=float)
    pose = np.array([0.3, 0.3, 0.0])
    robot.step(Observation(5.0, pose, times, np.tile(pose[:2], (5, 1)), conc), [])
    np.testing.assert_array_equal(robot.method.estimator.measurements, conc)
    with pytest.raises(ValueError, match="response mode"):
        ResponseParams(mode="deconvolve")
    with pytest.raises(ValueError, match="window"):
        ResponseParams(window_readings=0)
