"""The two simulators agree: with meander off, the filament model's long-time mean along the plume
axis matches the exact plume model (same LBM wind, K = D + γ/2) within 15 %."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from knowledge.mixing import matched_diffusivity_m2ps, matched_plume_model
from tools.mission import assumed_mixing
from world import filaments
from world.flow import bilinear
from world.geometry import rasterize
from world.maps import resolve_map
from world.physics import world_params


def plume_axis(wind, source, arc_lengths_m, step_m=0.01):
    """Points on the streamline through ``source`` at the given distances downstream."""
    p = np.asarray(source, dtype=float)
    out, s, wanted = [], 0.0, list(arc_lengths_m)
    while wanted:
        v = wind.velocity_at(p[None])[0]
        p = p + step_m * v / np.linalg.norm(v)
        s += step_m
        if s >= wanted[0]:
            out.append(p.copy())
            wanted.pop(0)
    return np.array(out)


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, source", [("wind_tunnel", (8.4, 1.0)), ("wind_tunnel", (8.8, 2.0)), ("warehouse", (8.7, 2.0))]
)
def test_filament_mean_matches_plume_model_on_the_axis(builtin_winds, name, source):
    spec = resolve_map(name)
    wind = builtin_winds[name]
    gas = replace(world_params(spec).gas, meander=False)
    axis = plume_axis(wind, source, [0.5, 1.0, 1.5, 2.0, 2.5, 3.0])
    far = np.hypot(*(axis - np.asarray(source)).T) > 0.3  # beyond the source's own cells
    rng = np.random.default_rng(3)
    state = filaments.warm_up(wind, rasterize(spec), source, gas, rng, duration_s=60.0)
    _, series = filaments.simulate(state, wind, rasterize(spec), source, gas, rng, 4000, axis[far])
    model = matched_plume_model(wind, assumed_mixing(gas))
    field = model.forward(source, gas.release_ppm_m2ps)
    predicted = bilinear(field[..., None], model.h, axis[far])[:, 0]
    np.testing.assert_allclose(predicted, series.mean(axis=0), rtol=0.15)


def test_matched_diffusivity_adds_the_meander_only_when_the_gas_meanders(builtin_winds):
    wind = builtin_winds["office"]
    gas = world_params(resolve_map("office")).gas
    plain = matched_diffusivity_m2ps(wind, assumed_mixing(replace(gas, meander=False)))
    assert np.allclose(plain, gas.diffusivity_m2ps + gas.width_growth_m2ps / 2)
    meandering = matched_diffusivity_m2ps(wind, assumed_mixing(gas))
    fluid = ~wind.coarsen(2).solid
    assert (meandering[fluid] >= plain[fluid]).all() and (meandering[fluid] > plain[fluid]).mean() > 0.9


def test_source_strength_gives_the_mixed_concentration_downstream(builtin_winds):
    """Q = C_mix·Φ: far downstream, where the wind_tunnel's gas is fully mixed, the mean is C_mix."""
    spec = resolve_map("wind_tunnel")
    params = world_params(spec, mixed_concentration_ppm=10.0)
    assert params.gas.release_ppm_m2ps == pytest.approx(10.0 * 0.7 * 4.0)
    model = matched_plume_model(builtin_winds["wind_tunnel"], assumed_mixing(params.gas))
    field = model.forward((8.8, 2.0), params.gas.release_ppm_m2ps)
    downstream = field[:, : round(1.0 / model.h)]  # the first metre from the outlet
    assert np.median(downstream[~model.wind.solid[:, : downstream.shape[1]]]) == pytest.approx(10.0, rel=0.05)
    with pytest.raises(ValueError, match="mixed_concentration_ppm"):
        world_params(spec, mixed_concentration_ppm=0.0)
