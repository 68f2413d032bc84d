"""GADEN scenarios as GADEN writes them (docs/maps.md, "GADEN scenarios"): a box that is all wall,
walls several cells thick, outlet cells inside the box, unmarked inlets on interior wall faces, a
3-D flow (tools/gaden_make_real.py) — found, cropped to the building, carved
through its wall ring, imported in every wind format; openings the map cannot hold are counted and
named; the box-shaped example imports as before."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

import tools.gaden_make_real as real  # the generator (a tool: it uses world.gaden's writers)
from tools import gaden_import
from world import gaden
from world.maps import load_map
from world.wind import load_wind

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "configs" / "maps" / "examples"


def _module(name: str):
    """A script of configs/maps/examples loaded by path (the box-shaped example's generator)."""
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


COARSE_M = 0.2  # 55 x 60 x 15 cells: the building of the worked example, faster


@pytest.fixture(scope="module")
def coarse() -> real.Scenario:
    return real.build(COARSE_M)


def run_import(root: Path, out: Path, *extra: str) -> int:
    argv = [str(root), "--height", "0.5", "--out", str(out), "--source-region", real.SOURCE_REGION]
    return gaden_import.main([*argv, "--start-region", real.START_REGION, *extra])


def test_the_scenario_is_built_like_a_real_one(coarse):
    codes = coarse.codes
    faces = [codes[0], codes[-1], codes[:, 0], codes[:, -1], codes[:, :, 0], codes[:, :, -1]]
    assert all((f == gaden.OBSTACLE).all() for f in faces)  # the box is all wall
    assert (codes[:, :2, :] == gaden.OBSTACLE).all()  # the west wall: 0.4 m, 2 cells here
    outlets = np.argwhere(codes == gaden.OUTLET_CELL)
    assert len(outlets) and outlets.min(axis=0).min() > 0  # outlet cells, none on the box
    assert {0, 1} <= set(np.unique(codes[:, 5:-5, 5:-5]).tolist())
    layer = 2  # 0.5 m on 0.2 m cells
    free = codes[layer] == gaden.FREE
    assert np.abs(coarse.w[layer][free]).max() > 0.02  # a 3-D flow: vertical components at robot height
    again = real.build(COARSE_M)
    for a, b in zip((coarse.u, coarse.v, coarse.w), (again.u, again.v, again.w), strict=True):
        np.testing.assert_array_equal(a, b)  # seeded: the same scenario every time


@pytest.mark.parametrize("fmt", gaden.FORMATS)
def test_each_format_imports_with_openings_on_interior_wall_faces(tmp_path, coarse, fmt):
    real.write(tmp_path / "scenario", coarse, fmt)
    out = tmp_path / "out" / "real.toml"
    assert run_import(tmp_path / "scenario", out) == 0
    doc = tomllib.loads(out.read_text())
    # the supply patch on the west wall's inner face (GADEN y -3.0 + 8.0 .. 9.6), the window slab in
    # the east wall (y 1.6 .. 3.6), the door slab in the north wall (x 6.8 .. 8.0)
    assert [(t["wall"], t["start_m"], t["end_m"]) for t in doc["inlets"]] == [("west", 5.0, 6.6)]
    assert 0.5 < doc["inlets"][0]["speed_mps"] <= 0.85
    assert doc["outlets"] == [
        {"wall": "east", "start_m": -1.4, "end_m": 0.6},
        {"wall": "north", "start_m": 2.8, "end_m": 4.0},
    ]
    spec = load_map(out)
    # cropped to the building: one ring of wall cells kept, the mass east of it trimmed
    assert (spec.width_m, spec.height_m) == pytest.approx((9.8, 11.8))
    meta = json.loads(out.with_name("real_gaden.json").read_text())
    assert meta["frame"]["world_origin_in_frame_m"] == [-3.8, -2.8]
    assert meta["building"]["cells_outside_crop"] > 0 and all(meta["building"]["wall_ring"].values())
    assert meta["building"]["interior_inlet_faces"] == 0 and meta["building"]["interior_outlet_cells"] == 0
    assert spec.is_free(-1.7 + 3.8, 1.5 + 2.8)  # the source region's centre, world frame
    wind = load_wind(spec)
    assert gaden.relative_divergence(wind) <= 1e-10
    inflow, outflow = wind.boundary_fluxes_m2ps()
    assert inflow == pytest.approx(outflow, rel=1e-9) and inflow > 0.5
    # the slice is not divergence-free: its vertical exchange is reported, and what the projection did
    assert meta["slice"]["w_exchange_out_m2ps"] > 0.1 * inflow and meta["slice"]["w_exchange_in_m2ps"] > 0
    p = meta["projection"]
    assert p["relative_divergence_before"] > 0.1 and p["relative_divergence_after"] <= 1e-10
    assert p["vertical_sinks_m2ps"] > 0 and p["opening_inflow_m2ps"] == pytest.approx(inflow, rel=1e-6)
    text = out.read_text()
    assert "crop to the building" in text and "vertical exchange" in text


def test_the_formats_give_the_same_map(tmp_path, coarse):
    winds = []
    for fmt in gaden.FORMATS:
        real.write(tmp_path / fmt, coarse, fmt)
        out = tmp_path / f"out_{fmt}" / "real.toml"
        assert run_import(tmp_path / fmt, out) == 0
        doc = tomllib.loads(out.read_text())
        winds.append((doc["inlets"], doc["outlets"], load_wind(load_map(out))))
    for inlets, outlets, wind in winds[1:]:
        assert (inlets[0]["wall"], outlets) == (winds[0][0][0]["wall"], winds[0][1])
        assert inlets[0]["speed_mps"] == pytest.approx(winds[0][0][0]["speed_mps"], rel=1e-5)
        np.testing.assert_allclose(wind.u_face_mps, winds[0][2].u_face_mps, atol=1e-5)


def _interior(coarse: real.Scenario, supply: bool) -> real.Scenario:
    """The coarse scenario with an outlet patch on the partition wall's south face and an air supply
    from the shelf's west face (both inside the building); ``supply`` False: the west supply off."""
    codes, u = coarse.codes.copy(), coarse.u.copy()
    layer = 2
    codes[:, 10:15, 29] = gaden.OUTLET_CELL  # the partition's south row of cells, x 2.0 .. 3.0 m
    u[layer, 29, 41:54] = -0.8  # the cells west of the shelf (x 5.8 .. 6.0 m), flowing away from it
    if not supply:
        u[:, :4, :] = 0.0
        coarse_v = coarse.v.copy()
        coarse_v[:, :4, :] = 0.0
        return real.Scenario(coarse.cell_m, codes, u, coarse_v, coarse.w)
    return real.Scenario(coarse.cell_m, codes, u, coarse.v, coarse.w)


def test_openings_inside_the_building_are_counted_not_imported(tmp_path, coarse):
    real.write(tmp_path / "scenario", _interior(coarse, supply=True), "binary-3.x")
    out = tmp_path / "out" / "real.toml"
    assert run_import(tmp_path / "scenario", out) == 0
    meta = json.loads(out.with_name("real_gaden.json").read_text())
    assert meta["building"]["interior_outlet_cells"] == 5
    assert meta["building"]["interior_inlet_faces"] == 13
    doc = tomllib.loads(out.read_text())
    assert len(doc["inlets"]) == 1 and len(doc["outlets"]) == 2
    assert "Not imported (inside the building, off its boundary): 13 inlet faces, 5 outlet cells" in out.read_text()


def test_no_inlet_on_the_boundary_is_named(tmp_path, coarse, capsys):
    real.write(tmp_path / "scenario", _interior(coarse, supply=False), "binary-2.x")
    rc = run_import(tmp_path / "scenario", tmp_path / "out" / "real.toml")
    err = capsys.readouterr().err
    assert rc == 2 and "no inflow through the building's boundary at z = 0.500 m (layer 2)" in err
    assert "13 inlet faces lie inside the building" in err


def test_the_full_size_scenario_imports_within_10_s(tmp_path):
    """110 x 120 x 30 cells, as the worked example; the import alone (not the scenario's build)."""
    scenario = real.build(0.1)
    assert scenario.codes.shape == (30, 110, 120)
    assert (scenario.codes[:, :4, 60] == gaden.OBSTACLE).all()  # walls 4 cells thick
    real.write(tmp_path / "scenario", scenario, "binary-3.x")
    t0 = time.perf_counter()
    assert run_import(tmp_path / "scenario", tmp_path / "out" / "real.toml") == 0
    assert time.perf_counter() - t0 <= 10.0


@pytest.mark.parametrize("name", ["gaden_real", "gaden_real_cfd"])
def test_the_real_worked_examples_load_with_their_wind(name):
    spec = load_map(EXAMPLES / "gaden_real" / f"{name}.toml")
    assert spec.wind_file is not None and spec.shape == (116, 96)
    assert gaden.relative_divergence(load_wind(spec)) <= 1e-10


def test_the_box_shaped_example_imports_to_the_same_map(tmp_path):
    """The crop and the wall-face openings leave a scenario written as a box as it was: the
    committed example's image is reproduced bit for bit, its wind to round-off (the sparse LU's
    last bits differ between machines; the importer before the crop gives the same arrays here)."""
    example = _module("gaden_make_example")
    root = tmp_path / "room"
    root.mkdir()
    example.scenario(root)
    out = tmp_path / "out" / "gaden_example.toml"
    argv = [str(root), "--height", "0.5", "--out", str(out)]
    assert gaden_import.main([*argv, "--source-region=-2.6,-0.6,-1.4,0.9", "--start-region=2.0,-1.6,4.5,0.8"]) == 0
    committed = EXAMPLES / "gaden_example"
    assert out.with_suffix(".pgm").read_bytes() == committed.with_suffix(".pgm").read_bytes()
    assert out.with_suffix(".yaml").read_bytes() == committed.with_suffix(".yaml").read_bytes()
    with np.load(out.with_name("gaden_example_wind.npz")) as new, np.load(f"{committed}_wind.npz") as old:
        for key in ("cell_size_m", "solid"):
            np.testing.assert_array_equal(new[key], old[key])
        for key in ("u_face_mps", "v_face_mps"):
            np.testing.assert_allclose(new[key], old[key], rtol=0, atol=1e-12)
    assert (
        tomllib.loads(out.read_text())["inlets"] == tomllib.loads(committed.with_suffix(".toml").read_text())["inlets"]
    )


def test_the_generator_writes_and_imports_from_the_command_line(tmp_path):
    out = tmp_path / "map" / "real.toml"
    cmd = [sys.executable, "-m", "tools.gaden_make_real", "--keep", str(tmp_path / "s"), "--out", str(out)]
    done = subprocess.run([*cmd, "--format", "ascii"], cwd=ROOT, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "s" / gaden.OCCUPANCY_FILE).exists() and (tmp_path / "s" / "cell_centers.csv").exists()
    assert out.exists() and out.with_name("real_cfd.toml").exists()


@pytest.mark.slow
def test_belief_sharing_localizes_on_the_real_worked_example(wind_cache_dir):
    from tools.batch import run_mission
    from tools.mission import MissionConfig

    path = EXAMPLES / "gaden_real" / "gaden_real.toml"
    record, _ = run_mission(MissionConfig(map=str(path), seed=0, max_time_s=600.0), cache_dir=wind_cache_dir)
    assert record["error_m"] <= 0.5, record


def test_an_opening_gaden_marks_as_outlet_that_the_cfd_feeds_is_an_inlet(tmp_path, coarse):
    """GADEN's outlets_models names every opening, the doors its CFD run feeds too (its own 10x6
    test scenarios list both doors): the supply slot of the west wall, marked code 2 through the
    wall's inner cell with the wind of the inlet behind it, imports as the same inlet, not an
    outlet, and its cells are not counted as outlet cells left inside."""
    codes, u, v, w = coarse.codes.copy(), coarse.u.copy(), coarse.v.copy(), coarse.w.copy()
    rows = np.flatnonzero(coarse.u[:, 2, :].max(axis=0) > 0.2)  # the supply's y cells, in the first free column
    assert rows.size
    slot = np.zeros(codes.shape, dtype=bool)
    slot[:, 1, rows] = True
    slot &= (coarse.u[:, 2, :] > 0.2)[:, None, :].repeat(codes.shape[1], axis=1)
    codes[slot] = gaden.OUTLET_CELL
    u[slot] = np.broadcast_to(coarse.u[:, 2:3, :], u.shape)[slot]
    marked = real.Scenario(coarse.cell_m, codes, u, v, w)
    real.write(tmp_path / "scenario", marked, gaden.FORMATS[0])
    out = tmp_path / "out"
    assert run_import(tmp_path / "scenario", out) == 0
    doc = tomllib.loads((out / "map.toml").read_text())
    assert [t["wall"] for t in doc["inlets"]] == ["west"]
    assert {o["wall"] for o in doc["outlets"]} == {"east", "north"}
    meta = json.loads((out / "map_gaden.json").read_text())
    assert meta["building"]["interior_outlet_cells"] == 0
