"""world-import-cfd (tools/cfd_import.py, docs/maps.md "Raw CFD"): a ParaView cell-centres CSV (any
column order, quoted header, extra columns) and a GADEN occupancy; points averaged per cell, empty
free cells filled from the nearest cell and counted, then the GADEN import's slice and projection;
malformed files named, exit 2."""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

import tools.gaden_make_real as real  # the generator of the worked example
from tools import cfd_import, gaden_import
from world import gaden
from world.maps import load_map
from world.wind import load_wind

EXAMPLES = Path(__file__).resolve().parents[2] / "configs" / "maps" / "examples"


def _tiny_occupancy(tmp_path: Path) -> gaden.Occupancy3D:
    codes = np.zeros((1, 3, 2), dtype=np.int8)  # (NZ, NX, NY)
    codes[0, 2, 1] = gaden.OBSTACLE
    gaden.write_occupancy(tmp_path / gaden.OCCUPANCY_FILE, (-1.0, 0.0, 0.0), 0.5, codes)
    return gaden.read_occupancy(tmp_path / gaden.OCCUPANCY_FILE)


def test_points_are_averaged_per_cell_and_empty_cells_filled(tmp_path):
    occ = _tiny_occupancy(tmp_path)
    csv = tmp_path / "cells.csv"
    # columns shuffled, header quoted, a pressure column; two points in cell (x 0, y 0), one in
    # (x 1, y 0), one in the obstacle (x 2, y 1), one outside the grid; (x 0, y 1) and the others none
    csv.write_text(
        '"Points:1","U:2","p","U:0","Points:0","U:1","Points:2"\n'
        "0.1,0.0,7,1.0,-0.9,0.0,0.2\n"
        "0.4,0.0,7,3.0,-0.6,2.0,0.3\n"
        "0.2,0.0,7,5.0,-0.3,0.0,0.1\n"
        "0.7,0.0,7,9.0,0.2,9.0,0.1\n"
        "0.2,0.0,7,9.0,4.0,9.0,0.1\n"
    )
    points, vel, _ = cfd_import.read_cell_centers(csv)
    np.testing.assert_allclose(points[0], [-0.9, 0.1, 0.2])
    np.testing.assert_allclose(vel[1], [3.0, 2.0, 0.0])
    u, v, w, stats = cfd_import.cell_wind(occ, points, vel)
    assert u[0, 0, 0] == pytest.approx(2.0) and v[0, 0, 0] == pytest.approx(1.0)  # the mean, not the last
    assert u[0, 1, 0] == pytest.approx(5.0)
    assert u[0, 2, 1] == 0.0  # obstacle
    assert u[0, 0, 1] == pytest.approx(2.0)  # filled from its nearest cell that got points, (x 0, y 0)
    assert stats == {
        "points": 5,
        "points_outside_grid": 1,
        "points_in_obstacle_cells": 1,
        "cells_averaged": 2,
        "cells_filled_from_nearest": 3,
        "most_points_in_a_cell": 2,
    }


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ('"U:0","U:1","Points:0","Points:1","Points:2"\n1,2,3,4,5\n', "no column U:2"),
        ("U:0,U:1,U:2,Points:0,Points:1,Points:2\n1,2,3,4,x,6\n", "not a table of numbers"),
        ("U:0,U:1,U:2,Points:0,Points:1,Points:2\n1,2,3,4,5,6\n1,nan,3,4,5,6\n", "not finite .first: line 3"),
        ("U:0,U:1,U:2,Points:0,Points:1,Points:2\n", "no data rows"),
        ("", "empty"),
    ],
)
def test_malformed_csv_is_named_and_exits_2(tmp_path, capsys, text, words):
    _tiny_occupancy(tmp_path)
    csv = tmp_path / "cells.csv"
    csv.write_text(text)
    argv = [str(csv), "--occupancy", str(tmp_path / gaden.OCCUPANCY_FILE), "--height", "0.1"]
    regions = ["--source-region", "-1,0,-0.5,0.5", "--start-region", "-0.5,0,0,0.5"]
    rc = cfd_import.main([*argv, "--out", str(tmp_path / "m.toml"), *regions])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("world-import-cfd: ") and str(csv) in err
    assert re.search(words, err), err


def test_the_real_scenarios_cfd_imports_like_its_gaden_export(tmp_path, capsys):
    scenario = real.build(0.2)
    real.write(tmp_path / "gaden", scenario, "binary-3.x")
    rows = real.write_cell_centers(tmp_path / "cells.csv", scenario)
    regions = ["--source-region", real.SOURCE_REGION, "--start-region", real.START_REGION]
    out = tmp_path / "cfd" / "real.toml"
    occupancy = str(tmp_path / "gaden" / gaden.OCCUPANCY_FILE)
    argv = [str(tmp_path / "cells.csv"), "--occupancy", occupancy, "--height", "0.5", "--out", str(out)]
    assert cfd_import.main([*argv, *regions]) == 0
    printed = capsys.readouterr().out
    assert "free cells got none and took the nearest cell's wind" in printed
    ref = tmp_path / "ref" / "real.toml"
    assert gaden_import.main([str(tmp_path / "gaden"), "--height", "0.5", "--out", str(ref), *regions]) == 0
    doc, ref_doc = tomllib.loads(out.read_text()), tomllib.loads(ref.read_text())
    assert doc["outlets"] == ref_doc["outlets"] and [i["wall"] for i in doc["inlets"]] == ["west"]
    # the same supply, to a cell at its ends (where the points' jitter decides the threshold)
    for key in ("start_m", "end_m"):
        assert doc["inlets"][0][key] == pytest.approx(ref_doc["inlets"][0][key], abs=0.2 + 1e-9)
    meta = json.loads(out.with_name("real_gaden.json").read_text())
    fluid = int(np.count_nonzero(scenario.codes != gaden.OBSTACLE))
    assert meta["cfd"]["points"] == rows and meta["wind_format"] == "paraview-csv"
    assert meta["cfd"]["cells_averaged"] + meta["cfd"]["cells_filled_from_nearest"] == fluid
    assert 0 < meta["cfd"]["cells_filled_from_nearest"] < fluid // 2 and meta["cfd"]["most_points_in_a_cell"] == 3
    assert "a CFD export by world-import-cfd" in out.read_text()
    wind, ref_wind = load_wind(load_map(out)), load_wind(load_map(ref))
    assert gaden.relative_divergence(wind) <= 1e-10
    # the same flow, less the points' jitter and the filled cells' nearest-neighbour wind
    diff = np.linalg.norm(wind.u_face_mps - ref_wind.u_face_mps) / np.linalg.norm(ref_wind.u_face_mps)
    assert diff < 0.3


def test_negative_regions_parse_and_help_shows_defaults():
    parser = cfd_import.build_parser()
    args = parser.parse_args(
        ["c.csv", "--occupancy", "o.csv", "--height", "0.5", "--out", "m.toml"]
        + ["--source-region", "-3.2,0.6,-0.2,2.4", "--start-region", "-1,-1,0,0"]
    )
    assert args.source_region == "-3.2,0.6,-0.2,2.4" and args.start_region == "-1,-1,0,0"
    assert "ParaView" in parser.format_help()
