"""The truth's time-varying inflow (``InflowVariation``, ``WorldParams.inflow``): off, the world
is today's bit for bit; on, the filaments move with ``s(t)·R(θ + φ(t))·u`` and the anemometer
sees ``s(t)·R(φ(t))·u`` at each sample's time, deterministically under a seed."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from world_helpers import sheared_channel

from world import filaments
from world.filaments import FilamentState, InflowVariation
from world.geometry import rasterize
from world.physics import InflowVariation as PhysicsInflowVariation
from world.physics import world_params
from world.simulation import World, WorldParams

SPEC, WIND = sheared_channel()
BASE = replace(world_params(SPEC), warm_up_s=6.0)  # the truth's physics, a short warm-up
STARTS = np.array([[1.0, 1.0, 0.0], [1.0, 0.6, 0.0], [1.5, 1.4, np.pi]])
SOURCE = (5.0, 1.0)
CMD = np.array([[0.27, 0.1], [0.2, 0.3], [0.1, -0.2]])
# fast enough to show within a short run: periods of tens of seconds
ON = InflowVariation(speed_amplitude=0.5, speed_period_s=12.0, swing_deg=35.0, swing_period_s=9.0, speed_phase_rad=0.3)


def run(params: WorldParams, seed: int, n_steps: int = 12):
    """A world stepped with mixed step lengths (sub-stepping, prepare_step): its final gas, every
    robot's samples (t, concentration, wind) and the generator's state."""
    w = World(SPEC, WIND, SOURCE, STARTS, np.random.default_rng(seed), params)
    samples = []
    for k in range(n_steps):
        dt = 0.3 if k % 2 == 0 else 0.25
        if k % 3 == 0:
            w.prepare_step(dt)
        w.step(CMD, dt)
        for m in range(w.n_robots):
            s = w.sense(m)
            samples.append((s.sample_t_s, s.concentration_ppm, s.wind_mps))
    return w, samples


def same_gas(a: FilamentState, b: FilamentState) -> bool:
    arrays = ("positions_m", "sigma2_m2", "mass_ppm_m2", "ids")
    scalars = ("meander_rad", "release_accumulator", "time_s", "n_released", "n_removed_outlet", "n_removed_cap")
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in arrays) and all(
        getattr(a, f) == getattr(b, f) for f in scalars
    )


def same_samples(a, b) -> bool:
    return len(a) == len(b) and all(all(np.array_equal(x, y) for x, y in zip(ra, rb)) for ra, rb in zip(a, b))


# ------------------------------------------------------------------------------------------- off
def test_the_default_is_off_everywhere():
    off = InflowVariation()
    assert not off.active and PhysicsInflowVariation is InflowVariation
    assert WorldParams().inflow == off and world_params(SPEC).inflow == off and world_params().inflow == off
    t = np.array([-80.0, 0.0, 13.7, 600.0])
    assert np.array_equal(off.speed_scale(t), np.ones(4)) and np.array_equal(off.swing_rad(t), np.zeros(4))
    # periods and phase alone do not turn it on
    assert not InflowVariation(speed_period_s=7.0, swing_period_s=3.0, speed_phase_rad=1.0).active


def test_off_is_todays_world_bit_for_bit():
    """A world with the inflow off — default, or explicit with other periods — against the steady
    model driven by hand through the calls the world made before the inflow existed (warm-up and
    ``filaments.step`` without the inflow arguments): the same gas, samples and draws."""
    gas, rng = BASE.gas, np.random.default_rng(4)
    grid = rasterize(SPEC)
    ref = filaments.warm_up(WIND, grid, SOURCE, gas, rng, duration_s=BASE.warm_up_s)
    ref_conc = []
    ref_world = World(SPEC, WIND, SOURCE, STARTS, np.random.default_rng(4), BASE)  # only for the robots' poses
    for _ in range(10):
        ref_world.step(CMD, 0.1)
        ref = filaments.step(ref, WIND, grid, SOURCE, gas, rng)
        ref_conc.append(filaments.concentration(ref, ref_world.poses[:, :2], gas))
    for inflow in (InflowVariation(), InflowVariation(speed_period_s=5.0, swing_period_s=2.0, speed_phase_rad=1.0)):
        w = World(SPEC, WIND, SOURCE, STARTS, np.random.default_rng(4), replace(BASE, inflow=inflow))
        conc = []
        for _ in range(10):
            w.step(CMD, 0.1)
            conc.append(np.array([w.sense(m).concentration_ppm[-1] for m in range(3)]))
        assert same_gas(w.gas, ref) and same_gas(w.gas, ref_world.gas)
        assert np.array_equal(np.array(conc), np.array(ref_conc))
        assert w._rng.bit_generator.state == rng.bit_generator.state
    a, sa = run(BASE, 2)
    b, sb = run(replace(BASE, inflow=InflowVariation()), 2)
    assert same_gas(a.gas, b.gas) and same_samples(sa, sb)


def test_a_unit_scale_and_zero_swing_step_is_the_steady_step():
    grid, gas = rasterize(SPEC), BASE.gas
    start = filaments.warm_up(WIND, grid, SOURCE, gas, np.random.default_rng(8), duration_s=2.0)
    r1, r2 = np.random.default_rng(9), np.random.default_rng(9)
    a = filaments.step(start, WIND, grid, SOURCE, gas, r1)
    b = filaments.step(start, WIND, grid, SOURCE, gas, r2, wind_scale=1.0, wind_swing_rad=0.0)
    assert same_gas(a, b) and r1.bit_generator.state == r2.bit_generator.state


# -------------------------------------------------------------------------------------------- on
def test_s_and_phi_at_chosen_times():
    v = InflowVariation(speed_amplitude=0.25, speed_period_s=240.0, swing_deg=30.0, swing_period_s=600.0)
    assert v.active
    assert v.speed_scale(0.0) == 1.0 and v.swing_rad(0.0) == 0.0
    assert float(v.speed_scale(60.0)) == pytest.approx(1.25, abs=1e-15)
    assert float(v.speed_scale(180.0)) == pytest.approx(0.75, abs=1e-15)
    assert float(v.speed_scale(120.0)) == pytest.approx(1.0, abs=1e-15)
    assert float(v.speed_scale(-60.0)) == pytest.approx(0.75, abs=1e-15)  # the warm-up's negative times
    assert float(v.swing_rad(150.0)) == pytest.approx(math.radians(30.0), abs=1e-15)
    assert float(v.swing_rad(450.0)) == pytest.approx(-math.radians(30.0), abs=1e-15)
    assert float(v.swing_rad(300.0)) == pytest.approx(0.0, abs=1e-15)
    phased = replace(v, speed_phase_rad=math.pi / 2)
    assert float(phased.speed_scale(0.0)) == pytest.approx(1.25, abs=1e-15)
    t = np.array([0.0, 60.0, 150.0])
    assert v.speed_scale(t).shape == (3,) and np.allclose(
        v.speed_scale(t), [1.0, 1.25, 1.0 + 0.25 * math.sin(1.25 * math.pi)]
    )
    only_swing = InflowVariation(swing_deg=-10.0)
    assert only_swing.active and np.array_equal(only_swing.speed_scale(t), np.ones(3))


def test_filaments_move_with_the_scaled_and_swung_wind():
    """One filament, no walk, no growth, Euler: its move over a step is s·R(θ + φ)·u·dt, θ the
    meander angle of the state (whose OU update ignores φ)."""
    gas = replace(BASE.gas, diffusivity_m2ps=0.0, width_growth_m2ps=0.0, advection="euler")
    grid = rasterize(SPEC)
    p0 = np.array([[3.0, 1.0]])
    u = WIND.velocity_at(p0)[0]
    start = FilamentState(
        positions_m=p0, sigma2_m2=np.array([0.01]), mass_ppm_m2=np.array([1.0]), ids=np.array([0]), meander_rad=0.1
    )
    scale, swing = 1.5, 0.4
    rng_on, rng_off = np.random.default_rng(0), np.random.default_rng(0)
    on = filaments.step(start, WIND, grid, SOURCE, gas, rng_on, release=False, wind_scale=scale, wind_swing_rad=swing)
    off = filaments.step(start, WIND, grid, SOURCE, gas, rng_off, release=False)
    a = 0.1 + swing
    expected = p0[0] + gas.dt_s * scale * np.array(
        [math.cos(a) * u[0] - math.sin(a) * u[1], math.sin(a) * u[0] + math.cos(a) * u[1]]
    )
    assert np.allclose(on.positions_m[0], expected, rtol=0, atol=1e-14)
    assert not np.allclose(off.positions_m[0], expected, rtol=0, atol=1e-6)
    # the variation draws nothing and leaves the meander's own state alone
    assert rng_on.bit_generator.state == rng_off.bit_generator.state and on.meander_rad == off.meander_rad
    with pytest.raises(ValueError, match="wind_scale"):
        filaments.step(start, WIND, grid, SOURCE, gas, rng_on, wind_scale=0.0)


def test_on_changes_the_plume_and_is_deterministic_under_a_seed():
    on = replace(BASE, inflow=ON)
    a, sa = run(on, 3)
    b, sb = run(on, 3)
    assert same_gas(a.gas, b.gas) and same_samples(sa, sb)
    assert a._rng.bit_generator.state == b._rng.bit_generator.state
    off, so = run(BASE, 3)
    assert not np.array_equal(
        a.gas.positions_m[: min(a.gas.n_live, off.gas.n_live)], off.gas.positions_m[: min(a.gas.n_live, off.gas.n_live)]
    )
    probes = np.column_stack([np.linspace(0.5, 5.5, 40), np.full(40, 1.0)])
    assert not np.array_equal(a.concentration_at(probes), off.concentration_at(probes))
    conc_on = np.concatenate([c for _, c, _ in sa])
    conc_off = np.concatenate([c for _, c, _ in so])
    assert conc_on.shape == conc_off.shape and not np.array_equal(conc_on, conc_off)


def test_the_gas_sees_the_inflow_at_each_sub_steps_mid_time_on_the_worlds_clock():
    """The time convention: the warm-up ends at t = 0 (step k of n at (k + ½ − n)·dt), a world
    sub-step over [t, t + h] sees the inflow at t + h/2."""
    params = replace(BASE, inflow=ON)
    gas, grid, rng = params.gas, rasterize(SPEC), np.random.default_rng(6)
    theta0 = gas.meander_std_rad * float(rng.standard_normal())
    ref = replace(filaments.empty_state(), meander_rad=theta0)
    n = int(round(params.warm_up_s / gas.dt_s))
    for k in range(n):
        t = (k + 0.5 - n) * gas.dt_s
        ref = filaments.step(
            ref,
            WIND,
            grid,
            SOURCE,
            gas,
            rng,
            wind_scale=float(ON.speed_scale(t)),
            wind_swing_rad=float(ON.swing_rad(t)),
        )
    w = World(SPEC, WIND, SOURCE, STARTS, np.random.default_rng(6), params)
    assert same_gas(w.gas, ref)
    h_gas = replace(gas, dt_s=0.25 / 3)  # a 0.25 s step: three sub-steps of 1/12 s
    t = 0.0
    for _ in range(3):
        h = 0.25 / 3
        ref = filaments.step(
            ref,
            WIND,
            grid,
            SOURCE,
            h_gas,
            rng,
            wind_scale=float(ON.speed_scale(t + 0.5 * h)),
            wind_swing_rad=float(ON.swing_rad(t + 0.5 * h)),
        )
        t += h
    w.step(CMD, 0.25)
    assert same_gas(w.gas, ref) and w.t_s == t


def test_the_anemometer_sees_the_modulated_wind_at_each_sample_time():
    w = World(SPEC, WIND, SOURCE, STARTS, np.random.default_rng(1), replace(BASE, inflow=ON))
    for _ in range(4):
        w.step(CMD, 0.3)
    s = w.sense(1)
    assert s.wind_mps.shape == (12, 2)
    u = WIND.velocity_at(s.positions_m)
    scale = 1.0 + 0.5 * np.sin(2 * np.pi * s.sample_t_s / 12.0 + 0.3)
    phi = np.radians(35.0) * np.sin(2 * np.pi * s.sample_t_s / 9.0)
    expected = scale[:, None] * np.column_stack(
        [np.cos(phi) * u[:, 0] - np.sin(phi) * u[:, 1], np.sin(phi) * u[:, 0] + np.cos(phi) * u[:, 1]]
    )
    assert np.allclose(s.wind_mps, expected, rtol=1e-13, atol=1e-15)
    assert np.allclose(np.linalg.norm(s.wind_mps, axis=1), scale * np.linalg.norm(u, axis=1), rtol=1e-13)
    turned = np.arctan2(s.wind_mps[:, 1], s.wind_mps[:, 0]) - np.arctan2(u[:, 1], u[:, 0])
    assert np.allclose(np.angle(np.exp(1j * turned)), phi, atol=1e-12)
    # at one chosen sample time, by hand
    k = 7
    t, (ux, uy) = s.sample_t_s[k], u[k]
    sk, pk = 1.0 + 0.5 * math.sin(2 * math.pi * t / 12.0 + 0.3), math.radians(35.0) * math.sin(2 * math.pi * t / 9.0)
    assert s.wind_mps[k] == pytest.approx(
        [sk * (math.cos(pk) * ux - math.sin(pk) * uy), sk * (math.sin(pk) * ux + math.cos(pk) * uy)], abs=1e-14
    )
    assert s.sample_t_s[k] == pytest.approx(0.8)  # the 8th 0.1 s sub-step


def test_checkpoint_restore_continues_on_the_same_clock():
    params = replace(BASE, inflow=ON)
    a = World(SPEC, WIND, SOURCE, STARTS, np.random.default_rng(5), params)
    for _ in range(5):
        a.step(CMD, 0.3)
    a.prepare_step(0.3)
    snap = a.snapshot()
    b = World(SPEC, WIND, SOURCE, STARTS, np.random.default_rng(99), params)  # another clock and generator
    b.restore(snap)
    assert b.t_s == a.t_s
    for _ in range(4):
        a.step(CMD, 0.3)
        b.step(CMD, 0.3)
    assert same_gas(a.gas, b.gas)
    sa, sb = a.sense(0), b.sense(0)
    assert np.array_equal(sa.sample_t_s, sb.sample_t_s) and np.array_equal(sa.wind_mps, sb.wind_mps)
    assert np.array_equal(sa.concentration_ppm, sb.concentration_ppm)


# ------------------------------------------------------------------------------------ validation
@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"speed_amplitude": -0.1}, "speed_amplitude"),
        ({"speed_amplitude": 1.0}, "speed_amplitude"),
        ({"speed_amplitude": float("nan")}, "speed_amplitude"),
        ({"speed_period_s": 0.0}, "speed_period_s"),
        ({"speed_period_s": -5.0}, "speed_period_s"),
        ({"speed_period_s": float("inf")}, "speed_period_s"),
        ({"swing_deg": 90.5}, "swing_deg"),
        ({"swing_deg": -91.0}, "swing_deg"),
        ({"swing_deg": float("-inf")}, "swing_deg"),
        ({"swing_period_s": 0.0}, "swing_period_s"),
        ({"swing_period_s": float("nan")}, "swing_period_s"),
        ({"speed_phase_rad": float("inf")}, "speed_phase_rad"),
        ({"speed_amplitude": "0.2"}, "speed_amplitude"),
    ],
)
def test_invalid_inflow_variations_name_the_field(kwargs, name):
    with pytest.raises(ValueError, match=f"InflowVariation.{name}"):
        InflowVariation(**kwargs)


def test_the_edges_of_the_valid_ranges():
    InflowVariation(speed_amplitude=0.999, swing_deg=90.0)
    InflowVariation(swing_deg=-90.0, speed_period_s=1e-3, swing_period_s=1e6)
