"""The steady wind (world.wind): divergence-free, obstacle-aware, not potential flow, cached."""

from __future__ import annotations

import logging
import re
from dataclasses import replace

import numpy as np
import pytest
import scipy.ndimage

import world.wind as wind
from world.geometry import rasterize
from world.maps import builtin_map_names, resolve_map
from world.wind import WindParams, load_wind, potential_flow, vorticity_per_s, wind_cache_path

MAPS = builtin_map_names()
U_IN = 0.7


@pytest.fixture(scope="module")
def cache_dir(wind_cache_dir):
    return wind_cache_dir


@pytest.fixture(scope="module")
def fields(builtin_winds):
    """Every built-in map solved once with the default parameters into the session's cache."""
    return builtin_winds


def test_builtin_maps_are_the_expected_ones():
    assert {"wind_tunnel", "office", "warehouse"} <= set(MAPS)


def test_params_are_validated():
    with pytest.raises(ValueError):
        WindParams(eddy_viscosity_m2ps=0.0)
    with pytest.raises(ValueError):
        WindParams(lattice_inlet_speed=0.5)
    p = WindParams()
    assert 60 <= p.reynolds(U_IN, 4.0) <= 200
    assert p.tau(U_IN, 0.05) > 0.5


def test_too_small_viscosity_is_refused():
    grid = rasterize(resolve_map("office"))
    with pytest.raises(ValueError, match="too close"):
        wind.solve_wind(grid, WindParams(eddy_viscosity_m2ps=1e-5))


@pytest.mark.slow
@pytest.mark.parametrize("name", MAPS)
def test_discretely_divergence_free(fields, name):
    f = fields[name]
    h = f.cell_size_m
    assert np.abs(f.divergence_per_s()).max() * h / U_IN < 1e-8


@pytest.mark.slow
@pytest.mark.parametrize("name", MAPS)
def test_no_flow_into_or_inside_obstacles(fields, name):
    f = fields[name]
    s = f.solid
    assert s.any()
    u, v = f.u_face_mps, f.v_face_mps
    touch_u = np.zeros(u.shape, bool)
    touch_u[:, :-1] |= s
    touch_u[:, 1:] |= s
    touch_v = np.zeros(v.shape, bool)
    touch_v[:-1, :] |= s
    touch_v[1:, :] |= s
    assert np.all(u[touch_u] == 0.0) and np.all(v[touch_v] == 0.0)
    assert np.all(f.cell_velocity_mps()[s] == 0.0)
    grid = rasterize(resolve_map(name))
    # wall faces of the outer boundary carry nothing either
    assert np.all(u[:, 0][grid.west_kind == 0] == 0) and np.all(u[:, -1][grid.east_kind == 0] == 0)
    assert np.all(v[0, :][grid.south_kind == 0] == 0) and np.all(v[-1, :][grid.north_kind == 0] == 0)


@pytest.mark.slow
@pytest.mark.parametrize("name", MAPS)
def test_inflow_matches_inlets_and_outflow(fields, name):
    spec = resolve_map(name)
    inflow, outflow = fields[name].boundary_fluxes_m2ps()
    expected = sum(op.speed_mps * op.length_m for op in spec.inlets)
    assert inflow == pytest.approx(expected, rel=1e-9)
    assert outflow == pytest.approx(inflow, rel=0.01)


@pytest.mark.slow
def test_recirculation_behind_the_south_wall_of_the_wind_tunnel(fields):
    """Mean flow is westward; in the lee of the south-attached wall (x 4.25–6.75 m, below
    y 1.5 m) a connected patch of cells flows east, against it."""
    f = fields["wind_tunnel"]
    vel = f.cell_velocity_mps()
    h = f.cell_size_m
    x = (np.arange(f.shape[1]) + 0.5) * h
    y = (np.arange(f.shape[0]) + 0.5) * h
    lee = (x[None, :] > 4.25) & (x[None, :] < 6.75) & (y[:, None] < 1.5)
    reversed_ = lee & (vel[..., 0] > 0.05 * U_IN)
    labels, n = scipy.ndimage.label(reversed_)
    biggest = np.bincount(labels.ravel())[1:].max() if n else 0
    assert biggest >= 20
    assert vel[..., 0][lee].max() > 0.2 * U_IN


@pytest.mark.slow
@pytest.mark.parametrize("name", MAPS)
def test_not_potential_flow(fields, name):
    """Potential flow has zero vorticity at every node among four fluid cells; the wind has a lot,
    and differs from the potential flow by much more than round-off."""
    f = fields[name]
    grid = rasterize(resolve_map(name))
    p = potential_flow(grid)
    fluid4 = ~(f.solid[:-1, :-1] | f.solid[1:, :-1] | f.solid[:-1, 1:] | f.solid[1:, 1:])
    w_wind = np.abs(vorticity_per_s(f))[fluid4]
    w_pot = np.abs(vorticity_per_s(p))[fluid4]
    assert w_pot.max() < 1e-8
    assert np.median(w_wind) > 0.05 and w_wind.max() > 2.0
    diff = np.linalg.norm(f.cell_velocity_mps() - p.cell_velocity_mps()) / np.linalg.norm(p.cell_velocity_mps())
    assert diff > 0.2


@pytest.mark.slow
def test_jet_through_the_wind_tunnel_gap(fields):
    """The flow over the south wall (x 6.75–7.25 m, gap y 2.5–4 m) is a jet faster than twice the
    inlet speed, peaking inside the gap with no-slip shear layers on both sides; potential flow
    instead peaks at the wall tip and slips along the north wall."""
    f = fields["wind_tunnel"]
    h = f.cell_size_m
    i = int(7.0 / h)
    gap = slice(int(round(2.5 / h)), int(round(4.0 / h)))
    wind_profile = f.speed_mps()[gap, i]
    pot_profile = potential_flow(rasterize(resolve_map("wind_tunnel"))).speed_mps()[gap, i]
    assert wind_profile.max() > 2.0 * U_IN
    k = int(wind_profile.argmax())
    assert 3 <= k <= wind_profile.size - 4
    assert wind_profile[0] < 0.45 * wind_profile.max() and wind_profile[-1] < 0.45 * wind_profile.max()
    assert int(pot_profile.argmax()) == 0
    assert pot_profile[-1] > 0.45 * pot_profile.max()


@pytest.mark.slow
def test_second_load_comes_from_disk(fields, cache_dir, monkeypatch):
    spec = resolve_map("office")

    def boom(*args, **kwargs):
        raise AssertionError("solve_wind called despite a valid cache file")

    monkeypatch.setattr(wind, "solve_wind", boom)
    again = load_wind(spec, cache_dir=cache_dir)
    first = fields["office"]
    assert np.array_equal(again.u_face_mps, first.u_face_mps)
    assert np.array_equal(again.v_face_mps, first.v_face_mps)
    assert np.array_equal(again.solid, first.solid)
    assert again.cell_size_m == first.cell_size_m


def _counting_solver(monkeypatch):
    calls = []
    real = wind.solve_wind

    def counting(grid, params):
        calls.append(params)
        return real(grid, params)

    monkeypatch.setattr(wind, "solve_wind", counting)
    return calls


SMALL_MAP = """schema_version = 1
name = "small_duct"
description = "a 2 m x 1 m duct with one block: the cache tests' cheap solve"
[area]
width_m = 2.0
height_m = 1.0
cell_size_m = 0.1
[[obstacles]]
x_min_m = 0.8
y_min_m = 0.0
x_max_m = 1.0
y_max_m = 0.5
[[inlets]]
wall = "east"
start_m = 0.0
end_m = 1.0
speed_mps = 0.5
[[outlets]]
wall = "west"
start_m = 0.0
end_m = 1.0
[source_region]
x_min_m = 1.5
y_min_m = 0.2
x_max_m = 1.8
y_max_m = 0.8
[start_region]
x_min_m = 0.2
y_min_m = 0.2
x_max_m = 0.5
y_max_m = 0.8
"""


def _small_map(tmp_path):
    from world.maps import load_map

    path = tmp_path / "small_duct.toml"
    path.write_text(SMALL_MAP)
    return load_map(path)


@pytest.mark.parametrize("damage", ["truncate", "flip"])
def test_damaged_cache_file_is_rebuilt(tmp_path, monkeypatch, damage):
    spec, cache_dir = _small_map(tmp_path), tmp_path / "cache"
    good = load_wind(spec, cache_dir=cache_dir)  # solved once, written to the cache
    path = wind_cache_path(spec, WindParams(), cache_dir)
    data = bytearray(path.read_bytes())
    if damage == "truncate":
        data = data[: len(data) // 2]
    else:
        data[len(data) // 2] ^= 0xFF  # inside the u_face array payload
    path.write_bytes(bytes(data))
    calls = _counting_solver(monkeypatch)
    rebuilt = load_wind(spec, cache_dir=cache_dir)
    assert len(calls) == 1
    assert np.array_equal(rebuilt.u_face_mps, good.u_face_mps)
    # and the rebuilt file is good again
    monkeypatch.setattr(wind, "solve_wind", lambda *a, **k: (_ for _ in ()).throw(AssertionError))
    assert np.array_equal(load_wind(spec, cache_dir=cache_dir).v_face_mps, good.v_face_mps)


def test_file_made_for_other_params_is_not_used(tmp_path, monkeypatch):
    spec, cache_dir = _small_map(tmp_path), tmp_path / "cache"
    load_wind(spec, cache_dir=cache_dir)
    other = WindParams(tolerance=1e-5)
    assert wind_cache_path(spec, other, cache_dir) != wind_cache_path(spec, WindParams(), cache_dir)
    # plant the default-params file under the other params' name: its stored key gives it away
    wind_cache_path(spec, other, cache_dir).write_bytes(wind_cache_path(spec, WindParams(), cache_dir).read_bytes())
    calls = _counting_solver(monkeypatch)
    load_wind(spec, other, cache_dir=cache_dir)
    assert calls == [other]


def test_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("GSL_SWARM_CACHE", str(tmp_path))
    spec = resolve_map("office")
    assert wind_cache_path(spec).parent == tmp_path / "wind"
    assert wind_cache_path(spec, cache_dir=tmp_path / "x").parent == tmp_path / "x" / "wind"
    assert wind_cache_path(spec, replace(WindParams(), max_steps=7)) != wind_cache_path(spec)


def test_a_cache_miss_logs_its_solve_and_a_hit_is_quiet(tmp_path, monkeypatch, caplog):
    """The first run's solve is announced at INFO (command lines show it) with its duration;
    a load from the cache logs nothing at INFO."""
    monkeypatch.setattr(wind, "solve_wind", lambda grid, params: potential_flow(grid))  # no LBM here
    spec = resolve_map("office")
    with caplog.at_level(logging.INFO, logger="world.wind"):
        load_wind(spec, cache_dir=tmp_path)
    lines = [r.getMessage() for r in caplog.records if r.levelno == logging.INFO]
    assert lines[0] == "solving the wind of map 'office' (first run, cached afterwards) ..."
    assert re.fullmatch(r"wind of map 'office' solved and stored at .+ in \d+\.\d s", lines[-1])
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="world.wind"):
        load_wind(spec, cache_dir=tmp_path)
    assert not [r for r in caplog.records if r.levelno >= logging.INFO]
