"""The anemometer model: its noise against its params (tolerances from the sample size), the
readout clock across calls, window averaging, the starting threshold, missing wind, seeding,
parameter checks and the running wind estimate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.anemometer import Anemometer, AnemometerParams, AnemometerReadings, WindEstimate, anemometer_rng, mean_wind
from swarm.linkloss import receiver_rng
from swarm.recovery import recovery_rng

Z = 5.0  # standard errors allowed: a fixed seed, and far from a flaky bound
N = 20_000  # readings per statistics test


def steady(k: int, wind=(0.8, -0.6), dt_s: float = 0.1, t0_s: float = 0.0):
    """k samples dt_s apart after t0_s of a constant wind."""
    t = t0_s + dt_s * np.arange(1, k + 1)
    return t, np.tile(np.asarray(wind, dtype=float), (k, 1))


def one_per_sample(params: AnemometerParams, wind=(0.8, -0.6), seed: int = 0) -> AnemometerReadings:
    """N readings of a constant wind, one per sample (the period is the sample spacing)."""
    t, w = steady(N, wind, dt_s=params.period_s)
    readings = Anemometer(params, np.random.default_rng(seed)).read(t, w)
    assert len(readings) == N and np.all(readings.samples == 1)
    return readings


def assert_mean(x: np.ndarray, expected: float, sd: float) -> None:
    assert abs(x.mean() - expected) < Z * sd / math.sqrt(x.size), (x.mean(), expected)


def assert_sd(x: np.ndarray, sd: float) -> None:
    """The sample sd against ``sd``: its standard error for n Gaussian draws is sd/√(2(n−1))."""
    assert abs(x.std(ddof=1) - sd) < Z * sd / math.sqrt(2 * (x.size - 1)), (x.std(ddof=1), sd)


def assert_var(x: np.ndarray, var: float) -> None:
    """The sample variance against ``var``: its standard error √((μ₄ − σ⁴)/n), with the fourth
    central moment μ₄ estimated from the sample (the errors combined are not quite Gaussian)."""
    m4 = np.mean((x - x.mean()) ** 4)
    assert abs(x.var(ddof=1) - var) < Z * math.sqrt((m4 - var**2) / x.size), (x.var(ddof=1), var)


def test_additive_noise_is_per_component_with_sd_noise_mps():
    p = AnemometerParams(noise_mps=0.03, noise_relative=0.0, direction_noise_rad=0.0, period_s=0.1)
    v = one_per_sample(p).velocity_mps
    for c, true in enumerate((0.8, -0.6)):
        assert_mean(v[:, c], true, 0.03)
        assert_sd(v[:, c], 0.03)
    r = np.corrcoef(v[:, 0], v[:, 1])[0, 1]
    assert abs(r) < Z / math.sqrt(N)  # independent components


def test_relative_noise_scales_the_speed_and_leaves_the_direction():
    p = AnemometerParams(noise_mps=0.0, noise_relative=0.05, direction_noise_rad=0.0, period_s=0.1)
    r = one_per_sample(p)
    assert_mean(r.speed_mps / 1.0 - 1.0, 0.0, 0.05)  # |(0.8, −0.6)| = 1
    assert_sd(r.speed_mps, 0.05)
    np.testing.assert_allclose(r.direction_rad, math.atan2(-0.6, 0.8), rtol=0, atol=1e-12)


def test_direction_noise_turns_the_vector_and_leaves_the_speed():
    p = AnemometerParams(noise_mps=0.0, noise_relative=0.0, direction_noise_rad=0.05, period_s=0.1)
    r = one_per_sample(p)
    np.testing.assert_allclose(r.speed_mps, 1.0, rtol=1e-12)
    turn = np.angle(np.exp(1j * (r.direction_rad - math.atan2(-0.6, 0.8))))
    assert_mean(turn, 0.0, 0.05)
    assert_sd(turn, 0.05)


def test_the_default_instrument_matches_its_noise_model():
    """All three errors at once, in the wind's own frame (along, across): the mean is the speed
    shrunk by E[cos] = exp(−σd²/2); the variances follow from the model (docstring of
    AnemometerParams) exactly."""
    p = AnemometerParams(period_s=0.1)
    s, sr, sd, sn = 2.0, p.noise_relative, p.direction_noise_rad, p.noise_mps
    v = one_per_sample(p, wind=(0.0, s)).velocity_mps
    along, across = v[:, 1], -v[:, 0]
    cos1, cos2 = math.exp(-(sd**2) / 2), (1 + math.exp(-2 * sd**2)) / 2
    var_along = s**2 * ((1 + sr**2) * cos2 - cos1**2) + sn**2
    var_across = s**2 * (1 + sr**2) * (1 - cos2) + sn**2
    assert_mean(along, s * cos1, math.sqrt(var_along))
    assert_mean(across, 0.0, math.sqrt(var_across))
    assert_var(along, var_along)
    assert_var(across, var_across)


def test_a_seed_gives_the_same_readings_and_another_seed_others():
    t, w = steady(200)
    a = Anemometer(AnemometerParams(), anemometer_rng(7, 2)).read(t, w)
    b = Anemometer(AnemometerParams(), anemometer_rng(7, 2)).read(t, w)
    c = Anemometer(AnemometerParams(), anemometer_rng(7, 3)).read(t, w)
    assert np.array_equal(a.speed_mps, b.speed_mps) and np.array_equal(a.direction_rad, b.direction_rad)
    assert not np.array_equal(a.speed_mps, c.speed_mps)


def test_the_anemometer_stream_is_its_own():
    """Child (4, robot) of the trial's SeedSequence: none of the trial's streams (trial draws, gas,
    link, each robot's main one: ``SeedSequence(seed).spawn(3 + M)``), nor a link, recovery or
    other robot's anemometer generator."""
    ours = anemometer_rng(11, 1).random(4)
    assert np.array_equal(ours, np.random.default_rng(np.random.SeedSequence(11, spawn_key=(4, 1))).random(4))
    streams = [np.random.default_rng(s) for s in np.random.SeedSequence(11).spawn(3 + 6)]
    for other in (*streams, receiver_rng(11, 1), recovery_rng(11, 1), anemometer_rng(11, 0), anemometer_rng(12, 1)):
        assert not np.array_equal(ours, other.random(4))


def test_one_reading_per_period_across_ragged_calls():
    """Samples every 0.1 s for 30 s, fed in calls of 0 to 13 samples: one reading every 0.5 s
    (at the first sample at or after each multiple), and the very readings of one single call."""
    t, w = steady(300, wind=(0.3, 0.1))
    w = w + np.random.default_rng(5).normal(0, 0.05, w.shape)  # a wind that changes
    whole = Anemometer(AnemometerParams(), np.random.default_rng(3)).read(t, w)
    split = Anemometer(AnemometerParams(), np.random.default_rng(3))
    parts, i, sizes = [], 0, np.random.default_rng(9)
    while i < t.size:
        k = int(sizes.integers(0, 14))
        parts.append(split.read(t[i : i + k], w[i : i + k]))
        i += k
    times = np.concatenate([r.times_s for r in parts])
    np.testing.assert_allclose(times, 0.5 * np.arange(1, 61), rtol=0, atol=1e-9)
    assert np.array_equal(times, whole.times_s)
    assert np.array_equal(np.concatenate([r.speed_mps for r in parts]), whole.speed_mps)
    assert np.array_equal(np.concatenate([r.direction_rad for r in parts]), whole.direction_rad)
    assert np.array_equal(np.concatenate([r.samples for r in parts]), np.full(60, 5))


def test_a_reading_averages_the_true_samples_of_its_window():
    t = 0.1 * np.arange(1, 11)
    w = np.column_stack([np.arange(1.0, 11.0), np.full(10, -0.5)])
    r = Anemometer(AnemometerParams().without_noise(), np.random.default_rng(0)).read(t, w)
    assert len(r) == 2 and np.array_equal(r.samples, [5, 5])
    np.testing.assert_allclose(r.velocity_mps, [[3.0, -0.5], [8.0, -0.5]], rtol=1e-12)
    # the first sample starts the clock: from t = 0.3 s the first window is 0.3 … 0.5 s
    late = Anemometer(AnemometerParams().without_noise(), np.random.default_rng(0)).read(t[2:], w[2:])
    np.testing.assert_allclose(late.velocity_mps, [[4.0, -0.5], [8.0, -0.5]], rtol=1e-12)


def test_below_the_threshold_the_direction_is_unknown():
    p = AnemometerParams(threshold_mps=0.05).without_noise()
    t, w = steady(20, wind=(0.03, 0.0))
    calm = Anemometer(p, np.random.default_rng(0)).read(t, w)
    assert len(calm) == 4 and np.all(np.isnan(calm.direction_rad)) and not calm.known.any()
    np.testing.assert_allclose(calm.speed_mps, 0.03, rtol=1e-12)
    assert np.all(np.isnan(calm.velocity_mps))
    t, w = steady(20, wind=(0.0, 0.05))
    breeze = Anemometer(p, np.random.default_rng(0)).read(t, w)
    np.testing.assert_allclose(breeze.direction_rad, math.pi / 2, rtol=1e-12)


def test_missing_wind_gives_no_readings_and_moves_no_clock():
    a = Anemometer(AnemometerParams(), np.random.default_rng(0))
    t, w = steady(20)
    assert len(a.read(t, None)) == 0
    assert len(a.read(t, np.full((20, 2), np.nan))) == 0  # an older world: no anemometer data
    assert len(a.read(t[:0], np.zeros((0, 2)))) == 0
    r = a.read(t + 2.0, w)  # the clock starts with the first real sample
    np.testing.assert_allclose(r.times_s, [2.5, 3.0, 3.5, 4.0], rtol=0, atol=1e-9)
    assert np.array_equal(r.samples, [5, 5, 5, 5])
    w_gap = w.copy()
    w_gap[7:12] = np.nan  # no data from 0.8 to 1.2 s: those samples are not averaged, and the
    gap = Anemometer(AnemometerParams(), np.random.default_rng(0)).read(t, w_gap)  # 1 s reading waits
    np.testing.assert_allclose(gap.times_s, [0.5, 1.3, 1.5, 2.0], rtol=0, atol=1e-9)
    assert np.array_equal(gap.samples, [5, 3, 2, 5])


@pytest.mark.parametrize(
    "t, w, match",
    [
        (np.array([0.1, 0.1]), np.zeros((2, 2)), "strictly increasing"),
        (np.array([0.1, np.nan]), np.zeros((2, 2)), "finite"),
        (np.array([0.1, 0.2]), np.array([[0.0, np.inf], [0.0, 0.0]]), "finite"),
        (np.array([0.1, 0.2]), np.zeros((3, 2)), "shape"),
    ],
)
def test_bad_samples_are_refused(t, w, match):
    with pytest.raises(ValueError, match=match):
        Anemometer(AnemometerParams(), np.random.default_rng(0)).read(t, w)


def test_time_must_go_forward_across_calls():
    a = Anemometer(AnemometerParams(), np.random.default_rng(0))
    a.read(np.array([0.1, 0.2]), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="also across calls"):
        a.read(np.array([0.2]), np.zeros((1, 2)))


@pytest.mark.parametrize(
    "field, value",
    [
        ("noise_mps", -0.1),
        ("noise_relative", math.nan),
        ("direction_noise_rad", math.inf),
        ("threshold_mps", -1e-3),
        ("period_s", 0.0),
        ("period_s", "0.5"),
        ("noise_mps", True),
    ],
)
def test_bad_params_raise_naming_the_field(field, value):
    with pytest.raises(ValueError, match=f"AnemometerParams.{field}"):
        AnemometerParams(**{field: value})


def test_the_upwind_vector_of_a_constant_wind():
    t, w = steady(200, wind=(0.8, -0.6))
    r = Anemometer(AnemometerParams(), np.random.default_rng(1)).read(t, w)
    est = WindEstimate(window_s=5.0)
    assert est.upwind is None and est.mean_mps is None
    est.update(r)
    assert est.readings == 10  # readings at 15.5 … 20 s
    np.testing.assert_allclose(est.upwind, [-0.8, 0.6], atol=0.05)
    np.testing.assert_allclose(np.linalg.norm(est.upwind), 1.0, rtol=1e-12)
    np.testing.assert_allclose(mean_wind(r, 5.0), est.mean_mps, rtol=1e-12)
    exact = WindEstimate(window_s=5.0)
    exact.update(Anemometer(AnemometerParams().without_noise(), np.random.default_rng(1)).read(t, w))
    np.testing.assert_allclose(exact.upwind, [-0.8, 0.6], rtol=1e-12)
    np.testing.assert_allclose(exact.mean_mps, [0.8, -0.6], rtol=1e-12)


def test_the_estimate_forgets_old_readings_and_calm_has_no_direction():
    p = AnemometerParams().without_noise()
    a, est = Anemometer(p, np.random.default_rng(0)), WindEstimate(window_s=2.0, threshold_mps=p.threshold_mps)
    t, w = steady(50, wind=(1.0, 0.0))
    est.update(a.read(t, w))
    np.testing.assert_allclose(est.upwind, [-1.0, 0.0], rtol=1e-12)
    t2, w2 = steady(50, wind=(0.0, 0.01), t0_s=5.0)  # calm: below the threshold
    calm = a.read(t2, w2)
    est.update(calm)
    assert est.readings == 4 and est.upwind is None
    np.testing.assert_allclose(est.mean_mps, [0.0, 0.0], atol=1e-15)
    assert mean_wind(calm, 2.0, now_s=100.0) is None
    assert mean_wind(AnemometerReadings.empty(), 2.0) is None
    with pytest.raises(ValueError, match="window_s"):
        WindEstimate(window_s=0.0)
