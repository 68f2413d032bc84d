"""Map files: the TOML format of docs/maps.md loaded into frozen, validated dataclasses."""

from __future__ import annotations

import hashlib
import json
import logging
import math
import tomllib
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

import configs
from swarm.errors import MapError  # raised here; the tools import it from here too
from world import rosmap
from world.rosmap import Occupancy

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
WALLS = ("east", "west", "north", "south")
_EPS = 1e-9


@dataclass(frozen=True)
class Rect:
    """Axis-aligned rectangle in the map frame (m, origin at the south-west corner)."""

    x_min_m: float
    y_min_m: float
    x_max_m: float
    y_max_m: float

    def contains(self, x_m: float, y_m: float) -> bool:
        return self.x_min_m <= x_m <= self.x_max_m and self.y_min_m <= y_m <= self.y_max_m

    def overlaps(self, other: Rect) -> bool:
        """True when the interiors intersect (touching edges do not count)."""
        return (
            self.x_min_m < other.x_max_m - _EPS
            and other.x_min_m < self.x_max_m - _EPS
            and self.y_min_m < other.y_max_m - _EPS
            and other.y_min_m < self.y_max_m - _EPS
        )


@dataclass(frozen=True)
class Opening:
    """A segment of one outer wall through which air enters (inlet) or leaves (outlet).

    ``start_m``/``end_m`` run along the wall: y for east/west walls, x for north/south walls.
    ``speed_mps`` is the inflow speed normal to the wall (inlets); outlets carry 0.
    """

    wall: str
    start_m: float
    end_m: float
    speed_mps: float = 0.0

    @property
    def length_m(self) -> float:
        return self.end_m - self.start_m


@dataclass(frozen=True)
class MapSpec:
    """One map: area, obstacles, openings and the regions where sources and robots are drawn."""

    name: str
    description: str
    width_m: float
    height_m: float
    cell_size_m: float
    obstacles: tuple[Rect, ...]
    inlets: tuple[Opening, ...]
    outlets: tuple[Opening, ...]
    source_region: Rect
    start_region: Rect
    schema_version: int = SCHEMA_VERSION
    # an occupancy-image map (``occupancy = "x.yaml"``): the solid mask on the physics grid; its
    # ``obstacles`` are then the same cells as disjoint rectangles (for drawing and clearances)
    occupancy: Occupancy | None = None
    # a map with an imported mean wind (``wind = "x_wind.npz"``, written by world-import-gaden): the
    # world loads that wind instead of solving the LBM
    wind_file: WindFile | None = None

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx) of the physics grid."""
        return (round(self.height_m / self.cell_size_m), round(self.width_m / self.cell_size_m))

    @property
    def frame_origin_m(self) -> tuple[float, float]:
        """The map frame's position of the world frame's (0, 0): an imported map's own frame (the ROS
        map_server origin, GADEN's env_min, after the crop to the building) is offset from the
        world frame the simulation runs in (its area's lower-left corner); (0, 0) for a rectangle
        map, whose two frames are one. Every coordinate a user reads or writes is in the map frame
        (docs/maps.md, "Frame")."""
        if self.occupancy is None:
            return (0.0, 0.0)
        return (self.occupancy.origin_x_m, self.occupancy.origin_y_m)

    def to_map_frame(self, xy) -> tuple[float, float]:
        """A world-frame point (x, y) in the map frame, rounded to 0.1 mm in the world frame first
        (the record's precision) so that a shift of a recorded value gives the same digits."""
        ox, oy = self.frame_origin_m
        return (round(round(float(xy[0]), 4) + ox, 4), round(round(float(xy[1]), 4) + oy, 4))

    def to_world_frame(self, xy) -> np.ndarray:
        """A map-frame point (x, y) (or an (N, 2) array) in the world frame."""
        return np.asarray(xy, dtype=float) - np.asarray(self.frame_origin_m)

    def content_hash(self) -> str:
        """Hex digest of the map's physical content (the name and description do not count)."""
        content = asdict(replace(self, occupancy=None, wind_file=None))
        content.pop("name")
        content.pop("description")
        content.pop("occupancy")  # absent for rectangle maps, so their hashes (and caches) stay as they were
        content.pop("wind_file")  # likewise absent without an imported wind
        if self.occupancy is not None:
            content["occupancy"] = self.occupancy.fingerprint()
        if self.wind_file is not None:
            content["wind_file_sha256"] = self.wind_file.sha256
        blob = json.dumps(content, sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()

    def is_free(self, x_m: float, y_m: float, clearance_m: float = 0.0) -> bool:
        """True when the point lies inside the area and at least ``clearance_m`` from any solid."""
        if not (clearance_m <= x_m <= self.width_m - clearance_m):
            return False
        if not (clearance_m <= y_m <= self.height_m - clearance_m):
            return False
        if self.occupancy is not None:  # the same rectangles, vectorized
            return self.occupancy.is_clear(x_m, y_m, clearance_m)
        for ob in self.obstacles:
            dx = max(ob.x_min_m - x_m, 0.0, x_m - ob.x_max_m)
            dy = max(ob.y_min_m - y_m, 0.0, y_m - ob.y_max_m)
            if dx * dx + dy * dy < clearance_m * clearance_m or (dx == 0.0 and dy == 0.0):
                return False
        return True


_TOP_KEYS = {"schema_version", "name", "area", "inlets", "outlets", "source_region", "start_region"}
_TOP_OPTIONAL = frozenset({"description", "obstacles", "occupancy", "wind"})
_AREA_KEYS = {"width_m", "height_m", "cell_size_m"}
_RECT_KEYS = {"x_min_m", "y_min_m", "x_max_m", "y_max_m"}
_INLET_KEYS = {"wall", "start_m", "end_m", "speed_mps"}
_OUTLET_KEYS = {"wall", "start_m", "end_m"}


class _Reader:
    """Typed access to a parsed TOML table that reports errors by dotted key."""

    def __init__(self, path: str | Path):
        self.path = path

    def fail(self, key: str, problem: str) -> MapError:
        return MapError(self.path, key, problem)

    def table(self, data: Any, key: str, required: set[str], optional: frozenset[str] = frozenset()) -> dict:
        if not isinstance(data, dict):
            raise self.fail(key, f"expected a table, got {type(data).__name__}")
        allowed = required | optional
        for k in data:
            if k not in allowed:
                dotted = f"{key}.{k}" if key else k
                raise self.fail(dotted, f"unknown key (allowed: {', '.join(sorted(allowed))})")
        for k in sorted(required):
            if k not in data:
                raise self.fail(f"{key}.{k}" if key else k, "missing")
        return data

    def number(self, data: dict, key: str, prefix: str) -> float:
        value = data[key]
        dotted = f"{prefix}.{key}" if prefix else key
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(dotted, f"expected a number, got {value!r}")
        if not math.isfinite(value):
            raise self.fail(dotted, f"must be finite, got {value!r}")
        return float(value)

    def string(self, data: dict, key: str, prefix: str) -> str:
        value = data[key]
        dotted = f"{prefix}.{key}" if prefix else key
        if not isinstance(value, str):
            raise self.fail(dotted, f"expected a string, got {value!r}")
        return value


@dataclass(frozen=True)
class WindFile:
    """An imported mean wind (``wind = "x_wind.npz"``): the file and the sha256 of its bytes."""

    path: str
    sha256: str


def _read_wind_file(r: _Reader, data: dict) -> WindFile:
    """``wind``: a file next to the map (an .npz of MAC face velocities, docs/maps.md "GADEN scenarios")."""
    path = Path(r.path).parent / r.string(data, "wind", "")
    try:
        blob = path.read_bytes()
    except OSError as exc:
        raise r.fail("wind", f"cannot read {path}: {exc.strerror or exc}") from exc
    return WindFile(path=str(path), sha256=hashlib.sha256(blob).hexdigest())


def _on_grid(value: float, cell: float) -> bool:
    ratio = value / cell
    return abs(ratio - round(ratio)) < 1e-6


def parse_map(data: dict, path: str | Path = "<map>") -> MapSpec:
    """Validate a parsed TOML document and build a :class:`MapSpec`.

    Raises :class:`MapError` naming ``path`` and the dotted key of the first problem found.
    """
    r = _Reader(path)
    r.table(data, "", _TOP_KEYS, _TOP_OPTIONAL)
    version = data["schema_version"]
    if version != SCHEMA_VERSION or isinstance(version, bool):
        raise r.fail("schema_version", f"unsupported version {version!r} (this build reads {SCHEMA_VERSION})")
    name = r.string(data, "name", "")
    description = r.string(data, "description", "") if "description" in data else ""
    if "wind" in data:
        wind_file = _read_wind_file(r, data)
        return replace(parse_map({k: v for k, v in data.items() if k != "wind"}, path), wind_file=wind_file)
    if "occupancy" in data:
        return _parse_imported(r, data, name, description)
    area = _read_area(r, data["area"])
    obstacles = _read_obstacles(r, data.get("obstacles", []), area)
    openings = _read_openings(r, data, obstacles, area)
    regions = _read_regions(r, data, obstacles, area)
    return MapSpec(
        name=name,
        description=description,
        width_m=area.width_m,
        height_m=area.height_m,
        cell_size_m=area.cell_size_m,
        obstacles=tuple(obstacles),
        inlets=openings["inlets"],
        outlets=openings["outlets"],
        source_region=regions["source_region"],
        start_region=regions["start_region"],
    )


@dataclass(frozen=True)
class _Area:
    """The validated ``[area]`` table, which the other sections are checked against."""

    width_m: float
    height_m: float
    cell_size_m: float
    # the map frame's coordinates of the world's (0, 0) (occupancy-image maps; 0 for rectangle maps)
    origin_x_m: float = 0.0
    origin_y_m: float = 0.0
    exact: bool = True  # rectangle maps: opening ends on the cell grid

    def wall_length(self, wall: str) -> float:
        return self.height_m if wall in ("east", "west") else self.width_m

    def offset(self, axis: str) -> float:
        """Map frame minus world frame along ``x`` or ``y``."""
        return self.origin_x_m if axis == "x" else self.origin_y_m

    def span(self, axis: str) -> str:
        """The area's extent along an axis in the map frame, for messages."""
        lo = self.offset(axis) or 0  # an int 0 for rectangle maps: "[0, 10.0]"
        return f"[{lo}, {round(lo + (self.width_m if axis == 'x' else self.height_m), 9)}]"


def _read_area(r: _Reader, raw: Any) -> _Area:
    """``[area]``: positive sizes, the width and height whole multiples of the cell size."""
    area = r.table(raw, "area", _AREA_KEYS)
    width = r.number(area, "width_m", "area")
    height = r.number(area, "height_m", "area")
    cell = r.number(area, "cell_size_m", "area")
    for key, value in (("width_m", width), ("height_m", height), ("cell_size_m", cell)):
        if value <= 0:
            raise r.fail(f"area.{key}", f"must be positive, got {value}")
    for key, value in (("width_m", width), ("height_m", height)):
        if not _on_grid(value, cell):
            raise r.fail(f"area.{key}", f"{value} is not a multiple of area.cell_size_m = {cell}")
    return _Area(width_m=width, height_m=height, cell_size_m=cell)


def _read_rect(r: _Reader, raw: Any, key: str, area: _Area) -> Rect:
    """A rectangle table inside the area, with positive extent (given in the map frame, returned in
    the world frame)."""
    t = r.table(raw, key, _RECT_KEYS)
    given = {k: r.number(t, k, key) for k in _RECT_KEYS}
    vals = {k: v - area.offset(k[0]) for k, v in given.items()}
    for k in ("x_min_m", "y_min_m", "x_max_m", "y_max_m"):  # a fixed order: the first bad key is named
        extent = area.width_m if k[0] == "x" else area.height_m
        if not (-_EPS <= vals[k] <= extent + _EPS):
            raise r.fail(f"{key}.{k}", f"{given[k]} is outside the area {area.span(k[0])}")
    if vals["x_max_m"] <= vals["x_min_m"]:
        raise r.fail(f"{key}.x_max_m", f"must exceed x_min_m ({given['x_min_m']}), got {given['x_max_m']}")
    if vals["y_max_m"] <= vals["y_min_m"]:
        raise r.fail(f"{key}.y_max_m", f"must exceed y_min_m ({given['y_min_m']}), got {given['y_max_m']}")
    return Rect(**vals)


def _read_obstacles(r: _Reader, raw_obstacles: Any, area: _Area) -> list[Rect]:
    """``[[obstacles]]`` (optional): rectangles on the cell grid."""
    if not isinstance(raw_obstacles, list):
        raise r.fail("obstacles", "expected an array of tables ([[obstacles]])")
    cell = area.cell_size_m
    obstacles = []
    for i, raw in enumerate(raw_obstacles):
        key = f"obstacles[{i}]"
        ob = _read_rect(r, raw, key, area)
        for k in _RECT_KEYS:
            if not _on_grid(getattr(ob, k), cell):
                raise r.fail(f"{key}.{k}", f"{getattr(ob, k)} is not on the {cell} m cell grid")
        obstacles.append(ob)
    return obstacles


def _read_opening(r: _Reader, raw: Any, key: str, inlet: bool, area: _Area) -> Opening:
    """One inlet or outlet table: a segment of a wall on the cell grid (inlets: with a speed)."""
    cell = area.cell_size_m
    t = r.table(raw, key, _INLET_KEYS if inlet else _OUTLET_KEYS)
    wall = r.string(t, "wall", key)
    if wall not in WALLS:
        raise r.fail(f"{key}.wall", f"must be one of {', '.join(WALLS)}, got {wall!r}")
    given_start = r.number(t, "start_m", key)
    given_end = r.number(t, "end_m", key)
    axis = "y" if wall in ("east", "west") else "x"
    offset = area.offset(axis)
    start, end = given_start - offset, given_end - offset
    length = area.wall_length(wall)
    if start < -_EPS:
        raise r.fail(f"{key}.start_m", f"must be >= {offset or 0}, got {given_start}")
    if end > length + _EPS:
        where = f"length {length}" if offset == 0 else f"end at {axis} = {offset + length}"
        raise r.fail(f"{key}.end_m", f"{given_end} is beyond the {wall} wall's {where}")
    if end <= start:
        raise r.fail(f"{key}.end_m", f"must exceed start_m ({given_start}), got {given_end}")
    for k, v in (("start_m", start), ("end_m", end)):
        if area.exact and not _on_grid(v, cell):
            raise r.fail(f"{key}.{k}", f"{v} is not on the {cell} m cell grid")
    speed = 0.0
    if inlet:
        speed = r.number(t, "speed_mps", key)
        if speed <= 0:
            raise r.fail(f"{key}.speed_mps", f"must be positive, got {speed}")
    return Opening(wall=wall, start_m=start, end_m=end, speed_mps=speed)


def _read_openings(r: _Reader, data: dict, obstacles: list[Rect], area: _Area) -> dict[str, tuple[Opening, ...]]:
    """``[[inlets]]`` then ``[[outlets]]``: non-empty, no two overlapping, none blocked by an obstacle."""
    openings: list[tuple[str, Opening]] = []
    result: dict[str, tuple[Opening, ...]] = {}
    for group, inlet in (("inlets", True), ("outlets", False)):
        raw_list = data[group]
        if not isinstance(raw_list, list) or not raw_list:
            raise r.fail(group, f"expected a non-empty array of tables ([[{group}]])")
        items = []
        for i, raw in enumerate(raw_list):
            key = f"{group}[{i}]"
            op = _read_opening(r, raw, key, inlet, area)
            for other_key, other in openings:
                if other.wall == op.wall and op.start_m < other.end_m - _EPS and other.start_m < op.end_m - _EPS:
                    raise r.fail(key, f"overlaps {other_key} on the {op.wall} wall")
            for j, ob in enumerate(obstacles):
                if _opening_blocked(op, ob, area.width_m, area.height_m):
                    raise r.fail(key, f"overlaps obstacles[{j}], which touches the {op.wall} wall there")
            openings.append((key, op))
            items.append(op)
        result[group] = tuple(items)
    return result


def _read_regions(r: _Reader, data: dict, obstacles: list[Rect], area: _Area) -> dict[str, Rect]:
    """``[source_region]`` and ``[start_region]``: rectangles in free space."""
    regions = {}
    for key in ("source_region", "start_region"):
        reg = _read_rect(r, data[key], key, area)
        for j, ob in enumerate(obstacles):
            if reg.overlaps(ob):
                raise r.fail(key, f"overlaps obstacles[{j}]; a region must lie in free space")
        regions[key] = reg
    return regions


def _opening_blocked(op: Opening, ob: Rect, width: float, height: float) -> bool:
    """True when an obstacle touching the opening's wall covers part of the opening."""
    if op.wall == "east":
        touches, lo, hi = abs(ob.x_max_m - width) < _EPS, ob.y_min_m, ob.y_max_m
    elif op.wall == "west":
        touches, lo, hi = abs(ob.x_min_m) < _EPS, ob.y_min_m, ob.y_max_m
    elif op.wall == "north":
        touches, lo, hi = abs(ob.y_max_m - height) < _EPS, ob.x_min_m, ob.x_max_m
    else:
        touches, lo, hi = abs(ob.y_min_m) < _EPS, ob.x_min_m, ob.x_max_m
    return touches and op.start_m < hi - _EPS and lo < op.end_m - _EPS


# an occupancy map's optional [area] keys (docs/maps.md, "SLAM maps as saved")
_IMPORTED_AREA_OPTIONAL = frozenset({"opening_depth_m", "speckle_max_px"})
OPENING_DEPTH_M = 0.5  # the thickest drawn wall an opening opens
SPECKLE_MAX_PX = 4  # the largest speckle cleaned, in pixels


def _parse_imported(r: _Reader, data: dict, name: str, description: str) -> MapSpec:
    """A map whose obstacles come from a ROS map_server YAML + image (``occupancy = "lab.yaml"``)."""
    rel = r.string(data, "occupancy", "")
    if "obstacles" in data:
        raise r.fail("obstacles", "not allowed with occupancy: the obstacles come from the image")
    raw_area = data["area"]
    if isinstance(raw_area, dict):
        for k in ("width_m", "height_m"):
            if k in raw_area:
                raise r.fail(f"area.{k}", "not allowed with occupancy: the image's extent sets the area")
    area_table = r.table(raw_area, "area", {"cell_size_m"}, _IMPORTED_AREA_OPTIONAL)
    cell = r.number(area_table, "cell_size_m", "area")
    if cell <= 0:
        raise r.fail("area.cell_size_m", f"must be positive, got {cell}")
    depth = r.number(area_table, "opening_depth_m", "area") if "opening_depth_m" in area_table else OPENING_DEPTH_M
    if depth < 0:
        raise r.fail("area.opening_depth_m", f"must be >= 0, got {depth}")
    speckle = area_table.get("speckle_max_px", SPECKLE_MAX_PX)
    if isinstance(speckle, bool) or not isinstance(speckle, int) or speckle < 0:
        raise r.fail("area.speckle_max_px", f"must be an integer >= 0, got {speckle!r}")
    yaml_path = Path(r.path).parent / rel
    grid = rosmap.load_grid(yaml_path, cell, speckle)
    raw_solid = _pad_to_whole(grid.solid, cell)
    ny, nx = raw_solid.shape
    area = _Area(round(nx * cell, 9), round(ny * cell, 9), cell, grid.origin_x_m, grid.origin_y_m, exact=False)
    openings = _read_openings(r, data, [], area)
    regions = _read_regions(r, data, [], area)
    opened_solid, opened = _open_walls(r, raw_solid, openings, area, depth)
    solid, pockets = _check_imported(r, opened_solid, openings, regions, area)
    boxes = rosmap.solid_boxes(solid, cell)
    meta = grid.meta
    occupancy = Occupancy(
        yaml_path=str(yaml_path),
        image_path=str(meta.image),
        image_sha256=grid.image.sha256,
        yaml_sha256=meta.sha256,
        resolution_m=meta.resolution_m,
        origin_x_m=grid.origin_x_m,
        origin_y_m=grid.origin_y_m,
        pixel_shape=(int(grid.image.values.shape[0]), int(grid.image.values.shape[1])),
        unknown_pixels=int(np.count_nonzero(grid.classes < 0)),
        pocket_cells=pockets,
        solid=solid,
        boxes=boxes,
        crop_px=grid.crop,
        unknown_misread_pixels=grid.unknown_misread,
        speckle_pixels=grid.speckles_cleared,
        stray_free_pixels=grid.stray_free_cleared,
        opened_cells=opened,
    )
    if grid.unknown_misread:
        log.warning(
            "%s: %d pixels of value %d (map_saver's unknown) read as unknown; the thresholds alone "
            "(free_thresh %g, occupied_thresh %g) would have read them as free or occupied",
            meta.path,
            grid.unknown_misread,
            rosmap.SAVED_UNKNOWN,
            meta.free_thresh,
            meta.occupied_thresh,
        )
    log.info("%s: %s", r.path, occupancy.report())
    return MapSpec(
        name=name,
        description=description,
        width_m=area.width_m,
        height_m=area.height_m,
        cell_size_m=cell,
        obstacles=tuple(Rect(*(float(v) for v in b)) for b in boxes),
        inlets=openings["inlets"],
        outlets=openings["outlets"],
        source_region=regions["source_region"],
        start_region=regions["start_region"],
        occupancy=occupancy,
    )


def _cells_of(reg: Rect, h: float) -> tuple[slice, slice]:
    """Rows and columns of the cells a rectangle overlaps with positive area."""
    i0, i1 = math.floor(reg.x_min_m / h + 1e-6), math.ceil(reg.x_max_m / h - 1e-6)
    j0, j1 = math.floor(reg.y_min_m / h + 1e-6), math.ceil(reg.y_max_m / h - 1e-6)
    return slice(j0, max(j1, j0 + 1)), slice(i0, max(i1, i0 + 1))


def _behind(op: Opening, shape: tuple[int, int], h: float) -> tuple[np.ndarray, np.ndarray]:
    """Row and column of the cell behind each boundary face of an opening (the rasterize rule:
    the face's centre lies on the segment)."""
    ny, nx = shape
    n = ny if op.wall in ("east", "west") else nx
    centres = (np.arange(n) + 0.5) * h
    k = np.flatnonzero((centres > op.start_m) & (centres < op.end_m))
    fixed = {"west": 0, "east": nx - 1, "south": 0, "north": ny - 1}[op.wall]
    if op.wall in ("east", "west"):
        return k, np.full(len(k), fixed)
    return np.full(len(k), fixed), k


# an imported area is padded (solid, to the east and north) to whole cells of this size: the plume
# model's grid (knowledge.plume.PlumeParams, 0.1 m) coarsens the physics grid by a whole factor
PAD_TO_M = 0.1


def _pad_to_whole(solid: np.ndarray, cell_m: float) -> np.ndarray:
    """``solid`` with solid rows (north) and columns (east) added up to whole ``PAD_TO_M`` cells,
    when that is a whole number of physics cells; as it is otherwise."""
    k = round(PAD_TO_M / cell_m)
    if k <= 1 or abs(k * cell_m - PAD_TO_M) > 1e-9:
        return solid
    ny, nx = solid.shape
    return np.pad(solid, ((0, -ny % k), (0, -nx % k)), constant_values=True)


def _open_walls(
    r: _Reader, solid: np.ndarray, openings: dict[str, tuple[Opening, ...]], area: _Area, depth_m: float
) -> tuple[np.ndarray, int]:
    """An opening on a wall drawn in the image opens it: behind each of the opening's boundary
    faces, the solid cells between the face and the first free cell inwards are made free, if that
    free cell lies within ``depth_m`` of the face (a SLAM map's wall, drawn inside the image, is
    the area's boundary once the image is cropped to its known pixels). Returns the mask and the
    cells opened; an opening with no free cell within ``depth_m`` of some face is refused."""
    h = area.cell_size_m
    out = solid.copy()
    ny, nx = solid.shape
    max_cells = int(math.floor(depth_m / h + 1e-9))
    step = {"east": (0, -1), "west": (0, 1), "north": (-1, 0), "south": (1, 0)}
    opened = 0
    for group, ops in openings.items():
        for n, op in enumerate(ops):
            dj, di = step[op.wall]
            for j, i in zip(*_behind(op, solid.shape, h), strict=True):
                run = 0
                while 0 <= j + run * dj < ny and 0 <= i + run * di < nx and solid[j + run * dj, i + run * di]:
                    run += 1
                if run == 0:
                    continue
                inside = 0 <= j + run * dj < ny and 0 <= i + run * di < nx
                if run > max_cells or not inside:
                    along = (
                        (j + 0.5) * h + area.origin_y_m
                        if op.wall in ("east", "west")
                        else (i + 0.5) * h + area.origin_x_m
                    )
                    axis = "y" if op.wall in ("east", "west") else "x"
                    raise r.fail(
                        f"{group}[{n}]",
                        f"the wall behind it at {axis} = {along:.3f} is thicker than area.opening_depth_m = "
                        f"{depth_m} m (no free cell that close inside it); an opening must open onto free space",
                    )
                for k in range(run):
                    out[j + k * dj, i + k * di] = False
                opened += run
    return out, opened


def _check_imported(
    r: _Reader, solid: np.ndarray, openings: dict[str, tuple[Opening, ...]], regions: dict[str, Rect], area: _Area
) -> tuple[np.ndarray, int]:
    """Regions on free cells and connected to each other, openings onto that free space; every free
    cell not connected to it (4-neighbours) is filled. Returns the final mask and the cells filled."""
    from scipy import ndimage

    h = area.cell_size_m
    labels, _ = ndimage.label(~solid)
    where = f"the occupied or unknown cells of the image on the {h} m grid"
    comp = {}
    for key, reg in regions.items():
        rows, cols = _cells_of(reg, h)
        bad = np.argwhere(solid[rows, cols])
        if len(bad):
            j, i = bad[0][0] + rows.start, bad[0][1] + cols.start
            x, y = (i + 0.5) * h + area.origin_x_m, (j + 0.5) * h + area.origin_y_m
            raise r.fail(key, f"overlaps {where} (the cell at ({x:.3f}, {y:.3f})); a region must lie in free space")
        comp[key] = int(labels[rows, cols].flat[0])
    main = comp["source_region"]
    if comp["start_region"] != main:
        raise r.fail(
            "start_region",
            f"is not connected to source_region through free cells of the {h} m grid "
            "(a closed door, or a passage narrower than 2 cells?)",
        )
    for group, ops in openings.items():
        for n, op in enumerate(ops):
            rows_b, cols_b = _behind(op, solid.shape, h)
            if len(rows_b) == 0:
                raise r.fail(f"{group}[{n}]", f"covers no boundary face of the {h} m grid")
            if np.any(labels[rows_b, cols_b] != main):
                raise r.fail(f"{group}[{n}]", "opens onto free space not connected to the source and start regions")
    pockets = ~solid & (labels != main)
    return solid | pockets, int(np.count_nonzero(pockets))


def load_map(path: str | Path) -> MapSpec:
    """Read and validate one map file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise MapError(path, "<file>", f"cannot read: {exc.strerror or exc}") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MapError(path, "<toml>", f"not valid TOML: {exc}") from exc
    return parse_map(data, path)


def builtin_map_dir() -> Path:
    """The folder of the maps shipped with the package (package data ``configs/maps``)."""
    return configs.builtin_dir("maps")


def builtin_map_names() -> list[str]:
    return sorted(p.stem for p in builtin_map_dir().glob("*.toml"))


def resolve_map(name_or_path: str | Path) -> MapSpec:
    """Load a built-in map by name (``wind_tunnel``) or any map file by path."""
    candidate = Path(name_or_path)
    if candidate.suffix == ".toml" or candidate.exists():
        return load_map(candidate)
    path = builtin_map_dir() / f"{name_or_path}.toml"
    if not path.exists():
        raise MapError(
            path,
            "<file>",
            f"no built-in map {str(name_or_path)!r} "
            f"(built-in: {', '.join(builtin_map_names())}); pass a path to a .toml file",
        )
    return load_map(path)
