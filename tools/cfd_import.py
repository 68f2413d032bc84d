"""world-import-cfd: turn a raw CFD run (a ParaView "Cell Centers" CSV export of an OpenFOAM case, the
input GADEN's preprocessing reads) and a GADEN occupancy into a map this project loads, with the
wind read from file (docs/maps.md, "GADEN scenarios", "Raw CFD").

    world-import-cfd CELL_CENTERS.csv --occupancy OccupancyGrid3D.csv --height 0.5 --out my_map.toml \\
        --source-region X0,Y0,X1,Y1 --start-region X0,Y0,X1,Y1

The CFD points are averaged per occupancy cell (not the last point wins); free cells that get no
point take the wind of the nearest cell that got one (counted); then the same slice, crop to the
building, openings and projection as world-import-gaden, and the same files next to ``--out``.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import sys
from pathlib import Path

import numpy as np

from tools import gaden_import
from tools.cli import ArgumentParser
from world import gaden
from world.cache import content_key

IMPORTER_VERSION = "cfd-import-1"
VELOCITY = ("U:0", "U:1", "U:2")
POINTS = ("Points:0", "Points:1", "Points:2")


def read_cell_centers(path: Path) -> tuple[np.ndarray, np.ndarray, str]:
    """(points (N, 3) in m, velocities (N, 3) in m/s, sha256) of a ParaView cell-centres CSV: a header
    naming U:0..2 and Points:0..2 in any order, quoted or not, other columns ignored."""
    try:
        blob = path.read_bytes()
    except OSError as exc:
        raise gaden.GadenError(path, f"cannot read: {exc.strerror or exc}") from exc
    text = blob.decode("utf-8", errors="replace").splitlines()
    if not text:
        raise gaden.GadenError(path, "empty: expected a header naming U:0, U:1, U:2, Points:0, Points:1, Points:2")
    header = [h.strip() for h in next(csv.reader([text[0]]))]
    missing = [c for c in (*VELOCITY, *POINTS) if c not in header]
    if missing:
        raise gaden.GadenError(path, f"header line 1: no column {', '.join(missing)} (columns: {', '.join(header)})")
    cols = [header.index(c) for c in (*POINTS, *VELOCITY)]
    rows = [ln for ln in text[1:] if ln.strip()]
    if not rows:
        raise gaden.GadenError(path, "no data rows after the header")
    try:
        data = np.loadtxt(rows, delimiter=",", usecols=cols, dtype=np.float64, ndmin=2, quotechar='"')
    except ValueError as exc:
        raise gaden.GadenError(path, f"not a table of numbers: {exc}") from exc
    bad = ~np.isfinite(data).all(axis=1)
    if bad.any():
        first = int(np.argmax(bad)) + 2
        raise gaden.GadenError(path, f"{int(bad.sum())} rows hold values that are not finite (first: line {first})")
    return data[:, :3], data[:, 3:], hashlib.sha256(blob).hexdigest()


def cell_wind(
    occ: gaden.Occupancy3D, points: np.ndarray, velocities: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """u, v, w (NZ, NX, NY): the mean of the points in each free cell, the nearest such cell's mean
    where a free cell got none, 0 in obstacles; and the counts (points outside the grid or in
    obstacle cells, cells averaged, cells filled, the most points in one cell)."""
    from scipy import ndimage

    nx, ny, nz = occ.num_cells
    c = occ.cell_size_m
    ijk = np.floor((points - np.array(occ.env_min)) / c).astype(np.int64)
    inside = ((ijk >= 0) & (ijk < np.array([nx, ny, nz]))).all(axis=1)
    ijk, vel = ijk[inside], velocities[inside]
    free = occ.codes != gaden.OBSTACLE  # (NZ, NX, NY)
    in_free = free[ijk[:, 2], ijk[:, 0], ijk[:, 1]]
    ijk, vel = ijk[in_free], vel[in_free]
    flat = np.ravel_multi_index((ijk[:, 2], ijk[:, 0], ijk[:, 1]), free.shape)
    count = np.bincount(flat, minlength=free.size).reshape(free.shape)
    if not count.any():
        raise gaden.GadenError("<cfd>", "no CFD point falls in a free cell of the occupancy grid (frames differ?)")
    comps = []
    for k in range(3):
        total = np.bincount(flat, weights=vel[:, k], minlength=free.size).reshape(free.shape)
        comps.append(np.divide(total, count, out=np.zeros(free.shape), where=count > 0))
    has = count > 0
    empty = free & ~has
    _, nearest = ndimage.distance_transform_edt(~has, return_indices=True)
    for comp in comps:
        filled = comp[tuple(nearest)]
        comp[empty] = filled[empty]
        comp[~free] = 0.0
    stats = {
        "points": int(len(points)),
        "points_outside_grid": int((~inside).sum()),
        "points_in_obstacle_cells": int((~in_free).sum()),
        "cells_averaged": int(has.sum()),
        "cells_filled_from_nearest": int(empty.sum()),
        "most_points_in_a_cell": int(count.max()),
    }
    return comps[0], comps[1], comps[2], stats


def do_import(args: argparse.Namespace) -> tuple[dict, bool]:
    csv_path, occ_path, out = Path(args.cell_centers), Path(args.occupancy), Path(args.out)
    regions = gaden_import.regions_of(args)
    files = [occ_path, csv_path]
    for f in files:
        if not f.is_file():
            raise gaden.GadenError(f, "not a file")
    versions = (IMPORTER_VERSION, gaden_import.IMPORTER_VERSION)
    key = content_key([gaden_import._sha256(f) for f in files], args.height, regions, versions)
    meta = gaden_import._cached(out, key)
    if meta is not None:
        return meta, True
    occ = gaden.read_occupancy(occ_path)
    points, velocities, digest = read_cell_centers(csv_path)
    u, v, w, stats = cell_wind(occ, points, velocities)
    wind = gaden.Wind3D(gaden_import.CFD_FORMAT, (csv_path,), (digest,), u, v, w)
    meta = gaden_import.write_map(occ, wind, files, key, args.height, regions, out, {"cfd": stats})
    return meta, False


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="world-import-cfd", description=__doc__.split("\n\n")[0])
    parser.add_argument("cell_centers", help="ParaView 'Cell Centers' CSV (U:0..2, Points:0..2 columns, any order)")
    parser.add_argument("--occupancy", required=True, help="GADEN OccupancyGrid3D.csv of the same building")
    gaden_import.add_slice_arguments(parser, "the CFD's")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    meta = gaden_import.run_import("world-import-cfd", do_import, args)
    if meta is None:
        return 2
    s = meta["cfd"]
    print(
        f"CFD points: {s['points']}, averaged into {s['cells_averaged']} cells (at most {s['most_points_in_a_cell']} "
        f"in one); {s['cells_filled_from_nearest']} free cells got none and took the nearest cell's wind; "
        f"{s['points_outside_grid']} points outside the grid, {s['points_in_obstacle_cells']} in obstacle cells"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
