"""GADEN scenarios (docs/maps.md, "GADEN scenarios"): the readers of OccupancyGrid3D.csv and the three
wind formats, built here from the format's specification, the slice, the projection against a known
analytic 3-D flow, the written map in GADEN's (negative) frame, every malformed file's named error, and
a mission on an imported scenario."""

from __future__ import annotations

import json
import math
import struct
import tomllib
from pathlib import Path

import numpy as np
import pytest

from tools import gaden_import
from world import gaden
from world.geometry import rasterize
from world.maps import MapError, load_map
from world.wind import load_imported_wind, load_wind

CELL = 0.1
ORIGIN = (-2.0, -1.5, 0.0)
U0, A = 0.5, 0.04  # u = U0 + A·(x − x_min), w = −A·z: incompressible in 3-D, not in the slice
HEIGHT = 0.25  # layer 2 of cells 0.1 m high; its centre is z = 0.25


def channel(nx=40, ny=20, nz=5, obstacle=False):
    """Codes (NZ, NX, NY): solid south and north walls, a free (open) west column, outlet cells on
    the east column; optionally a 0.6 x 0.6 m block in the middle."""
    codes = np.zeros((nz, nx, ny), dtype=np.int8)
    codes[:, :, 0] = codes[:, :, -1] = gaden.OBSTACLE
    codes[:, -1, 1:-1] = gaden.OUTLET_CELL
    if obstacle:
        codes[:, nx // 2 - 3 : nx // 2 + 3, ny // 2 - 3 : ny // 2 + 3] = gaden.OBSTACLE
    return codes


def analytic_wind(codes, v_amp=0.0):
    """The analytic flow at the cell centres: u = U0 + A·(x − x_min), v = v_amp·sin(2πx/L)·(1 + z),
    w = −A·z (∂u/∂x + ∂w/∂z = 0; v does not vary with y), zero in obstacle cells."""
    nz, nx, ny = codes.shape
    x = (np.arange(nx) + 0.5) * CELL
    z = ORIGIN[2] + (np.arange(nz) + 0.5) * CELL
    u = np.broadcast_to((U0 + A * x)[None, :, None], codes.shape).copy()
    v = np.broadcast_to(
        v_amp * np.sin(2 * np.pi * x / (nx * CELL))[None, :, None] * (1 + z)[:, None, None], codes.shape
    )
    w = np.broadcast_to((-A * z)[:, None, None], codes.shape).copy()
    v = v.copy()
    for c in (u, v, w):
        c[codes == gaden.OBSTACLE] = 0.0
    return u, v, w


def scenario(tmp_path: Path, fmt: str = "binary-3.x", obstacle=False, v_amp=0.0, index=0, **kw) -> Path:
    root = tmp_path / "scenario"
    root.mkdir(exist_ok=True)
    codes = channel(obstacle=obstacle, **kw)
    gaden.write_occupancy(root / gaden.OCCUPANCY_FILE, ORIGIN, CELL, codes)
    gaden.write_wind(root, fmt, index, *analytic_wind(codes, v_amp))
    return root


def run_import(tmp_path, root, *extra, source="0.5,-1.0,1.3,0.2", start="-1.8,-1.2,-1.0,0.2"):
    out = tmp_path / "out" / "imp.toml"
    argv = [
        str(root),
        "--height",
        str(HEIGHT),
        "--out",
        str(out),
        f"--source-region={source}",
        f"--start-region={start}",
    ]
    return gaden_import.main([*argv, *extra]), out


# ------------------------------------------------------------------------------ the formats, byte by byte
def test_hand_written_files_of_each_format_read_back(tmp_path):
    """Tiny files written here with struct/str from the specification (not with gaden.write_*)."""
    nx, ny, nz = 2, 3, 2
    vals = np.arange(nx * ny * nz, dtype=float).reshape(nz, nx, ny)  # [z, x, y]
    head = "#env_min(m) -1 -2 0\n#env_max(m) 0 -0.5 1\n#num_cells 2 3 2\n#cell_size(m) 0.5\n"
    body = "".join(
        "".join(" ".join(str(int(vals[z, x, y]) % 3) for y in range(ny)) + "\n" for x in range(nx)) + ";\n"
        for z in range(nz)
    )
    (tmp_path / gaden.OCCUPANCY_FILE).write_text(head + body)
    occ = gaden.read_occupancy(tmp_path / gaden.OCCUPANCY_FILE)
    assert occ.num_cells == (2, 3, 2) and occ.env_min == (-1.0, -2.0, 0.0)
    np.testing.assert_array_equal(occ.codes, vals.astype(int) % 3)
    linear = [vals[z, x, y] for z in range(nz) for y in range(ny) for x in range(nx)]  # x fastest
    ascii_body = "".join(
        "".join(" ".join(f"{vals[z, x, y]:.1f}" for y in range(ny)) + "\n" for x in range(nx)) + ";\n"
        for z in range(nz)
    )
    binary = struct.pack("<i", 999) + struct.pack(f"<{len(linear)}d", *linear)
    triples = struct.pack("<ii", 3, 1) + b"".join(struct.pack("<3f", t, 2 * t, -t) for t in linear)
    for name, blob in (("ascii", ascii_body.encode()), ("bin", binary)):
        (tmp_path / name).mkdir()
        for s in "UVW":
            (tmp_path / name / f"w_0.csv_{s}").write_bytes(blob)
    (tmp_path / "v3" / "wind").mkdir(parents=True)
    (tmp_path / "v3" / "wind" / "wind_iteration_0").write_bytes(triples)
    for name, fmt in (("ascii", "ascii"), ("bin", "binary-2.x"), ("v3", "binary-3.x")):
        w = gaden.read_wind(tmp_path / name, 0, occ)
        assert w.fmt == fmt
        np.testing.assert_allclose(w.u, vals)
    np.testing.assert_allclose(w.v, 2 * vals)
    np.testing.assert_allclose(w.w, -vals)


@pytest.mark.parametrize("fmt", gaden.FORMATS)
def test_each_format_gives_the_same_slice(tmp_path, fmt):
    root = scenario(tmp_path, fmt, v_amp=0.1)
    occ = gaden.read_occupancy(root / gaden.OCCUPANCY_FILE)
    wind = gaden.read_wind(root, 0, occ)
    sl = gaden.slice_at(occ, wind, HEIGHT)
    assert wind.fmt == fmt and sl.layer == 2 and math.isclose(sl.z_m, 0.25)
    u, v, w = analytic_wind(channel(), 0.1)
    np.testing.assert_allclose(sl.u, u[2].T, atol=1e-6)
    np.testing.assert_allclose(sl.v, v[2].T, atol=1e-6)
    np.testing.assert_allclose(sl.w, w[2].T, atol=1e-6)
    assert sl.codes.shape == (20, 40) and (sl.codes[1:-1, -1] == gaden.OUTLET_CELL).all()


def test_wind_index_picks_the_time_step(tmp_path):
    root = scenario(tmp_path, "binary-2.x", index=3)
    occ = gaden.read_occupancy(root / gaden.OCCUPANCY_FILE)
    assert gaden.read_wind(root, 3, occ).paths[0].name == "wind_at_cell_centers_3.csv_U"
    with pytest.raises(gaden.GadenError, match="wind index 0: missing .indices found: 3"):
        gaden.read_wind(root, 0, occ)


# ------------------------------------------------------------------------------ slice, projection, frame
def test_projection_of_the_analytic_flow_is_the_known_2d_flow(tmp_path):
    """The slice u = U0 + A·x is not divergence-free in 2-D; with the west inflow kept and the east
    outlet at φ = 0 its projection is the uniform u of the first cell, v = 0, and the reported change
    is that difference."""
    rc, out = run_import(tmp_path, scenario(tmp_path))
    assert rc == 0
    spec = load_map(out)
    wind = load_wind(spec)
    free = ~wind.solid
    u_in = U0 + A * 0.5 * CELL
    assert np.allclose(wind.u_face_mps[free[:, 0]], u_in, atol=1e-10)
    assert np.abs(wind.v_face_mps).max() < 1e-10
    assert gaden.relative_divergence(wind) <= 1e-10
    meta = json.loads(out.with_name("imp_gaden.json").read_text())
    # per free row: the inlet face (kept), 39 interior faces (mean of two centres), the outlet face
    # (the east cell's centre value); v is 0 before and after
    before = U0 + A * np.r_[0.5 * CELL, np.arange(1, 40) * CELL, 39.5 * CELL]
    expected = np.sqrt(((before - u_in) ** 2).sum() / (before**2).sum())
    assert meta["projection"]["relative_l2_change"] == pytest.approx(expected, rel=1e-6)
    assert meta["projection"]["mean_angle_change_deg"] < 1e-6
    assert meta["projection"]["relative_divergence_before"] > 1e-3
    assert "relative L2 change" in out.read_text()


def test_frame_obstacle_and_outlets_in_gadens_coordinates(tmp_path):
    rc, out = run_import(tmp_path, scenario(tmp_path, obstacle=True, v_amp=0.1))
    assert rc == 0
    doc = tomllib.loads(out.read_text())
    assert doc["wind"] == "imp_wind.npz" and "GADEN" in out.read_text()
    assert doc["inlets"] == [{"wall": "west", "start_m": -1.4, "end_m": 0.4, "speed_mps": pytest.approx(U0 + A * 0.05)}]
    assert doc["outlets"] == [{"wall": "east", "start_m": -1.4, "end_m": 0.4}]
    spec = load_map(out)
    assert spec.wind_file is not None and (spec.width_m, spec.height_m) == (4.0, 2.0)
    # the 0.6 m block is centred on world (2.0, 1.0), GADEN (0.0, -0.5)
    assert not spec.is_free(2.0, 1.0) and spec.is_free(0.5, 1.0)
    wind = load_wind(spec)
    assert gaden.relative_divergence(wind) <= 1e-10
    solid = wind.solid
    assert np.all(wind.u_face_mps[:, 1:-1][solid[:, :-1] | solid[:, 1:]] == 0)  # no flux into the block
    meta = json.loads(out.with_name("imp_gaden.json").read_text())
    assert meta["frame"]["world_origin_in_frame_m"] == [-2.0, -1.5]
    assert (
        0 < meta["projection"]["relative_l2_change"] < 0.5 and meta["projection"]["relative_divergence_after"] <= 1e-10
    )
    inflow, outflow = wind.boundary_fluxes_m2ps()
    assert inflow == pytest.approx(outflow, rel=1e-9)


def test_content_hash_follows_the_wind_file_and_reimport_is_cached(tmp_path, capsys):
    root = scenario(tmp_path)
    run_import(tmp_path, root)
    spec = load_map(tmp_path / "out" / "imp.toml")
    first = capsys.readouterr().out
    assert "written" in first
    run_import(tmp_path, root)
    assert "reused" in capsys.readouterr().out
    npz = tmp_path / "out" / "imp_wind.npz"
    with np.load(npz) as data:
        arrays = dict(data)
    arrays["u_face_mps"] = arrays["u_face_mps"] * 2
    np.savez(npz, **arrays)
    assert load_map(tmp_path / "out" / "imp.toml").content_hash() != spec.content_hash()
    run_import(tmp_path, root)  # an altered output is rebuilt, not reused
    assert "written" in capsys.readouterr().out
    assert load_map(tmp_path / "out" / "imp.toml").content_hash() == spec.content_hash()


def test_an_altered_wind_file_is_refused_on_load(tmp_path):
    _, out = run_import(tmp_path, scenario(tmp_path, obstacle=True))
    npz = out.with_name("imp_wind.npz")
    with np.load(npz) as data:
        arrays = dict(data)
    arrays["u_face_mps"][5, 10] += 0.1
    np.savez(npz, **arrays)
    spec = load_map(out)
    with pytest.raises(MapError, match="relative divergence"):
        load_imported_wind(spec, rasterize(spec))
    arrays["u_face_mps"] = arrays["u_face_mps"][:, :-1]
    np.savez(npz, **arrays)
    with pytest.raises(MapError, match="does not match the map"):
        load_wind(load_map(out))


def test_gas_and_plume_model_run_on_the_imported_wind(tmp_path):
    from knowledge.plume import PlumeModel, PlumeParams
    from world.filaments import FilamentParams, concentration, warm_up

    _, out = run_import(tmp_path, scenario(tmp_path, obstacle=True, v_amp=0.1))
    spec = load_map(out)
    wind = load_wind(spec)
    grid = rasterize(spec)
    params = FilamentParams()
    state = warm_up(wind, grid, np.array([0.5, 1.0]), params, np.random.default_rng(0), duration_s=8.0)
    assert state.n_live > 0 and np.isfinite(state.positions_m).all()
    downwind = concentration(state, np.array([[1.5, 1.0], [0.5, 1.0]]), params)
    assert downwind[1] > 0 and np.isfinite(downwind).all()
    model = PlumeModel(wind, PlumeParams(cell_size_m=0.1))
    c = model.forward([0.5, 1.0])
    assert np.isfinite(c).all() and c.max() > 0


# ------------------------------------------------------------------------------ malformed files
def _occ_lines(root):
    return (root / gaden.OCCUPANCY_FILE).read_text().splitlines(keepends=True)


OCC_CASES = {
    "truncated": (lambda ls: ls[:-30], "truncated: .* non-empty body lines"),
    "wrong count": (
        lambda ls: ls[:6] + [" ".join(ls[6].split()[:-1]) + "\n"] + ls[7:],
        r"line 7 \(z 0, x 2\): 19 values, expected NY = 20",
    ),
    "bad code": (lambda ls: ls[:5] + [ls[5].replace("1", "3", 1)] + ls[6:], r"holds 3\.0: codes are 0 free"),
    "nan": (lambda ls: ls[:5] + [ls[5].replace("1", "nan", 1)] + ls[6:], "holds nan"),
    "not a number": (lambda ls: ls[:5] + [ls[5].replace("1", "x", 1)] + ls[6:], "not a number"),
    "header": (
        lambda ls: [ls[0], ls[1], "#num_cells 40 20.5 5\n"] + ls[3:],
        "#num_cells must be three positive integers",
    ),
    "env_max": (lambda ls: [ls[0], "#env_max(m) 9 0.5 0.5\n"] + ls[2:], "#env_max X = 9.0"),
    "no closing": (lambda ls: ls[:44] + ["0\n"] + ls[45:], "expected ';' closing layer 0"),
}


@pytest.mark.parametrize("case", sorted(OCC_CASES))
def test_malformed_occupancy_is_named(tmp_path, case):
    root = scenario(tmp_path)
    edit, words = OCC_CASES[case]
    (root / gaden.OCCUPANCY_FILE).write_text("".join(edit(_occ_lines(root))))
    with pytest.raises(gaden.GadenError, match=words) as exc:
        gaden.read_occupancy(root / gaden.OCCUPANCY_FILE)
    assert str(exc.value).startswith(str(root / gaden.OCCUPANCY_FILE))


def _bin_edit(fmt, what):
    def edit(blob: bytes) -> bytes:
        if what == "truncated":
            return blob[:-10]
        if what == "trailing":
            return blob + b"\0\0\0\0"
        if what == "version":
            return (struct.pack("<ii", 2, 0) if fmt == "binary-3.x" else struct.pack("<i", 1000)) + blob[
                8 if fmt == "binary-3.x" else 4 :
            ]
        k = 8 if fmt == "binary-3.x" else 4
        nan = struct.pack("<f" if fmt == "binary-3.x" else "<d", float("nan"))
        return blob[: k + 8 * len(nan)] + nan + blob[k + 9 * len(nan) :]

    return edit


WIND_CASES = [
    ("binary-3.x", "truncated", "truncated: .* bytes, version header"),
    ("binary-3.x", "trailing", "4 bytes beyond"),
    ("binary-3.x", "version", r"unknown version 2\.0"),
    ("binary-3.x", "nan", "1 values are not finite"),
    ("binary-2.x", "truncated", "truncated: .* bytes, marker 999"),
    ("binary-2.x", "trailing", "4 bytes beyond"),
    ("binary-2.x", "version", "unknown binary marker 1000"),
    ("binary-2.x", "nan", "1 values are not finite"),
]


@pytest.mark.parametrize(("fmt", "what", "words"), WIND_CASES)
def test_malformed_binary_wind_is_named(tmp_path, fmt, what, words):
    root = scenario(tmp_path, fmt)
    occ = gaden.read_occupancy(root / gaden.OCCUPANCY_FILE)
    path = gaden.find_wind(root, 0)[1][0]
    path.write_bytes(_bin_edit(fmt, what)(path.read_bytes()))
    with pytest.raises(gaden.GadenError, match=words) as exc:
        gaden.read_wind(root, 0, occ)
    assert str(exc.value).startswith(str(path))


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda t: "nan" + t[t.index(" ") :], "values are not finite"),
        (lambda t: "\n".join(t.splitlines()[:-50]), "truncated"),
        (lambda t: t.replace("\n", " 1\n", 1), "21 values, expected NY = 20"),
    ],
)
def test_malformed_ascii_wind_is_named(tmp_path, edit, words):
    root = scenario(tmp_path, "ascii")
    occ = gaden.read_occupancy(root / gaden.OCCUPANCY_FILE)
    path = gaden.find_wind(root, 0)[1][1]  # the _V file
    path.write_text(edit(path.read_text()))
    with pytest.raises(gaden.GadenError, match=words) as exc:
        gaden.read_wind(root, 0, occ)
    assert str(exc.value).startswith(str(path))


def test_missing_pieces_are_named(tmp_path):
    root = scenario(tmp_path, "binary-2.x")
    occ = gaden.read_occupancy(root / gaden.OCCUPANCY_FILE)
    (root / "wind_at_cell_centers_0.csv_W").unlink()
    with pytest.raises(gaden.GadenError, match="csv_W: .*missing"):
        gaden.read_wind(root, 0, occ)
    with pytest.raises(gaden.GadenError, match=r"height 9\.0 m is outside the grid's z range \[0\.0, 0\.5\)"):
        occ.layer_of(9.0)
    (tmp_path / "empty").mkdir()
    with pytest.raises(gaden.GadenError, match="no wind files"):
        gaden.find_wind(tmp_path / "empty", 0)


def test_cli_exits_2_with_the_named_error(tmp_path, capsys):
    root = scenario(tmp_path, "binary-3.x")
    path = root / "wind" / "wind_iteration_0"
    path.write_bytes(path.read_bytes()[:100])
    rc, _ = run_import(tmp_path, root)
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("world-import-gaden: ") and "wind_iteration_0" in err and "truncated" in err
    rc, _ = run_import(tmp_path, scenario(tmp_path), source="1,1,0,0")
    assert rc == 2 and "--source-region" in capsys.readouterr().err
    rc, _ = run_import(tmp_path, root, "--wind-index", "4")
    assert rc == 2 and "wind_iteration_4: missing" in capsys.readouterr().err


# ------------------------------------------------------------------------------ a mission on it
@pytest.mark.slow
def test_belief_sharing_localizes_on_an_imported_gaden_scenario(tmp_path, wind_cache_dir):
    from tools.batch import run_mission
    from tools.mission import MissionConfig

    nx, ny = 100, 40  # 10 m x 4 m at 0.1 m, GADEN frame from (-2.0, -1.5)
    root = scenario(tmp_path, "binary-3.x", obstacle=True, v_amp=0.05, nx=nx, ny=ny, nz=4)
    rc, out = run_import(tmp_path, root, source="0.0,-1.0,2.0,1.0", start="5.0,-1.0,7.0,1.0")
    assert rc == 0
    record, _ = run_mission(MissionConfig(map=str(out), seed=1, max_time_s=600.0), cache_dir=wind_cache_dir)
    assert record["error_m"] <= 0.5, record


def test_the_worked_example_loads_with_its_wind():
    root = Path(__file__).resolve().parents[2]
    spec = load_map(root / "configs" / "maps" / "examples" / "gaden_example.toml")
    assert spec.wind_file is not None and spec.shape == (50, 80)
    assert gaden.relative_divergence(load_wind(spec)) <= 1e-10
