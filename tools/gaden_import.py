"""world-import-gaden: turn a GADEN scenario (OccupancyGrid3D.csv + the wind of one time index) into a
map this project loads, with the wind read from file instead of solved (docs/maps.md, "GADEN scenarios").

    world-import-gaden SCENARIO_DIR --height 0.5 --out my_map.toml \\
        --source-region X0,Y0,X1,Y1 --start-region X0,Y0,X1,Y1 [--wind-index I]

Writes next to ``--out``: ``<stem>.pgm`` + ``<stem>.yaml`` (the slice's occupancy as a ROS map, the
occupancy-image format), ``<stem>_wind.npz`` (the projected MAC wind), ``<stem>_gaden.json`` (frame,
inputs and their sha256, the projection's figures) and the TOML. Regions are in GADEN's frame (m),
which is the map frame of the written map. Re-running with unchanged inputs reuses the outputs.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

from swarm.errors import GslError
from tools.cli import ArgumentParser, out_folder
from world import gaden
from world.cache import content_key, json_default
from world.geometry import OUTLET, rasterize
from world.maps import MapSpec, load_map

IMPORTER_VERSION = "gaden-import-3"
CFD_FORMAT = "paraview-csv"  # world-import-cfd's wind (tools/cfd_import.py)
_WALL_ALONG = {"west": "y", "east": "y", "south": "x", "north": "x"}


def _region(text: str, flag: str) -> tuple[float, float, float, float]:
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) != 4 or vals[2] <= vals[0] or vals[3] <= vals[1]:
        raise gaden.GadenError(flag, f"expected X0,Y0,X1,Y1 in m with X1 > X0 and Y1 > Y0, got {text!r}")
    return vals[0], vals[1], vals[2], vals[3]


def find_occupancy(root: Path) -> Path:
    direct = root / gaden.OCCUPANCY_FILE
    if direct.exists():
        return direct
    hits = sorted(root.rglob(gaden.OCCUPANCY_FILE))
    if len(hits) != 1:
        raise gaden.GadenError(root, f"{'no' if not hits else 'more than one'} {gaden.OCCUPANCY_FILE} found")
    return hits[0]


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _runs(kind: np.ndarray, value: int) -> list[tuple[int, int]]:
    row = np.concatenate([[False], kind == value, [False]]).astype(np.int8)
    d = np.flatnonzero(np.diff(row))
    return list(zip(d[::2].tolist(), d[1::2].tolist(), strict=True))


def _region_cells(region: tuple[float, ...], origin: tuple[float, float], cell: float) -> tuple[slice, slice]:
    i0, i1 = int((region[0] - origin[0]) / cell), int(np.ceil((region[2] - origin[0]) / cell))
    j0, j1 = int((region[1] - origin[1]) / cell), int(np.ceil((region[3] - origin[1]) / cell))
    return slice(max(j0, 0), max(j1, 0)), slice(max(i0, 0), max(i1, 0))


def building(sl: gaden.Slice, origin: tuple[float, float], cell: float, region: tuple[float, ...]) -> gaden.Building:
    """The slice cropped to the free space of the source region, with its openings (gaden.find_openings)."""
    main = gaden.reachable(sl.codes, _region_cells(region, origin, cell))
    return gaden.find_openings(sl, main)


def openings(b: gaden.Building, origin: tuple[float, float], cell: float) -> dict:
    """{"inlets": [...], "outlets": [...]} as TOML tables in the map frame (``origin``: the crop's
    lower-left corner): runs of inlet / outlet boundary faces of the building; inlets carry the
    mean inflow speed of their faces."""
    out: dict[str, list[dict]] = {"inlets": [], "outlets": []}
    for wall in gaden.WALLS:
        kind = b.kinds[wall]
        inward = gaden._inward(b.slice, wall, 0)
        off = origin[1] if _WALL_ALONG[wall] == "y" else origin[0]
        for group, value in (("inlets", 1), ("outlets", OUTLET)):
            for a, e in _runs(kind, value):
                t = {"wall": wall, "start_m": round(off + a * cell, 9), "end_m": round(off + e * cell, 9)}
                if group == "inlets":
                    t["speed_mps"] = round(float(inward[a:e].mean()), 9)
                out[group].append(t)
    height = f"at z = {b.slice.z_m:.3f} m (layer {b.slice.layer})"
    found = b.found
    if not out["inlets"]:
        inside = ""
        if found["interior_inlet_faces"]:
            inside = (
                f" ({found['interior_inlet_faces']} inlet faces lie inside the building, on wall faces that are "
                "not on its bounding box; the map holds openings on the area's boundary only)"
            )
        raise gaden.GadenError(
            "<slice>", f"no inflow through the building's boundary {height}: nothing to feed the plume{inside}"
        )
    if not out["outlets"]:
        inside = ""
        if found["interior_outlet_cells"]:
            inside = (
                f" ({found['interior_outlet_cells']} outlet cells lie inside the building, away from its bounding "
                "box; the map holds openings on the area's boundary only)"
            )
        raise gaden.GadenError("<slice>", f"no outlet cell or outflow on the building's boundary {height}{inside}")
    return out


def write_ros_map(stem: Path, sl: gaden.Slice, origin: tuple[float, float], cell: float) -> None:
    """``<stem>.pgm`` (P5, 255 free / 0 occupied, row 0 at max y) and ``<stem>.yaml``."""
    ny, nx = sl.codes.shape
    pixels = np.where(sl.codes == gaden.OBSTACLE, 0, 255).astype(np.uint8)[::-1]
    stem.with_suffix(".pgm").write_bytes(f"P5\n{nx} {ny}\n255\n".encode() + pixels.tobytes())
    stem.with_suffix(".yaml").write_text(
        f"image: {stem.name}.pgm\nresolution: {cell!r}\norigin: [{origin[0]!r}, {origin[1]!r}, 0.0]\n"
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n"
    )


def _toml_table(name: str, t: dict, array: bool) -> str:
    head = f"[[{name}]]" if array else f"[{name}]"
    body = "".join(f"{k} = {json.dumps(v)}\n" for k, v in t.items())
    return f"\n{head}\n{body}"


def write_toml(path: Path, name: str, header: list[str], cell: float, ops: dict, regions: dict, wind: str | None):
    lines = [f"# {h}\n" for h in header]
    lines.append(f'schema_version = 1\nname = "{name}"\n')
    lines.append(f"description = \"GADEN scenario {name} sliced at the robots' height; frame: GADEN's (m)\"\n")
    lines.append(f'occupancy = "{path.stem}.yaml"\n')
    if wind is not None:
        lines.append(f'wind = "{wind}"\n')
    # a GADEN cell is an obstacle of the model, not a SLAM speckle: nothing is cleaned (a table leg stays)
    lines.append(f"\n[area]\ncell_size_m = {cell!r}\nspeckle_max_px = 0\n")
    for group in ("inlets", "outlets"):
        lines += [_toml_table(group, t, True) for t in ops[group]]
    for key in ("source_region", "start_region"):
        x0, y0, x1, y1 = regions[key]
        lines.append(_toml_table(key, {"x_min_m": x0, "y_min_m": y0, "x_max_m": x1, "y_max_m": y1}, False))
    path.write_text("".join(lines))


def input_files(root: Path, index: int) -> list[Path]:
    return [find_occupancy(root), *gaden.find_wind(root, index)[1]]


def _cached(out: Path, key: str) -> dict | None:
    """The sidecar of an earlier import with the same inputs whose outputs are intact, else None."""
    side = out.with_name(f"{out.stem}_gaden.json")
    try:
        meta = json.loads(side.read_text())
        if meta.get("inputs_key") != key:
            return None
        for rel, digest in meta["outputs_sha256"].items():
            if _sha256(out.parent / rel) != digest:
                return None
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return meta


def _frame_lines(
    occ: gaden.Occupancy3D, sl: gaden.Slice, wind: gaden.Wind3D, origin: tuple[float, float], b: gaden.Building
) -> list[str]:
    (x0, y0, _), c = occ.env_min, occ.cell_size_m
    ny, nx = sl.codes.shape
    if origin == (x0, y0) and sl.codes.shape == (occ.num_cells[1], occ.num_cells[0]):
        frame = ["GADEN's", f"env_min ({x0}, {y0})"]
    else:
        frame = ["the corner", f"({origin[0]}, {origin[1]}) of the crop to the building (GADEN's env_min ({x0}, {y0}))"]
    source = "a CFD export by world-import-cfd" if wind.fmt == CFD_FORMAT else "GADEN by world-import-gaden"
    lines = [
        f"Imported from {source} ({IMPORTER_VERSION}): {occ.path.name} + {wind.fmt} wind",
        f"({', '.join(p.name for p in wind.paths)}), sliced at z = {sl.z_m:.3f} m (layer {sl.layer}).",
        f"Frame: GADEN's, in m. Every coordinate below is in it; the world frame's (0, 0) is {frame[0]}",
        f"{frame[1]}, the area {nx * c:.3f} x {ny * c:.3f} m on {c} m cells.",
        "The wind is read from the .npz (no LBM solve); its projection's figures are in the _gaden.json.",
    ]
    f = b.found
    if f["interior_inlet_faces"] or f["interior_outlet_cells"]:
        lines.append(
            f"Not imported (inside the building, off its boundary): {f['interior_inlet_faces']} inlet faces, "
            f"{f['interior_outlet_cells']} outlet cells (free air here)."
        )
    return lines


def do_import(args: argparse.Namespace) -> tuple[dict, bool]:
    """Import (or reuse) the scenario; returns the sidecar's content and whether it was cached."""
    root, out = Path(args.scenario_dir), Path(args.out)
    regions = regions_of(args)
    if not root.is_dir():
        raise gaden.GadenError(root, "not a folder")
    files = input_files(root, args.wind_index)
    key = content_key([_sha256(f) for f in files], args.height, regions, args.wind_index, IMPORTER_VERSION)
    meta = _cached(out, key)
    if meta is not None:
        return meta, True
    occ = gaden.read_occupancy(files[0])
    wind = gaden.read_wind(root, args.wind_index, occ)
    return write_map(occ, wind, files, key, args.height, regions, out, {}), False


def regions_of(args: argparse.Namespace) -> dict[str, tuple[float, float, float, float]]:
    regions = {"source_region": _region(args.source_region, "--source-region")}
    regions["start_region"] = _region(args.start_region, "--start-region")
    return regions


def write_map(
    occ: gaden.Occupancy3D,
    wind: gaden.Wind3D,
    files: list[Path],
    key: str,
    height_m: float,
    regions: dict,
    out: Path,
    extra: dict,
) -> dict:
    """Slice, crop, openings, projection and the written map (TOML, image, YAML, wind, sidecar with
    ``extra`` merged in) of one occupancy and wind; returns the sidecar's content."""
    full = gaden.slice_at(occ, wind, height_m)
    cell = occ.cell_size_m
    b = building(full, (occ.env_min[0], occ.env_min[1]), cell, regions["source_region"])
    sl = b.slice
    j0, _, i0, _ = b.window
    origin = (round(occ.env_min[0] + i0 * cell, 9), round(occ.env_min[1] + j0 * cell, 9))
    ops = openings(b, origin, cell)
    out.parent.mkdir(parents=True, exist_ok=True)
    stem = out.with_suffix("")
    write_ros_map(stem, sl, origin, cell)
    header = _frame_lines(occ, sl, wind, origin, b)
    write_toml(out, out.stem, header, cell, ops, regions, None)
    spec = load_map(out)  # the map's own validation and final mask (pockets filled)
    field, report = gaden.project_slice(rasterize(spec), sl)
    meta = _sidecar(occ, sl, wind, spec, report, files, key, origin, b) | extra
    w_in, w_out = gaden.vertical_exchange(occ, wind, sl.layer, b.window, b.main)
    meta["slice"]["w_exchange_in_m2ps"], meta["slice"]["w_exchange_out_m2ps"] = w_in, w_out
    vertical = (
        f"the 3-D flow's vertical exchange at the slice (-dw/dz): {w_in:.4g} m2/s arrive from above/below, "
        f"{w_out:.4g} m2/s leave"
    )
    wind_name = f"{out.stem}_wind.npz"
    _save_wind(out.parent / wind_name, field, meta)
    figures = f"projection: relative L2 change {report.relative_l2_change:.4g}, mean angle change "
    figures += (
        f"{report.mean_angle_change_deg:.3g} deg, relative divergence after {report.relative_divergence_after:.2e}"
    )
    lines = [*header, figures, report.vertical_line(), vertical]
    write_toml(out, out.stem, lines, cell, ops, regions, wind_name)
    outputs = [f"{out.stem}.pgm", f"{out.stem}.yaml", wind_name, out.name]
    meta["outputs_sha256"] = {rel: _sha256(out.parent / rel) for rel in outputs}
    out.with_name(f"{out.stem}_gaden.json").write_text(json.dumps(meta, indent=2, default=json_default) + "\n")
    return meta


def _sidecar(
    occ, sl, wind, spec: MapSpec, report: gaden.ProjectionReport, files: list[Path], key: str, origin, b
) -> dict:
    free = sl.codes != gaden.OBSTACLE
    horiz = float(np.hypot(sl.u, sl.v)[free].mean()) if free.any() else 0.0
    return {
        "importer": IMPORTER_VERSION,
        "inputs_key": key,
        "inputs_sha256": {f.name: _sha256(f) for f in files},
        "wind_format": wind.fmt,
        "frame": {
            "name": "GADEN",
            "units": "m",
            "world_origin_in_frame_m": [origin[0], origin[1]],
            "cell_size_m": occ.cell_size_m,
            "shape_ny_nx": list(spec.shape),
        },
        "building": {
            "crop_cells_j0_j1_i0_i1": list(b.window),
            "wall_ring": {k: bool(v) for k, v in b.ring.items()},
            **b.found,
        },
        "slice": {"layer": sl.layer, "z_m": sl.z_m, "mean_abs_w_over_mean_horizontal_speed": _ratio(sl, free, horiz)},
        "outlet_cells_in_slice": int(np.count_nonzero(sl.codes == gaden.OUTLET_CELL)),
        "projection": report.__dict__,
    }


def _ratio(sl: gaden.Slice, free: np.ndarray, horiz: float) -> float:
    return float(np.abs(sl.w)[free].mean()) / horiz if horiz > 0 else 0.0


def _save_wind(path: Path, field, meta: dict) -> None:
    blob = json.dumps({k: meta[k] for k in ("importer", "wind_format", "frame", "projection")}, default=json_default)
    np.savez(
        path,
        cell_size_m=np.array(field.cell_size_m),
        solid=field.solid,
        u_face_mps=field.u_face_mps,
        v_face_mps=field.v_face_mps,
        meta=np.frombuffer(blob.encode(), dtype=np.uint8),
    )


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="world-import-gaden", description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario_dir", help="folder holding OccupancyGrid3D.csv and the wind files")
    add_slice_arguments(parser, "GADEN's")
    parser.add_argument("--wind-index", type=int, default=0, help="time index of the wind")
    return parser


def add_slice_arguments(parser, frame: str) -> None:
    """The flags every 3-D import shares: the slice's height, the output and the two regions (in
    ``frame``, e.g. "GADEN's")."""
    parser.add_argument("--height", type=float, required=True, help=f"robots' height in m ({frame} z)")
    parser.add_argument(
        "--out",
        required=True,
        type=out_folder("map.toml"),
        metavar="DIR",
        help="folder of the map map.toml and its data files (a path ending in .toml: that TOML, its data "
        "files next to it)",
    )
    parser.add_argument("--source-region", required=True, help=f"X0,Y0,X1,Y1 in m, {frame} frame, e.g. -2.6,0,1,2")
    parser.add_argument("--start-region", required=True, help=f"X0,Y0,X1,Y1 in m, {frame} frame")


def run_import(prog: str, importer, args) -> dict | None:
    """``importer(args)`` timed, its summary printed; the import's metadata, or None after printing
    the error a bad input raised (the caller exits 2)."""
    t0 = time.perf_counter()
    try:
        meta, cached = importer(args)
    except GslError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return None
    print_summary(args.out, meta, cached, time.perf_counter() - t0)
    return meta


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return 2 if run_import("world-import-gaden", do_import, args) is None else 0


def print_summary(out: str, meta: dict, cached: bool, elapsed_s: float) -> None:
    """The import's figures on stdout: the written file, the projection, the vertical exchange, the crop."""
    p = meta["projection"]
    print(f"{out}: {'unchanged inputs, reused' if cached else 'written'} in {elapsed_s:.2f} s")
    print(
        f"wind {meta['wind_format']}, slice z = {meta['slice']['z_m']:.3f} m; projection changed the wind by "
        f"{p['relative_l2_change']:.4g} (relative L2), {p['mean_angle_change_deg']:.3g} deg mean angle; "
        f"relative divergence {p['relative_divergence_before']:.2e} -> {p['relative_divergence_after']:.2e}"
    )
    print(gaden.ProjectionReport(**p).vertical_line())
    s = meta["slice"]
    print(
        f"the 3-D flow's vertical exchange at the slice (-dw/dz): {s['w_exchange_in_m2ps']:.4g} m2/s arrive from "
        f"above/below, {s['w_exchange_out_m2ps']:.4g} m2/s leave"
    )
    f = meta["building"]
    print(
        f"building: cropped to cells {f['crop_cells_j0_j1_i0_i1']} (j0, j1, i0, i1), {f['cells_outside_crop']} cells "
        f"outside, {f['unreachable_free_cells']} unreachable free cells made solid; not imported (inside the "
        f"building): {f['interior_inlet_faces']} inlet faces, {f['interior_outlet_cells']} outlet cells"
    )


if __name__ == "__main__":
    sys.exit(main())
