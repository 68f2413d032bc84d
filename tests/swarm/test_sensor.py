"""The MOX sensor model: clean-air levels, lag time constants, dt-consistency, readout clock,
calibrated mode, seeding and config errors."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from swarm.errors import ConfigError
from swarm.sensor import MoxSensor, SensorParams, load_sensor_params, sensor_init, sensor_update, target_ratio

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "sensors" / "tgs2620.toml"


def ratio_from_v(volts, params: SensorParams):
    """Invert the circuit: Rs/R0 from the load voltage (no drift)."""
    return params.load_ohm * (params.supply_v - volts) / volts / params.baseline_ohm


@pytest.mark.parametrize("baseline_ohm, expected_v", [(100.0, 4.545), (500.0, 3.333), (1500.0, 2.000)])
def test_clean_air_output(baseline_ohm, expected_v):
    params = load_sensor_params(CONFIG, baseline_ohm=baseline_ohm)
    assert params.clean_air_v() == pytest.approx(expected_v, abs=1e-3)
    readings = MoxSensor(params.without_noise(), np.random.default_rng(0)).feed(np.arange(1, 51) * 0.1, np.zeros(50))
    np.testing.assert_allclose(readings.values, expected_v, atol=1e-3)
    # with noise on, the mean stays there (background noise is clipped at 0 ppm, so slightly above)
    noisy = MoxSensor(params, np.random.default_rng(1)).feed(np.arange(1, 601) * 0.1, np.zeros(600))
    assert abs(noisy.values.mean() - expected_v) < 0.05


def test_output_rises_with_gas():
    params = SensorParams(baseline_ohm=500.0).without_noise()
    concentration = np.array([0.0, 1.0, 10.0, 100.0, 1000.0])
    volts = (
        params.supply_v
        * params.load_ohm
        / (params.load_ohm + params.baseline_ohm * target_ratio(concentration, params))
    )
    assert np.all(np.diff(volts) > 0)


def test_step_response_time_constants():
    params = SensorParams(baseline_ohm=500.0).without_noise()
    dt_s = 0.01
    times = np.arange(1, 10001) * dt_s  # 100 s
    concentration = np.where(times <= 50.0 + 1e-9, 100.0, 0.0)
    state = sensor_init(params, np.random.default_rng(0))
    ratios = []
    for t, c in zip(times, concentration):
        state, _ = sensor_update(state, np.array([t]), np.array([c]), params, np.random.default_rng(0))
        ratios.append(state.ratio)
    ratios = np.array(ratios)
    low = float(target_ratio(100.0, params))
    # gas arrives at the first sample's interval (the first sample only starts the clock)
    rise = (1.0 - ratios) / (1.0 - low)
    at_tau_rise = np.searchsorted(times, dt_s + params.tau_rise_s - 1e-9)
    assert rise[at_tau_rise] == pytest.approx(1.0 - math.exp(-1.0), abs=2e-3)
    fall = (ratios - low) / (1.0 - low)
    at_tau_decay = np.searchsorted(times, 50.0 + params.tau_decay_s - 1e-9)
    assert fall[at_tau_decay] == pytest.approx(1.0 - math.exp(-1.0), abs=2e-3)


def test_dt_consistency():
    params = SensorParams(baseline_ohm=1500.0).without_noise()

    def run(dt_s: float):
        times = np.arange(1, int(round(60.0 / dt_s)) + 1) * dt_s
        # piecewise constant on (a, b] intervals whose ends are on both grids
        concentration = np.select(
            [times <= 5.0 + 1e-9, times <= 12.0 + 1e-9, times <= 30.0 + 1e-9], [0.0, 40.0, 3.0], 0.0
        )
        return MoxSensor(params, np.random.default_rng(0)).feed(times, concentration)

    coarse, fine = run(0.1), run(0.05)
    np.testing.assert_allclose(coarse.times_s, fine.times_s, atol=1e-9)
    np.testing.assert_allclose(coarse.values, fine.values, rtol=0, atol=1e-12)
    assert coarse.values.max() > 3.0


def test_readout_clock_and_sample_indices():
    params = SensorParams()
    times = np.arange(1, 101) * 0.1  # 0.1 .. 10.0 s
    readings = MoxSensor(params, np.random.default_rng(0)).feed(times, np.zeros(100))
    np.testing.assert_allclose(readings.times_s, np.arange(1, 11) * 1.0)
    np.testing.assert_array_equal(readings.sample_index, np.arange(9, 100, 10))
    np.testing.assert_allclose(times[readings.sample_index], readings.times_s)
    assert readings.unit == "V"

    # split across calls: indices are per call, readings continue on the same clock
    sensor = MoxSensor(params, np.random.default_rng(0))
    first = sensor.feed(times[:15], np.zeros(15))
    second = sensor.feed(times[15:], np.zeros(85))
    np.testing.assert_array_equal(first.sample_index, [9])
    np.testing.assert_array_equal(second.sample_index, np.arange(4, 85, 10))
    np.testing.assert_array_equal(np.concatenate([first.values, second.values]), readings.values)

    # irregular samples: a reading at the first sample at or after each whole second
    irregular = MoxSensor(params, np.random.default_rng(0)).feed(np.array([0.0, 0.7, 1.3, 1.9, 2.0, 3.5]), np.zeros(6))
    np.testing.assert_allclose(irregular.times_s, [0.0, 1.3, 2.0, 3.5])
    np.testing.assert_array_equal(irregular.sample_index, [0, 2, 4, 5])


def test_calibrated_mode_returns_true_concentration():
    params = replace(load_sensor_params(CONFIG), calibrated=True)
    times = np.arange(1, 51) * 0.1
    concentration = np.linspace(0.0, 49.0, 50)
    readings = MoxSensor(params, np.random.default_rng(0)).feed(times, concentration)
    assert readings.unit == "ppm"
    np.testing.assert_array_equal(readings.values, concentration[readings.sample_index])
    np.testing.assert_array_equal(readings.sample_index, [9, 19, 29, 39, 49])


def test_same_seed_same_readings_and_chunking_does_not_matter():
    params = SensorParams(baseline_ohm=100.0)
    rng = np.random.default_rng(3)
    times = np.arange(1, 301) * 0.1
    concentration = rng.lognormal(0.0, 1.0, 300)
    a = MoxSensor(params, np.random.default_rng(42)).feed(times, concentration)
    b = MoxSensor(params, np.random.default_rng(42)).feed(times, concentration)
    np.testing.assert_array_equal(a.values, b.values)
    sensor = MoxSensor(params, np.random.default_rng(42))
    chunked = np.concatenate([sensor.feed(times[i : i + 7], concentration[i : i + 7]).values for i in range(0, 300, 7)])
    np.testing.assert_array_equal(chunked, a.values)
    other = MoxSensor(params, np.random.default_rng(43)).feed(times, concentration)
    assert not np.array_equal(other.values, a.values)


def test_noise_off_lag_is_independent_of_baseline():
    times = np.arange(1, 201) * 0.1
    concentration = np.random.default_rng(0).lognormal(1.0, 1.0, 200)
    ratios = []
    for baseline_ohm in (100.0, 500.0, 1500.0):
        params = SensorParams(baseline_ohm=baseline_ohm).without_noise()
        readings = MoxSensor(params, np.random.default_rng(0)).feed(times, concentration)
        ratios.append(ratio_from_v(readings.values, params))
    np.testing.assert_allclose(ratios[1], ratios[0], rtol=1e-9)
    np.testing.assert_allclose(ratios[2], ratios[0], rtol=1e-9)


def test_bad_samples_are_rejected():
    sensor = MoxSensor(SensorParams(), np.random.default_rng(0))
    sensor.feed(np.array([0.1, 0.2]), np.zeros(2))
    with pytest.raises(ValueError):
        sensor.feed(np.array([0.2]), np.zeros(1))
    with pytest.raises(ValueError):
        sensor.feed(np.array([0.3]), np.array([-1.0]))


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "sensor.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "old, new, key",
    [
        ("tau_rise_s = 2.96", "tau_rise_s = 2.96\ntau_fall_s = 3.0", "dynamics.tau_fall_s"),
        ("tau_rise_s = 2.96", "tau_rise_s = -1.0", "dynamics.tau_rise_s"),
        ("load_ohm = 1000.0", 'load_ohm = "1k"', "circuit.load_ohm"),
        ("calibrated = false", "calibrated = 0", "readout.calibrated"),
        ("output_v = 0.002\n", "", "noise.output_v"),
        ("schema_version = 1", "schema_version = 2", "schema_version"),
        ('name = "tgs2620"', 'name = "tgs2620"\ncolour = "red"', "colour"),
    ],
)
def test_config_errors_name_file_and_key(tmp_path, old, new, key):
    text = CONFIG.read_text()
    assert old in text
    path = write(tmp_path, text.replace(old, new, 1))
    with pytest.raises(ConfigError) as info:
        load_sensor_params(path)
    assert info.value.key == key
    assert info.value.path == str(path)
    assert str(path) in str(info.value) and key in str(info.value)


def test_config_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(ConfigError, match="<file>"):
        load_sensor_params(tmp_path / "absent.toml")
    with pytest.raises(ConfigError, match="<toml>"):
        load_sensor_params(write(tmp_path, "schema_version = = 1"))


def test_config_round_trip_and_override():
    params = load_sensor_params(CONFIG, baseline_ohm=1500.0)
    assert params == SensorParams(baseline_ohm=1500.0)
    with pytest.raises(ConfigError) as info:
        load_sensor_params(CONFIG, baseline_ohm=-5.0)
    assert info.value.key == "circuit.baseline_ohm"
