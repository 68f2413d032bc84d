"""GADEN scenarios: the 3-D occupancy grid and one time index of the wind, read from the format's
specification (docs/maps.md, "GADEN scenarios"), sliced at the robots' height and projected onto
a discretely divergence-free MAC wind on our grid.

Formats read (written independently of GADEN's code, from the facts in the format description):

* ``OccupancyGrid3D.csv``: four ``#`` header lines (env_min, env_max, num_cells, cell_size), then
  NZ blocks of NX lines of NY integers (0 free, 1 obstacle, 2 outlet), ``;`` after each block;
* the wind of one time index, per component and cell, in one of three generations: old ASCII
  ``<name>_U/_V/_W`` (the occupancy body layout, floats), GADEN 2.x binary ``<name>_U/_V/_W``
  (int32 999, then NX·NY·NZ float64, x fastest), GADEN 3.x ``wind_iteration_<i>`` (int32 major 3,
  int32 minor, then NX·NY·NZ float32 (u, v, w) triples, x fastest).

Arrays are returned as (NZ, NX, NY) like the occupancy body; a slice ``[zi].T`` is indexed [y, x].
Every malformed file raises :class:`GadenError` naming the file and what is wrong.
"""

from __future__ import annotations

import hashlib
import math
import re
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarm.errors import MapError
from world.flow import WindField
from world.geometry import INLET, OUTLET, WALL, Grid
from world.wind import project

OCCUPANCY_FILE = "OccupancyGrid3D.csv"
FREE, OBSTACLE, OUTLET_CELL = 0, 1, 2
BINARY_MARKER = 999
_MARKER_BYTES = struct.pack("<i", BINARY_MARKER)
_HEADER_KEYS = ("#env_min(m)", "#env_max(m)", "#num_cells", "#cell_size(m)")
FORMATS = ("ascii", "binary-2.x", "binary-3.x")


class GadenError(MapError):
    """A GADEN scenario file is missing, malformed or inconsistent; names the file and the problem."""

    def __init__(self, path: str | Path, problem: str, key: str = "<gaden>"):
        super().__init__(path, key, problem)


@dataclass(frozen=True, eq=False)
class Occupancy3D:
    """``OccupancyGrid3D.csv``: codes (NZ, NX, NY) int8 and the grid's geometry (m, GADEN's frame)."""

    path: Path
    env_min: tuple[float, float, float]
    env_max: tuple[float, float, float]
    num_cells: tuple[int, int, int]  # NX, NY, NZ
    cell_size_m: float
    codes: np.ndarray
    sha256: str

    def layer_of(self, height_m: float) -> int:
        """The z layer holding ``height_m``: int((h − zmin) / C), checked to be inside the grid."""
        zi = math.floor((height_m - self.env_min[2]) / self.cell_size_m + 1e-9)
        nz = self.num_cells[2]
        if not 0 <= zi < nz:
            top = self.env_min[2] + nz * self.cell_size_m
            raise GadenError(self.path, f"height {height_m} m is outside the grid's z range [{self.env_min[2]}, {top})")
        return zi


@dataclass(frozen=True, eq=False)
class Wind3D:
    """One time index of the wind: u, v, w (NZ, NX, NY) float64 in m/s, the files and their format."""

    fmt: str
    paths: tuple[Path, ...]
    sha256: tuple[str, ...]
    u: np.ndarray
    v: np.ndarray
    w: np.ndarray


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise GadenError(path, f"cannot read: {exc.strerror or exc}") from exc


def _text(blob: bytes, path: Path) -> str:
    try:
        return blob.decode("ascii")
    except UnicodeDecodeError as exc:
        raise GadenError(path, f"not ASCII text (byte {exc.start}): unknown format") from exc


def _header_numbers(line: str, key: str, count: int, path: Path, n: int) -> list[float]:
    parts = line.split()
    if not parts or parts[0] != key:
        raise GadenError(path, f"header line {n}: expected '{key} ...', got {line.strip()!r}")
    try:
        values = [float(t) for t in parts[1:]]
    except ValueError as exc:
        raise GadenError(path, f"header line {n} ({key}): not a number: {exc}") from exc
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise GadenError(path, f"header line {n} ({key}): expected {count} finite numbers, got {parts[1:]}")
    return values


def _parse_header(lines: list[str], path: Path) -> tuple[list[float], list[float], tuple[int, int, int], float]:
    if len(lines) < 4:
        raise GadenError(path, f"truncated: {len(lines)} of the 4 header lines")
    env_min = _header_numbers(lines[0], _HEADER_KEYS[0], 3, path, 1)
    env_max = _header_numbers(lines[1], _HEADER_KEYS[1], 3, path, 2)
    counts = _header_numbers(lines[2], _HEADER_KEYS[2], 3, path, 3)
    (cell,) = _header_numbers(lines[3], _HEADER_KEYS[3], 1, path, 4)
    if any(c != int(c) or c < 1 for c in counts):
        raise GadenError(path, f"#num_cells must be three positive integers, got {counts}")
    if cell <= 0:
        raise GadenError(path, f"#cell_size(m) must be positive, got {cell}")
    nx, ny, nz = (int(c) for c in counts)
    for axis, lo, hi, n in zip("XYZ", env_min, env_max, (nx, ny, nz), strict=True):
        if abs((hi - lo) - n * cell) > 0.5 * cell + 1e-6:
            raise GadenError(path, f"#env_max {axis} = {hi}: env_min + {n} cells x {cell} m = {lo + n * cell}")
    return env_min, env_max, (nx, ny, nz), cell


def parse_body(lines: list[str], first_line: int, shape: tuple[int, int, int], path: Path, dtype: type) -> np.ndarray:
    """The cell values of the occupancy body layout (NZ blocks of NX lines of NY values, ``;`` after
    each block) as (NZ, NX, NY); line numbers in errors count from ``first_line`` (1-based)."""
    nx, ny, nz = shape
    rows = [(n, ln) for n, ln in enumerate(lines, start=first_line) if ln.strip()]
    want = nz * (nx + 1)
    if len(rows) < want:
        raise GadenError(path, f"truncated: {len(rows)} non-empty body lines, {nz} layers x ({nx} + ';') needs {want}")
    if len(rows) > want:
        raise GadenError(path, f"{len(rows) - want} lines beyond the {nz} layers (line {rows[want][0]})")
    tokens: list[str] = []
    for k, (n, ln) in enumerate(rows):
        parts = ln.split()
        if k % (nx + 1) == nx:
            if parts != [";"]:
                raise GadenError(path, f"line {n}: expected ';' closing layer {k // (nx + 1)}, got {ln.strip()[:40]!r}")
            continue
        if len(parts) != ny:
            z, x = k // (nx + 1), k % (nx + 1)
            raise GadenError(path, f"line {n} (z {z}, x {x}): {len(parts)} values, expected NY = {ny}")
        tokens.extend(parts)
    try:
        values: np.ndarray = np.array(tokens, dtype=dtype)
    except ValueError as exc:
        raise GadenError(path, f"not a number: {exc}") from exc
    return values.reshape(nz, nx, ny)


def read_occupancy(path: str | Path) -> Occupancy3D:
    """Read and validate ``OccupancyGrid3D.csv`` (header, counts, codes in {0, 1, 2})."""
    path = Path(path)
    blob = _read_bytes(path)
    lines = _text(blob, path).splitlines()
    env_min, env_max, shape, cell = _parse_header(lines, path)
    codes = parse_body(lines[4:], 5, shape, path, np.float64)
    bad = ~np.isin(codes, (FREE, OBSTACLE, OUTLET_CELL))
    if bad.any():
        z, x, y = (int(i) for i in np.argwhere(bad)[0])
        raise GadenError(
            path, f"cell (x {x}, y {y}, z {z}) holds {codes[z, x, y]}: codes are 0 free, 1 obstacle, 2 outlet"
        )
    return Occupancy3D(
        path=path,
        env_min=(env_min[0], env_min[1], env_min[2]),
        env_max=(env_max[0], env_max[1], env_max[2]),
        num_cells=shape,
        cell_size_m=cell,
        codes=codes.astype(np.int8),
        sha256=hashlib.sha256(blob).hexdigest(),
    )


# ---- wind files ------------------------------------------------------------------------------------


def _binary_values(blob: bytes, path: Path, offset: int, n: int, dtype: str, what: str) -> np.ndarray:
    size = np.dtype(dtype).itemsize
    need = offset + n * size
    if len(blob) < need:
        raise GadenError(path, f"truncated: {len(blob)} bytes, {what} needs {need}")
    if len(blob) > need:
        raise GadenError(path, f"{len(blob) - need} bytes beyond the {what} ({need} bytes)")
    return np.frombuffer(blob, dtype=dtype, count=n, offset=offset).astype(np.float64)


def read_component(path: Path, shape: tuple[int, int, int]) -> tuple[np.ndarray, str, str]:
    """One ``_U``/``_V``/``_W`` file, old ASCII or 2.x binary (told apart by the 999 marker):
    (values (NZ, NX, NY), format, sha256)."""
    nx, ny, nz = shape
    blob = _read_bytes(path)
    digest = hashlib.sha256(blob).hexdigest()
    if blob[:4] == _MARKER_BYTES:
        n = nx * ny * nz
        flat = _binary_values(blob, path, 4, n, "<f8", f"marker 999 + {nx}x{ny}x{nz} float64")
        return flat.reshape(nz, ny, nx).transpose(0, 2, 1), "binary-2.x", digest
    if len(blob) >= 4 and not blob[:4].isascii():
        marker = struct.unpack("<i", blob[:4])[0]
        raise GadenError(path, f"unknown binary marker {marker} (GADEN 2.x writes {BINARY_MARKER}) and not ASCII text")
    values = parse_body(_text(blob, path).splitlines(), 1, shape, path, np.float64)
    return values, "ascii", digest


def read_iteration(path: Path, shape: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """A GADEN 3.x ``wind_iteration_<i>``: (u, v, w) each (NZ, NX, NY), and its sha256."""
    nx, ny, nz = shape
    blob = _read_bytes(path)
    if len(blob) < 8:
        raise GadenError(path, f"truncated: {len(blob)} bytes, the version header needs 8")
    major, minor = struct.unpack("<ii", blob[:8])
    if major != 3:
        raise GadenError(path, f"unknown version {major}.{minor} (wind_iteration files are GADEN 3.x, major 3)")
    n = nx * ny * nz
    flat = _binary_values(blob, path, 8, 3 * n, "<f4", f"version header + {nx}x{ny}x{nz} float32 (u, v, w)")
    uvw = flat.reshape(nz, ny, nx, 3).transpose(0, 2, 1, 3)
    return uvw[..., 0], uvw[..., 1], uvw[..., 2], hashlib.sha256(blob).hexdigest()


_INDEXED = re.compile(r"^(?P<stem>.*?)_(?P<index>\d+)(?:\.csv)?$")


def _component_sets(root: Path) -> dict[Path, int | None]:
    """{prefix path: time index or None} of every ``<prefix>_U`` file under ``root``."""
    sets: dict[Path, int | None] = {}
    for u in sorted(root.rglob("*_U")):
        prefix = u.with_name(u.name[:-2])
        m = _INDEXED.match(prefix.name)
        sets[prefix] = int(m["index"]) if m else None
    return sets


def find_wind(root: str | Path, index: int) -> tuple[str, list[Path]]:
    """The files of wind time ``index`` under ``root``: ("iteration", [file]) for GADEN 3.x, else
    ("components", [U, V, W]). Errors name what is missing or ambiguous."""
    root = Path(root)
    iterations = sorted(root.rglob("wind_iteration_*"))
    if iterations:
        hits = [p for p in iterations if p.name == f"wind_iteration_{index}"]
        if len(hits) == 1:
            return "iteration", hits
        found = ", ".join(sorted({p.name.rsplit("_", 1)[-1] for p in iterations}))
        problem = f"wind_iteration_{index}: {'ambiguous' if hits else 'missing'} (indices found: {found})"
        raise GadenError(root, problem)
    sets = _component_sets(root)
    if not sets:
        raise GadenError(root, "no wind files (wind_iteration_<i>, or <name>_U/_V/_W)")
    hits = [p for p, i in sets.items() if i == index] or [p for p, i in sets.items() if i is None and index == 0]
    if len(hits) != 1:
        found = ", ".join(sorted(str(i) for i in set(sets.values()))) or "none"
        problem = f"wind index {index}: {'ambiguous' if hits else 'missing'} (indices found: {found})"
        raise GadenError(root, problem)
    files = [hits[0].with_name(hits[0].name + s) for s in ("_U", "_V", "_W")]
    for f in files:
        if not f.exists():
            raise GadenError(f, "missing: the wind needs all three components _U, _V, _W")
    return "components", files


def read_wind(root: str | Path, index: int, occ: Occupancy3D) -> Wind3D:
    """The wind of time ``index`` under ``root`` on the cells of ``occ``; NaN or inf are refused."""
    kind, files = find_wind(root, index)
    if kind == "iteration":
        u, v, w, digest = read_iteration(files[0], occ.num_cells)
        fmt, digests = "binary-3.x", tuple([digest])
        comps = [(files[0], u), (files[0], v), (files[0], w)]
    else:
        read = [read_component(f, occ.num_cells) for f in files]
        formats = {r[1] for r in read}
        if len(formats) > 1:
            raise GadenError(files[0].parent, f"the components mix formats: {sorted(formats)}")
        fmt, digests = read[0][1], tuple(r[2] for r in read)
        comps = [(f, r[0]) for f, r in zip(files, read, strict=True)]
    for f, c in comps:
        bad = ~np.isfinite(c)
        if bad.any():
            z, x, y = (int(i) for i in np.argwhere(bad)[0])
            raise GadenError(f, f"{int(bad.sum())} values are not finite (first: {c[z, x, y]} at x {x}, y {y}, z {z})")
    return Wind3D(fmt, tuple(files), digests, comps[0][1], comps[1][1], comps[2][1])


# ---- slice and projection --------------------------------------------------------------------------


@dataclass(frozen=True)
class Slice:
    """A horizontal slice [y, x]: codes (ny, nx) int8 and the cell-centred u, v, w (m/s)."""

    layer: int
    z_m: float
    codes: np.ndarray
    u: np.ndarray
    v: np.ndarray
    w: np.ndarray


def slice_at(occ: Occupancy3D, wind: Wind3D, height_m: float) -> Slice:
    zi = occ.layer_of(height_m)
    z = occ.env_min[2] + (zi + 0.5) * occ.cell_size_m
    return Slice(zi, z, occ.codes[zi].T.copy(), wind.u[zi].T.copy(), wind.v[zi].T.copy(), wind.w[zi].T.copy())


def boundary_kinds(sl: Slice, rel_tol: float = 1e-3, ref: float | None = None) -> dict[str, np.ndarray]:
    """Kind of every boundary face (west/east (ny,), south/north (nx,)): INLET (1) where a free
    cell's wind enters, or an outlet cell's wind enters strongly (:func:`feeds`); OUTLET where GADEN
    marks another outlet cell or a free cell's wind leaves; WALL elsewhere. ``ref``: the slice's
    99th-percentile horizontal speed over its free cells, when the caller has it."""
    hspeed = np.hypot(sl.u, sl.v)
    speed = float(hspeed.max())
    tol = rel_tol * max(speed, 1e-12)
    if ref is None:
        free_all = sl.codes == FREE
        ref = float(np.percentile(hspeed[free_all], 99)) if free_all.any() else 0.0
    cells = {
        "west": (sl.codes[:, 0], sl.u[:, 0]),
        "east": (sl.codes[:, -1], -sl.u[:, -1]),
        "south": (sl.codes[0, :], sl.v[0, :]),
        "north": (sl.codes[-1, :], -sl.v[-1, :]),
    }
    out = {}
    for wall, (code, inward) in cells.items():
        kind = np.full(code.shape, WALL, dtype=np.int8)
        free = code == FREE
        kind[free & (inward > tol)] = 1  # INLET
        kind[free & (inward < -tol)] = OUTLET
        fed = feeds(inward, hspeed[_line(wall, 0)], ref)
        kind[(code == OUTLET_CELL) & fed] = 1  # INLET
        kind[(code == OUTLET_CELL) & ~fed] = OUTLET
        out[wall] = kind
    return out


def feeds(inward: np.ndarray, speed: np.ndarray, ref: float) -> np.ndarray:
    """Where the wind leaves a wall face (or an opening GADEN marks) into the area strongly enough
    to be an inlet: at least INLET_MIN_SPEED_FRACTION of the slice's 99th-percentile horizontal speed
    ``ref`` and mostly along the face's normal (INLET_MIN_NORMAL_FRACTION of the cell's own horizontal
    ``speed``). GADEN's ``outlets_models`` names every opening of the building, the ones its CFD run
    feeds too (its own 10x6 test scenarios list both doors), so an outlet cell (code 2) that meets
    this is an inlet; a slow or tangential one, or air leaving, stays an outlet."""
    return (inward >= INLET_MIN_SPEED_FRACTION * ref) & (inward >= INLET_MIN_NORMAL_FRACTION * speed) & (ref > 0)


# an inlet on an interior wall face (GADEN does not mark inlets): the wind of the free cell in front
# of the face points away from it with at least this fraction of the slice's 99th-percentile
# horizontal speed, and mostly along the face's normal (this fraction of the cell's horizontal
# speed); the nearest-CFD-cell wind next to a plain wall is mostly tangential and slow
INLET_MIN_SPEED_FRACTION = 0.2
INLET_MIN_NORMAL_FRACTION = 0.5
WALLS = ("west", "east", "south", "north")


def _line(wall: str, k: int) -> tuple[slice | int, slice | int]:
    """Index of the k-th cell line from ``wall`` in a [y, x] array."""
    every = slice(None)
    if wall == "west":
        return every, k
    if wall == "east":
        return every, -1 - k
    if wall == "south":
        return k, every
    return -1 - k, every


def _inward(sl: Slice, wall: str, k: int) -> np.ndarray:
    """The velocity component pointing away from ``wall`` into the area, on the k-th line from it."""
    comp, sign = {"west": (sl.u, 1.0), "east": (sl.u, -1.0), "south": (sl.v, 1.0), "north": (sl.v, -1.0)}[wall]
    return sign * comp[_line(wall, k)]


def reachable(codes: np.ndarray, region_cells: tuple[slice, slice], what: str = "--source-region") -> np.ndarray:
    """The free cells (codes 0/2, 4-connected) connected to the cells of ``region_cells`` [rows, cols]."""
    from scipy import ndimage

    labels, _ = ndimage.label(codes != OBSTACLE)
    inside = labels[region_cells]
    inside = inside[inside > 0]
    if inside.size == 0:
        raise GadenError(what, "covers no free cell of the slice")
    return labels == np.bincount(inside).argmax()


@dataclass(frozen=True)
class Building:
    """The slice cropped to the building and its openings.

    slice: the cropped slice [y, x], free cells not connected to ``main`` made obstacle and the
    openings carved through the crop's wall ring (their cells free or outlet, with the wind of the
    free cell inside); window: (j0, j1, i0, i1) of the crop in the uncropped slice; main: the
    reachable free cells of the crop; kinds: the boundary faces' kinds per wall (WALL / INLET /
    OUTLET); ring: per wall, whether the crop kept a ring of wall cells there (False: the free space
    reaches GADEN's domain boundary); found: what was found where (counts, fluxes) for the report."""

    slice: Slice
    window: tuple[int, int, int, int]
    main: np.ndarray
    kinds: dict[str, np.ndarray]
    ring: dict[str, bool]
    found: dict


def crop_to_building(sl: Slice, main: np.ndarray) -> tuple[Slice, np.ndarray, tuple[int, int, int, int], dict]:
    """The slice cut to the box of the reachable free space ``main`` and one ring of the wall cells
    around it (clipped to the domain), free cells outside ``main`` made obstacle."""
    ny, nx = sl.codes.shape
    rows, cols = np.flatnonzero(main.any(axis=1)), np.flatnonzero(main.any(axis=0))
    j0, j1 = max(int(rows[0]) - 1, 0), min(int(rows[-1]) + 2, ny)
    i0, i1 = max(int(cols[0]) - 1, 0), min(int(cols[-1]) + 2, nx)
    ring = {"west": i0 < cols[0], "east": i1 > cols[-1] + 1, "south": j0 < rows[0], "north": j1 > rows[-1] + 1}
    codes = np.where(main | (sl.codes == OBSTACLE), sl.codes, OBSTACLE).astype(np.int8)
    win = (slice(j0, j1), slice(i0, i1))
    cropped = Slice(sl.layer, sl.z_m, codes[win].copy(), sl.u[win].copy(), sl.v[win].copy(), sl.w[win].copy())
    return cropped, main[win].copy(), (j0, j1, i0, i1), ring


def find_openings(sl: Slice, main: np.ndarray, rel_tol: float = 1e-3) -> Building:
    """Openings on every free/solid interface of the slice, the crop to the building, and the
    openings the map can hold (on the area's boundary) carved through the crop's wall ring.

    Where the free space reaches GADEN's domain boundary (the box of a scenario written as a box)
    the boundary cells keep the rules of :func:`boundary_kinds`. Elsewhere the crop leaves one ring
    of wall cells; behind it, a free cell whose wind leaves the wall face (INLET_MIN_*) is an inlet,
    an outlet cell (code 2) an outlet, and the ring cell in front of it is opened (the opening's
    face moves out by that one cell). Inlet faces and outlet cells inside the area are counted in
    ``found`` and not opened: the map's openings are segments of the area's boundary."""
    total_cells = int(sl.codes.size)
    cut, main_c, window, ring = crop_to_building(sl, main)
    codes, u, v, w = cut.codes.copy(), cut.u.copy(), cut.v.copy(), cut.w.copy()
    free_main = main_c & (codes == FREE)
    speed = np.hypot(cut.u, cut.v)
    ref = float(np.percentile(speed[free_main], 99)) if free_main.any() else 0.0
    edge_kinds = boundary_kinds(cut, rel_tol, ref)  # the crop's free cells are main's: the same reference
    kinds: dict[str, np.ndarray] = {}
    for wall in WALLS:
        if not ring[wall]:
            kinds[wall] = np.where(main_c[_line(wall, 0)], edge_kinds[wall], WALL).astype(np.int8)
            continue
        inner = _line(wall, 1)
        fed = feeds(_inward(cut, wall, 1), speed[inner], ref)
        marked = main_c[inner] & (cut.codes[inner] == OUTLET_CELL)
        inlet = (free_main[inner] | marked) & fed
        outlet = marked & ~fed
        # the ends of the line are the boundary cells of the walls across, when those have no ring
        ends = ("west", "east") if wall in ("south", "north") else ("south", "north")
        for end, k in zip(ends, (0, -1), strict=True):
            if not ring[end]:
                inlet[k] = outlet[k] = False
        kind = np.full(inlet.shape, WALL, dtype=np.int8)
        kind[inlet] = INLET
        kind[outlet] = OUTLET
        kinds[wall] = kind
        edge = _line(wall, 0)
        opened = kind != WALL
        for arr, src in ((u, cut.u), (v, cut.v), (w, cut.w)):
            arr[edge] = np.where(opened, src[inner], arr[edge])
        codes[edge] = np.where(inlet, FREE, np.where(outlet, OUTLET_CELL, codes[edge]))
        main_c[edge] |= opened
    carved = Slice(cut.layer, cut.z_m, codes, u, v, w)
    found = _interior_openings(carved, main_c, kinds, ref)
    unreachable = cut.codes != sl.codes[window[0] : window[1], window[2] : window[3]]
    found["cells_outside_crop"] = total_cells - int(codes.size)
    found["unreachable_free_cells"] = int(np.count_nonzero(unreachable))
    found["inlet_speed_reference_mps"] = ref
    return Building(carved, window, main_c, kinds, ring, found)


def _interior_openings(sl: Slice, main: np.ndarray, kinds: dict[str, np.ndarray], ref: float) -> dict:
    """Inlet faces on wall faces inside the area and outlet cells not reaching an opening face."""
    from scipy import ndimage

    h_free = main & (sl.codes == FREE)
    solid = sl.codes == OBSTACLE
    speed = np.hypot(sl.u, sl.v)
    faces, flux = 0, 0.0
    # (solid neighbour shifted onto the cell, the velocity component pointing away from it)
    for nb, away in (
        (np.pad(solid, ((0, 0), (1, 0)))[:, :-1], sl.u),  # wall to the west
        (np.pad(solid, ((0, 0), (0, 1)))[:, 1:], -sl.u),  # to the east
        (np.pad(solid, ((1, 0), (0, 0)))[:-1, :], sl.v),  # to the south
        (np.pad(solid, ((0, 1), (0, 0)))[1:, :], -sl.v),  # to the north
    ):
        hit = h_free & nb & (away >= INLET_MIN_SPEED_FRACTION * ref) & (away >= INLET_MIN_NORMAL_FRACTION * speed)
        faces += int(hit.sum())
        flux += float(away[hit].sum())
    outlet_cells = main & (sl.codes == OUTLET_CELL)
    labels, n = ndimage.label(outlet_cells)
    on_edge = set()
    for wall in WALLS:
        for k in (0, 1):  # the opened ring cell, and the cell behind it (a fed opening's cells stay code 2)
            lab = labels[_line(wall, k)]
            on_edge |= set(lab[(kinds[wall] != WALL) & (lab > 0)].tolist())
    interior = np.isin(labels, [k for k in range(1, n + 1) if k not in on_edge])
    return {
        "interior_inlet_faces": faces,
        "interior_inlet_speed_sum_mps": flux,
        "interior_outlet_cells": int(np.count_nonzero(interior)),
    }


def vertical_exchange(occ: Occupancy3D, wind: Wind3D, layer: int, window: tuple[int, int, int, int], main: np.ndarray):
    """The 3-D flow's vertical exchange at ``layer`` on the cells ``main`` of the crop ``window``:
    (Σ max(−∂w/∂z, 0)·h², Σ max(∂w/∂z, 0)·h²) in m²/s per metre of height — the air arriving from
    and leaving to the layers above and below, by central differences (one-sided at the grid's
    ends; 0 where a neighbouring layer's cell is solid)."""
    h = occ.cell_size_m
    nz = occ.num_cells[2]
    lo, hi = max(layer - 1, 0), min(layer + 1, nz - 1)
    j0, j1, i0, i1 = window
    w = wind.w[:, i0:i1, j0:j1].transpose(0, 2, 1)  # [z, y, x] of the crop
    fluid = (occ.codes[:, i0:i1, j0:j1] != OBSTACLE).transpose(0, 2, 1)
    ok = main & fluid[lo] & fluid[hi] & (hi > lo)
    dwdz = np.where(ok, (w[hi] - w[lo]) / max((hi - lo) * h, 1e-300), 0.0)
    area = h * h
    return float(-dwdz[dwdz < 0].sum() * area) + 0.0, float(dwdz[dwdz > 0].sum() * area) + 0.0


def initial_faces(grid: Grid, sl: Slice) -> tuple[np.ndarray, np.ndarray]:
    """Face velocities of the slice before projection: the mean of the two cell centres on faces
    between free cells, the boundary cell's normal velocity on inlet and outlet faces, 0 elsewhere."""
    ny, nx = grid.shape
    free = ~grid.solid
    u = np.zeros((ny, nx + 1))
    v = np.zeros((ny + 1, nx))
    u[:, 1:-1] = np.where(free[:, :-1] & free[:, 1:], 0.5 * (sl.u[:, :-1] + sl.u[:, 1:]), 0.0)
    v[1:-1, :] = np.where(free[:-1, :] & free[1:, :], 0.5 * (sl.v[:-1, :] + sl.v[1:, :]), 0.0)
    u[:, 0] = np.where((grid.west_kind != WALL) & free[:, 0], sl.u[:, 0], 0.0)
    u[:, -1] = np.where((grid.east_kind != WALL) & free[:, -1], sl.u[:, -1], 0.0)
    v[0, :] = np.where((grid.south_kind != WALL) & free[0, :], sl.v[0, :], 0.0)
    v[-1, :] = np.where((grid.north_kind != WALL) & free[-1, :], sl.v[-1, :], 0.0)
    return u, v


@dataclass(frozen=True)
class ProjectionReport:
    """What the projection changed: relative L2 norm of the face-velocity change, the mean and the
    95th percentile of the angle change at cell centres where the wind is ≥ 5 % of its maximum, and
    the relative divergence before and after (max|div|·h / max|u|)."""

    relative_l2_change: float
    mean_angle_change_deg: float
    p95_angle_change_deg: float
    relative_divergence_before: float
    relative_divergence_after: float
    # the slice's exchange with the layers above and below, as the 2-D divergence of the faces before
    # projection shows it: Σ max(div, 0)·h² (air arriving vertically) and Σ max(−div, 0)·h² (air
    # leaving), m²/s per metre of height, and the inflow through the openings for scale
    vertical_sources_m2ps: float = 0.0
    vertical_sinks_m2ps: float = 0.0
    opening_inflow_m2ps: float = 0.0

    def line(self) -> str:
        return (
            f"projection changed the wind by {self.relative_l2_change:.3%} (relative L2), "
            f"angle by {self.mean_angle_change_deg:.2f} deg mean / {self.p95_angle_change_deg:.2f} deg p95; "
            f"relative divergence {self.relative_divergence_before:.2e} -> {self.relative_divergence_after:.2e}"
        )

    def vertical_line(self) -> str:
        q = max(self.opening_inflow_m2ps, 1e-300)
        return (
            f"2-D divergence removed by the projection (the vertical exchange, and the nearest-cell noise): "
            f"{self.vertical_sources_m2ps:.4g} m2/s in, {self.vertical_sinks_m2ps:.4g} m2/s out "
            f"({self.vertical_sources_m2ps / q:.1%} and {self.vertical_sinks_m2ps / q:.1%} of the "
            f"{self.opening_inflow_m2ps:.4g} m2/s through the openings)"
        )


def relative_divergence(field: WindField) -> float:
    """max|div|·h / max face speed, with the world's own discrete divergence (WindField)."""
    top = max(float(np.abs(field.u_face_mps).max()), float(np.abs(field.v_face_mps).max()), 1e-300)
    return float(np.abs(field.divergence_per_s()).max()) * field.cell_size_m / top


def _angle_changes(before: WindField, after: WindField) -> np.ndarray:
    a, b = before.cell_velocity_mps(), after.cell_velocity_mps()
    sa, sb = np.linalg.norm(a, axis=-1), np.linalg.norm(b, axis=-1)
    top = max(float(sa.max()), 1e-300)
    keep = (sa >= 0.05 * top) & (sb >= 0.05 * top)
    da = np.arctan2(b[..., 1], b[..., 0]) - np.arctan2(a[..., 1], a[..., 0])
    da = np.abs((da + np.pi) % (2 * np.pi) - np.pi)
    return np.degrees(da[keep])


def project_slice(grid: Grid, sl: Slice) -> tuple[WindField, ProjectionReport]:
    """The slice's wind on ``grid``, made discretely divergence-free by one pressure-Poisson
    projection (world.wind.project: no flux through walls and solids, inlet faces kept, φ = 0 on
    outlet faces), and what the projection changed."""
    u0, v0 = initial_faces(grid, sl)
    before = WindField(grid.cell_size_m, grid.solid.copy(), u0, v0)
    u, v = project(grid, u0, v0)
    after = WindField(grid.cell_size_m, grid.solid.copy(), u, v)
    norm0 = math.sqrt(float((u0**2).sum() + (v0**2).sum()))
    change = math.sqrt(float(((u - u0) ** 2).sum() + ((v - v0) ** 2).sum()))
    angles = _angle_changes(before, after)
    div_area = before.divergence_per_s()[~grid.solid] * grid.cell_size_m**2
    report = ProjectionReport(
        relative_l2_change=change / max(norm0, 1e-300),
        mean_angle_change_deg=float(angles.mean()) if angles.size else 0.0,
        p95_angle_change_deg=float(np.percentile(angles, 95)) if angles.size else 0.0,
        relative_divergence_before=relative_divergence(before),
        relative_divergence_after=relative_divergence(after),
        vertical_sources_m2ps=float(div_area[div_area > 0].sum()),
        vertical_sinks_m2ps=float(-div_area[div_area < 0].sum()),
        opening_inflow_m2ps=before.boundary_fluxes_m2ps()[0],
    )
    return after, report


# ---- writers (the specification's layouts; for tests, benchmarks and the worked example) ----------


def _body_text(values: np.ndarray, fmt: str) -> str:
    """(NZ, NX, NY) values in the occupancy body layout."""
    nz, nx, ny = values.shape
    line_fmt = " ".join([fmt] * ny)
    out: list[str] = []
    for z in range(nz):
        out.extend(line_fmt % tuple(row) for row in values[z])
        out.append(";")
    return "\n".join(out) + "\n"


def write_occupancy(path: Path, env_min: tuple[float, float, float], cell_m: float, codes: np.ndarray) -> None:
    """Write ``OccupancyGrid3D.csv`` for codes (NZ, NX, NY)."""
    nz, nx, ny = codes.shape
    hi = [env_min[0] + nx * cell_m, env_min[1] + ny * cell_m, env_min[2] + nz * cell_m]
    head = (
        f"#env_min(m) {env_min[0]:.6f} {env_min[1]:.6f} {env_min[2]:.6f}\n"
        f"#env_max(m) {hi[0]:.6f} {hi[1]:.6f} {hi[2]:.6f}\n"
        f"#num_cells {nx} {ny} {nz}\n#cell_size(m) {cell_m:.6f}\n"
    )
    path.write_text(head + _body_text(codes.astype(np.int64), "%d"))


def write_wind(folder: Path, fmt: str, index: int, u: np.ndarray, v: np.ndarray, w: np.ndarray) -> list[Path]:
    """Write one time index of the wind (each component (NZ, NX, NY)) in ``fmt`` (one of FORMATS)."""
    folder.mkdir(parents=True, exist_ok=True)
    if fmt == "binary-3.x":
        path = folder / "wind" / f"wind_iteration_{index}"
        path.parent.mkdir(exist_ok=True)
        uvw = np.stack([c.transpose(0, 2, 1) for c in (u, v, w)], axis=-1).astype("<f4")
        path.write_bytes(struct.pack("<ii", 3, 0) + uvw.tobytes())
        return [path]
    paths = []
    for comp, s in zip((u, v, w), ("U", "V", "W"), strict=True):
        path = folder / f"wind_at_cell_centers_{index}.csv_{s}"
        if fmt == "ascii":
            path.write_text(_body_text(comp, "%.6g"))
        else:
            path.write_bytes(_MARKER_BYTES + comp.transpose(0, 2, 1).astype("<f8").tobytes())
        paths.append(path)
    return paths
