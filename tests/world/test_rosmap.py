"""Occupancy-image maps (ROS map_server YAML + PGM/PNG): readers built from the format's
specification, the conservative resampling (thin walls stay, doorways stay open), the frame, and a
named error for every malformed file. The files are written here from the specification."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from world.geometry import rasterize
from world.kinematics import clearance_m
from world.maps import MapError, load_map, resolve_map
from world.rosmap import OccupancyMapError, read_image, resample_solid

FREE, OCC, UNKNOWN = 254, 0, 205  # the grey values map_saver writes
RES = 0.025  # m per pixel: two pixels per 0.05 m physics cell
W_PX, H_PX = 192, 96  # 4.8 m x 2.4 m
ORIGIN = (-1.0, 0.5)  # the map frame's coordinates of the image's lower-left corner


def two_rooms(door_m: tuple[float, float] = (0.8, 1.6), pocket: bool = False) -> np.ndarray:
    """Grey image (H, W), row 0 at the BOTTOM: an L-shaped west room (its north-west corner is
    unknown), a one-pixel wall at x = 2.4 m with a door, and an east room with a round table."""
    up = np.full((H_PX, W_PX), FREE, dtype=np.uint8)
    xs = (np.arange(W_PX) + 0.5) * RES
    ys = (np.arange(H_PX) + 0.5) * RES
    up[(ys >= 1.6)[:, None] & (xs < 1.0)[None, :]] = UNKNOWN  # the L: outside the building
    up[:, 96] = OCC  # x in [2.4, 2.425]: thinner than a cell
    up[(ys > door_m[0]) & (ys < door_m[1]), 96] = FREE
    table = (xs[None, :] - 3.6) ** 2 + (ys[:, None] - 1.6) ** 2 < 0.25**2
    up[table] = OCC
    if pocket:  # a closed 0.5 m closet in the east room, north-east of the table
        up[(ys > 1.8) & (ys < 2.3), 168:190] = OCC
        up[76:90, 170:188] = FREE
    return up


def write_pgm(path: Path, up: np.ndarray, kind: str = "P5", maxval: int = 255) -> Path:
    img = up[::-1]  # row 0 at the top, as stored
    h, w = img.shape
    header = f"{kind}\n# written by test_rosmap\n{w} {h}\n{maxval}\n".encode()
    if kind == "P5":
        body = img.astype(">u2" if maxval > 255 else np.uint8).tobytes()
    else:
        body = "\n".join(" ".join(str(int(v)) for v in row) for row in img).encode() + b"\n"
    path.write_bytes(header + body)
    return path


def write_png(path: Path, up: np.ndarray, alpha: np.ndarray | None = None) -> Path:
    from PIL import Image

    img = up[::-1]
    if alpha is None:
        Image.fromarray(img, mode="L").save(path)
    else:
        Image.fromarray(np.dstack([img, alpha[::-1]]).astype(np.uint8), mode="LA").save(path)
    return path


def write_yaml(path: Path, image: str, **over) -> Path:
    fields = {
        "image": image,
        "resolution": RES,
        "origin": f"[{ORIGIN[0]}, {ORIGIN[1]}, 0.0]",
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }
    fields.update(over)
    lines = ["# a ROS map_server map"] + [f"{k}: {v}" for k, v in fields.items() if v is not None]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_toml(path: Path, yaml_name: str, extra: str = "", start_x: tuple[float, float] = (-0.7, 0.2)) -> Path:
    """Inlet on the east wall, outlet on the west wall; regions in the map frame (origin -1, 0.5)."""
    path.write_text(
        f"""schema_version = 1
name = "two_rooms"
occupancy = "{yaml_name}"
{extra}
[area]
cell_size_m = 0.05

[[inlets]]
wall = "east"
start_m = 0.8
end_m = 2.6
speed_mps = 0.5

[[outlets]]
wall = "west"
start_m = 0.7
end_m = 1.9

[source_region]
x_min_m = 2.9
y_min_m = 0.8
x_max_m = 3.5
y_max_m = 1.6

[start_region]
x_min_m = {start_x[0]}
y_min_m = 0.7
x_max_m = {start_x[1]}
y_max_m = 1.7
"""
    )
    return path


def make_map(tmp_path: Path, up: np.ndarray | None = None, fmt: str = "P5", toml_extra: str = "", **yaml_over) -> Path:
    up = two_rooms() if up is None else up
    image = "lab.png" if fmt == "png" else "lab.pgm"
    if fmt == "png":
        write_png(tmp_path / image, up)
    else:
        write_pgm(tmp_path / image, up, fmt)
    write_yaml(tmp_path / "lab.yaml", image, **yaml_over)
    return write_toml(tmp_path / "lab.toml", "lab.yaml", toml_extra)


def components(solid: np.ndarray) -> np.ndarray:
    return ndimage.label(~solid)[0]


# ------------------------------------------------------------------------------ loading, frame
@pytest.mark.parametrize("fmt", ["P5", "P2", "png"])
def test_formats_give_the_same_map(tmp_path, fmt):
    spec = load_map(make_map(tmp_path, fmt=fmt))
    (tmp_path / "ref").mkdir()
    reference = load_map(make_map(tmp_path / "ref", fmt="P5"))
    assert (spec.width_m, spec.height_m, spec.shape) == (4.8, 2.4, (48, 96))
    assert spec.occupancy is not None and spec.occupancy.pixel_shape == (H_PX, W_PX)
    np.testing.assert_array_equal(spec.occupancy.solid, reference.occupancy.solid)


def test_frame_is_the_images_lower_left_corner(tmp_path):
    spec = load_map(make_map(tmp_path))
    occ = spec.occupancy
    assert (occ.origin_x_m, occ.origin_y_m) == ORIGIN
    # TOML values are in the map frame; the spec holds them in the world frame (minus the origin)
    assert spec.source_region.x_min_m == pytest.approx(3.9) and spec.source_region.y_min_m == pytest.approx(0.3)
    assert spec.inlets[0].start_m == pytest.approx(0.3) and spec.outlets[0].end_m == pytest.approx(1.4)
    solid = rasterize(spec).solid
    assert solid[:, 48].sum() == 48 - 16  # the wall's cell column, with its 0.8 m door (16 cells)
    j, i = int(1.6 / 0.05), int(3.6 / 0.05)
    assert solid[j, i] and not spec.is_free(3.6, 1.6) and clearance_m(spec, 3.6, 1.6) < 0  # the table
    assert solid[-1, 0] and not solid[0, 0]  # the unknown north-west corner (the L) is solid
    assert spec.is_free(0.5, 0.5) and clearance_m(spec, 0.5, 0.5) == pytest.approx(0.5)


def test_rectangles_cover_exactly_the_solid_cells(tmp_path):
    spec = load_map(make_map(tmp_path))
    h = spec.cell_size_m
    painted = np.zeros(spec.shape, dtype=bool)
    for ob in spec.obstacles:
        rows = slice(round(ob.y_min_m / h), round(ob.y_max_m / h))
        cols = slice(round(ob.x_min_m / h), round(ob.x_max_m / h))
        assert not painted[rows, cols].any()  # disjoint
        painted[rows, cols] = True
    np.testing.assert_array_equal(painted, spec.occupancy.solid)


def test_coarse_grids_use_the_centre_rule(tmp_path):
    spec = load_map(make_map(tmp_path))
    fine = spec.occupancy.solid
    coarse = rasterize(spec, 0.2).solid
    assert coarse.shape == (12, 24)
    # a coarse cell is solid exactly when the four fine cells around its centre are
    expect = fine[1::4, 1::4] & fine[1::4, 2::4] & fine[2::4, 1::4] & fine[2::4, 2::4]
    np.testing.assert_array_equal(coarse, expect)
    assert not coarse[:, 12].all()  # the thin wall is thinner than a 0.2 m cell: the belief grid sees through it


def test_content_hash_follows_the_image_not_the_name(tmp_path):
    a = load_map(make_map(tmp_path))
    (tmp_path / "b").mkdir()
    up = two_rooms()
    up[10, 150] = OCC  # one pixel more
    b = load_map(make_map(tmp_path / "b", up=up))
    assert a.content_hash() != b.content_hash()
    renamed = make_map(tmp_path / "b", up=up, toml_extra='description = "another name, same content"')
    assert load_map(renamed).content_hash() == b.content_hash()


# --------------------------------------------------------------------- conservative resampling
@pytest.mark.parametrize("res", [0.01, 0.02, 0.03, 0.05, 0.07])
def test_a_one_pixel_wall_never_disappears(res):
    h = 0.05
    n = round(1.0 / res)
    for col in range(n // 3, n // 3 + max(1, round(h / res)) + 1):  # every offset within a cell
        blocking = np.zeros((n, n), dtype=bool)
        blocking[:, col] = True
        labels, count = ndimage.label(~resample_solid(blocking, res, h))
        assert count == 2, f"res {res}, wall pixel column {col}"


@pytest.mark.parametrize("res", [0.01, 0.02, 0.03, 0.05, 0.07])
def test_a_door_two_cells_wide_stays_open(res):
    h = 0.05
    n = round(1.2 / res)
    door_px = math.ceil(2 * h / res - 1e-9)  # the narrowest door of at least 2 cells
    for row in range(n // 3, n // 3 + max(1, round(h / res)) + 1):
        blocking = np.zeros((n, n), dtype=bool)
        blocking[:, n // 2 : n // 2 + 2] = True  # a wall two pixels thick
        blocking[row : row + door_px, n // 2 : n // 2 + 2] = False
        labels, count = ndimage.label(~resample_solid(blocking, res, h))
        assert count == 1, f"res {res}, door of {door_px} px at row {row}"


def test_a_diagonal_passage_of_two_root_two_cells_stays_open():
    h, res, n = 0.05, 0.01, 120
    c = (np.arange(n) + 0.5) * res
    across = (c[None, :] - c[:, None]) / math.sqrt(2)  # signed distance from the diagonal
    for shift in np.linspace(0.0, h, 6):
        free = np.abs(across - shift) <= math.sqrt(2) * h + res  # width 2√2·h plus the pixelation
        solid = resample_solid(~free, res, h)
        labels, count = ndimage.label(~solid)
        assert count == 1 and not solid[0, 0] and not solid[-1, -1], f"shift {shift}"


def test_a_door_too_narrow_for_the_grid_is_reported(tmp_path):
    toml = make_map(tmp_path, up=two_rooms(door_m=(0.82, 0.88)))  # 0.05 m, straddling two cells
    with pytest.raises(MapError, match=r"start_region: is not connected to source_region"):
        load_map(toml)


def test_extent_not_a_whole_number_of_cells_is_padded_solid(tmp_path):
    up = np.full((H_PX + 1, W_PX), FREE, dtype=np.uint8)  # 2.425 m high: the last cell is half outside
    spec = load_map(make_map(tmp_path, up=up))
    # 49 cells, the last half outside the image, then one more to whole 0.1 m plume cells (PAD_TO_M)
    assert spec.height_m == pytest.approx(2.5) and spec.occupancy.solid[-2:].all()
    assert not spec.occupancy.solid[:-2].any()


# ------------------------------------------------------------------- modes, negate, thresholds
def test_negate_reads_an_inverted_image_the_same(tmp_path):
    plain = load_map(make_map(tmp_path)).occupancy.solid
    (tmp_path / "n").mkdir()
    negated = load_map(make_map(tmp_path / "n", up=255 - two_rooms(), negate=1)).occupancy.solid
    np.testing.assert_array_equal(plain, negated)


def test_thresholds_decide_unknown_pixels_but_saved_unknown_stays_unknown(tmp_path, caplog):
    spec = load_map(make_map(tmp_path))
    assert spec.occupancy.unknown_pixels == 40 * 32  # the grey corner: p = 50/255 = 0.196 is not < 0.196
    assert spec.occupancy.unknown_misread_pixels == 0
    # Nav2's map_saver default free_thresh 0.25 would read map_saver's own unknown (205) as free
    (tmp_path / "t").mkdir()
    with caplog.at_level("WARNING", logger="world.maps"):
        lenient = load_map(make_map(tmp_path / "t", free_thresh=0.25))
    assert lenient.occupancy.unknown_pixels == 40 * 32 and lenient.occupancy.unknown_misread_pixels == 40 * 32
    np.testing.assert_array_equal(lenient.occupancy.solid, spec.occupancy.solid)
    assert "1280 pixels of value 205" in caplog.text
    # any other grey still obeys the thresholds: 206 (p = 0.192) is free below free_thresh 0.25
    (tmp_path / "g").mkdir()
    grey = np.where(two_rooms() == UNKNOWN, 206, two_rooms()).astype(np.uint8)
    other = load_map(make_map(tmp_path / "g", up=grey, free_thresh=0.25))
    assert other.occupancy.unknown_pixels == 0
    assert not other.occupancy.solid[-1, 0] and spec.occupancy.solid[-1, 0]


def test_raw_mode_reads_percent_occupancy(tmp_path):
    up = two_rooms()
    raw = np.where(up == FREE, 0, np.where(up == OCC, 100, 255)).astype(np.uint8)
    trinary = load_map(make_map(tmp_path)).occupancy.solid
    (tmp_path / "r").mkdir()
    spec = load_map(make_map(tmp_path / "r", up=raw, mode="raw"))
    np.testing.assert_array_equal(spec.occupancy.solid, trinary)


def test_scale_mode_treats_transparent_pixels_as_unknown(tmp_path):
    up = np.full((H_PX, W_PX), FREE, dtype=np.uint8)
    alpha = np.full(up.shape, 255, dtype=np.uint8)
    alpha[:, 20:22] = 0  # an invisible wall across the west part, only in scale mode
    write_png(tmp_path / "lab.png", up, alpha)
    write_yaml(tmp_path / "lab.yaml", "lab.png", mode="scale")
    # the strip west of it is not the building's floor: the area is cropped to the east of it
    with pytest.raises(MapError, match=r"start_region.x_min_m: -0.9 is outside the area \[-0.45, 3.85\]"):
        load_map(write_toml(tmp_path / "lab.toml", "lab.yaml", start_x=(-0.9, -0.6)))
    write_yaml(tmp_path / "lab.yaml", "lab.png", mode="trinary")
    assert not load_map(tmp_path / "lab.toml").occupancy.solid.any()


def test_sixteen_bit_pgm(tmp_path):
    up16 = two_rooms().astype(np.uint32) * 257  # the same greys scaled to 0..65535
    write_pgm(tmp_path / "lab.pgm", up16, "P5", maxval=65535)
    write_yaml(tmp_path / "lab.yaml", "lab.pgm")
    spec16 = load_map(write_toml(tmp_path / "lab.toml", "lab.yaml"))
    (tmp_path / "e").mkdir()
    np.testing.assert_array_equal(spec16.occupancy.solid, load_map(make_map(tmp_path / "e")).occupancy.solid)


# ------------------------------------------------------------------ pockets, allocation, planning
def test_unreachable_pocket_is_filled_and_planning_works(tmp_path):
    from swarm.allocation import allocate
    from swarm.grids import BeliefGrid, OccupancyGrid
    from swarm.planner import inflate, plan_path

    spec = load_map(make_map(tmp_path, up=two_rooms(pocket=True)))
    occ = spec.occupancy
    assert occ.pocket_cells > 0 and components(occ.solid).max() == 1  # one free component left
    assert not spec.is_free(4.45, 2.05)  # inside the closed closet
    grid = BeliefGrid(0.2, ~rasterize(spec, 0.2).solid)
    belief = np.full(int(grid.free.sum()), 1.0 / grid.free.sum())
    robots = np.array([[0.5, 0.5], [0.8, 0.9], [4.2, 0.5]])
    alloc = allocate(belief, grid, robots)
    inflated = inflate(OccupancyGrid(spec.cell_size_m, rasterize(spec).solid))
    for goal in grid.centers_m()[:: max(1, len(belief) // 40)]:
        path = plan_path(inflated, robots[0], goal)
        assert path is not None, f"no path to {goal}"
    # the pocket is solid in the belief grid too: one component, every candidate in some robot's region
    assert not alloc.unreachable.any() and np.all(alloc.labels >= 0)
    assert sorted(np.unique(alloc.labels).tolist()) == [0, 1, 2]


# ------------------------------------------------------------------------------ malformed files
def _bad_yaml(tmp_path, **over):
    write_pgm(tmp_path / "lab.pgm", two_rooms())
    write_yaml(tmp_path / "lab.yaml", over.pop("image", "lab.pgm"), **over)
    return write_toml(tmp_path / "lab.toml", "lab.yaml")


@pytest.mark.parametrize(
    ("over", "where", "words"),
    [
        ({"image": "missing.pgm"}, "missing.pgm: <file>", "cannot read image"),
        ({"resolution": -0.05}, "lab.yaml: resolution", "must be positive"),
        ({"resolution": None}, "lab.yaml: resolution", "missing"),
        ({"origin": "[0.0, 0.0]"}, "lab.yaml: origin", "expected [x, y, yaw]"),
        ({"origin": "[0.0, 0.0, 0.5]"}, "lab.yaml: origin", "yaw 0.5 is not supported"),
        ({"occupied_thresh": 1.5}, "lab.yaml: occupied_thresh", "must be in [0, 1]"),
        ({"free_thresh": 0.7}, "lab.yaml: free_thresh", "must be below occupied_thresh"),
        ({"free_thresh": "low"}, "lab.yaml: free_thresh", "expected a finite number"),
        ({"mode": "fancy"}, "lab.yaml: mode", "must be one of trinary, scale, raw"),
        ({"negate": 2}, "lab.yaml: negate", "must be 0 or 1"),
        ({"colour": "red"}, "lab.yaml: colour", "unknown key"),
        ({"origin": "[0, 0, 0"}, "lab.yaml: origin", "unterminated list"),
    ],
)
def test_bad_yaml_is_named(tmp_path, over, where, words):
    with pytest.raises(OccupancyMapError) as err:
        load_map(_bad_yaml(tmp_path, **over))
    assert where in str(err.value) and words in str(err.value)


def test_nested_yaml_is_refused(tmp_path):
    toml = _bad_yaml(tmp_path)
    (tmp_path / "lab.yaml").write_text((tmp_path / "lab.yaml").read_text() + "extra:\n  nested: 1\n")
    with pytest.raises(OccupancyMapError, match=r"lab.yaml: line 8: expected 'key: value'"):
        load_map(toml)


def _bad_image(tmp_path, blob: bytes):
    (tmp_path / "lab.pgm").write_bytes(blob)
    write_yaml(tmp_path / "lab.yaml", "lab.pgm")
    return write_toml(tmp_path / "lab.toml", "lab.yaml")


@pytest.mark.parametrize(
    ("blob", "where", "words"),
    [
        (b"P6\n2 2\n255\n" + bytes(12), "<pgm header>", "unsupported image"),
        (b"GIF89a", "<pgm header>", "unsupported image"),
        (b"P5\n4 4\n", "<pgm header>", "truncated: 3 of 4 fields"),
        (b"P5\n4 x\n255\n" + bytes(16), "<pgm header>", "must be integers"),
        (b"P5\n0 4\n255\n", "<pgm header>", "must be positive"),
        (b"P5\n4 4\n70000\n" + bytes(32), "<pgm header>", "maxval must be in [1, 65535]"),
        (b"P5\n4 4\n255\n" + bytes(10), "<pixels>", "truncated: 10 bytes of pixel data, 4 x 4 needs 16"),
        (b"P5\n2 2\n65535\n" + bytes(6), "<pixels>", "needs 8"),
        (b"P2\n2 2\n255\n0 0 0\n", "<pixels>", "truncated: 3 values"),
        (b"P2\n2 2\n255\n0 0 0 0 0\n", "<pixels>", "1 values beyond"),
        (b"P2\n2 2\n255\n0 0 0 300\n", "<pixels>", "values must be in [0, 255]"),
        (b"P2\n2 2\n255\n0 0 0 zz\n", "<pixels>", "not an integer"),
        (b"\x89PNG\r\n\x1a\n" + bytes(20), "<png>", "cannot decode"),
    ],
)
def test_bad_image_is_named(tmp_path, blob, where, words):
    with pytest.raises(OccupancyMapError) as err:
        load_map(_bad_image(tmp_path, blob))
    assert f"lab.pgm: {where}" in str(err.value) and words in str(err.value)


def test_a_truncated_png_is_named(tmp_path):
    write_png(tmp_path / "full.png", two_rooms())
    blob = (tmp_path / "full.png").read_bytes()
    (tmp_path / "lab.pgm").write_bytes(blob[: len(blob) // 2])
    with pytest.raises(OccupancyMapError, match=r"lab.pgm: <png>: cannot decode"):
        read_image(tmp_path / "lab.pgm")


@pytest.mark.parametrize(
    ("extra", "area", "where", "words"),
    [
        ("", "width_m = 4.8\ncell_size_m = 0.05", "area.width_m", "the image's extent sets the area"),
        ("[[obstacles]]\nx_min_m = 0\ny_min_m = 0\nx_max_m = 1\ny_max_m = 1\n", None, "obstacles", "not allowed"),
    ],
)
def test_rectangle_keys_are_refused_with_occupancy(tmp_path, extra, area, where, words):
    toml = make_map(tmp_path)
    text = toml.read_text()
    if area:
        text = text.replace("cell_size_m = 0.05", area)
    toml.write_text(text.replace('occupancy = "lab.yaml"\n', f'occupancy = "lab.yaml"\n{extra}'))
    with pytest.raises(MapError) as err:
        load_map(toml)
    assert f"lab.toml: {where}" in str(err.value) and words in str(err.value)


@pytest.mark.parametrize(
    ("old", "new", "where", "words"),
    [
        (
            "x_min_m = 2.9\ny_min_m = 0.8\nx_max_m = 3.5\ny_max_m = 1.6",
            "x_min_m = 2.5\ny_min_m = 0.8\nx_max_m = 3.5\ny_max_m = 2.0",
            "source_region",
            "overlaps the occupied or unknown cells",
        ),
        ("x_min_m = 2.9", "x_min_m = -1.5", "source_region.x_min_m", "-1.5 is outside the area [-1.0, 3.8]"),
        ("start_m = 0.8\nend_m = 2.6", "start_m = 0.8\nend_m = 2.95", "inlets[0].end_m", "wall's end at y = 2.9"),
        ("start_m = 0.7", "start_m = 0.3", "outlets[0].start_m", "must be >= 0.5"),
        # in the unknown north-west corner: 1 m of unknown behind the face, more than a wall to open
        (
            "start_m = 0.7\nend_m = 1.9",
            "start_m = 2.2\nend_m = 2.8",
            "outlets[0]",
            "thicker than area.opening_depth_m = 0.5 m",
        ),
        ("start_m = 0.7\nend_m = 1.9", "start_m = 0.7\nend_m = 0.71", "outlets[0]", "covers no boundary face"),
    ],
)
def test_bad_regions_and_openings_are_named(tmp_path, old, new, where, words):
    toml = make_map(tmp_path)
    toml.write_text(toml.read_text().replace(old, new, 1))
    with pytest.raises(MapError) as err:
        load_map(toml)
    assert f"lab.toml: {where}" in str(err.value) and words in str(err.value)


def test_opening_into_an_unreachable_pocket_is_named(tmp_path):
    up = two_rooms()
    xs = ((np.arange(W_PX) + 0.5) * RES)[None, :]
    ys = ((np.arange(H_PX) + 0.5) * RES)[:, None]
    # a closet along the west wall, closed to the room, behind the whole outlet (world y 0.2-1.4)
    up[(xs < 0.275) & (ys > 0.075) & (ys < 1.525)] = OCC
    up[(xs < 0.25) & (ys > 0.1) & (ys < 1.5)] = FREE
    toml = make_map(tmp_path, up=up)
    with pytest.raises(MapError, match=r"outlets\[0\]: opens onto free space not connected"):
        load_map(toml)


def test_free_space_beyond_a_wall_is_cropped_and_an_opening_opens_the_wall(tmp_path):
    up = two_rooms()
    up[:, 10] = OCC  # a one-pixel wall 0.25 m inside the west edge: the strip west of it is outside
    spec = load_map(make_map(tmp_path, up=up))
    occ = spec.occupancy
    assert occ.crop_px == (0, H_PX, 10, W_PX) and occ.origin_x_m == pytest.approx(ORIGIN[0] + 10 * RES)
    assert spec.width_m == pytest.approx(4.6)  # 4.55 m, padded to whole 0.1 m cells
    # the outlet (world y 0.2-1.4 before the crop, the same map-frame y after) opens the wall behind
    # it (24 cells), the inlet the padded column on the east (36 cells: map y 0.8-2.6)
    assert occ.opened_cells == 24 + 36 and not occ.solid[4:28, 0].any() and not occ.solid[6:42, -1].any()
    assert occ.solid[40:, 0].all()  # the wall stands above the outlet


def test_cli_exits_2_on_a_bad_map(tmp_path, capsys):
    from tools.render import main

    toml = _bad_yaml(tmp_path, mode="fancy")
    assert main(["--map", str(toml), "--out", str(tmp_path / "out"), "--only", "wind"]) == 2
    assert "lab.yaml: mode: must be one of" in capsys.readouterr().err


def test_the_worked_example_loads():
    root = Path(__file__).resolve().parents[2]
    spec = resolve_map(root / "configs" / "maps" / "examples" / "ros_lab.toml")
    assert spec.occupancy is not None and spec.shape == (120, 160)
    assert components(spec.occupancy.solid).max() == 1


# ------------------------------------------------------------------------------ a mission on it
@pytest.mark.slow
def test_belief_sharing_localizes_on_an_imported_two_room_map(tmp_path, wind_cache_dir):
    from tools.batch import run_mission
    from tools.mission import MissionConfig

    toml = make_map(tmp_path)
    record, _ = run_mission(MissionConfig(map=str(toml), seed=1, max_time_s=600.0), cache_dir=wind_cache_dir)
    assert record["error_m"] <= 0.5, record


# ------------------------------------------------------------------------------- SLAM maps as saved
SLAM_OFFICE = Path(__file__).resolve().parents[2] / "configs" / "maps" / "examples" / "slam_office.toml"


def test_speckles_are_cleaned_and_a_wall_edge_is_not():
    from world.rosmap import clean_speckles

    c = np.zeros((12, 12), dtype=np.int8)
    c[:, :2] = -1  # unknown to the west
    c[5, 6] = 1  # an occupied speckle on the floor
    c[3, 2] = 1  # an occupied pixel against the unknown: a wall's edge, kept
    c[9, 9:11] = 1  # a two-pixel speckle
    c[0, 0] = 0  # a stray free pixel in the unknown
    out, cleared, stray = clean_speckles(c, 4)
    assert (out[5, 6], out[9, 9], out[9, 10], out[3, 2], out[0, 0]) == (0, 0, 0, 1, -1)
    assert (cleared, stray) == (3, 1)
    unchanged, *counts = clean_speckles(c, 0)
    np.testing.assert_array_equal(unchanged, c)
    assert counts == [0, 0]


def test_a_slam_map_loads_as_saved():
    """The worked SLAM map (configs/maps/examples/make_slam_office.py): map_saver's unknown read as
    unknown although free_thresh 0.25 reads it as free, speckles in the source region cleaned, the
    area cropped to the building, the drawn east and west walls opened behind the vent and the
    return, all in the map frame."""
    spec = load_map(SLAM_OFFICE)
    occ = spec.occupancy
    assert occ.unknown_misread_pixels > 5000 and occ.speckle_pixels > 20 and occ.stray_free_pixels > 20
    assert occ.crop_px != (0, occ.pixel_shape[0], 0, occ.pixel_shape[1])
    # the crop's lower-left corner in the map frame: the walls' outer faces, 0.2 m beyond the floor
    assert (occ.origin_x_m, occ.origin_y_m) == pytest.approx((-3.7, -1.4))
    assert occ.opened_cells > 0 and occ.pocket_cells == 0
    # the vent (map y 1.0-2.0 on the east wall) opens onto the floor; the wall stands beside it
    j_vent = int((1.5 - occ.origin_y_m) / spec.cell_size_m)
    j_wall = int((2.5 - occ.origin_y_m) / spec.cell_size_m)
    assert not occ.solid[j_vent, -6:].any() and occ.solid[j_wall, -1]
    assert len(components(occ.solid)) and components(occ.solid).max() == 1


def test_a_slam_map_needs_its_cleaning(tmp_path):
    text = SLAM_OFFICE.read_text().replace(
        'occupancy = "slam_office.yaml"', f'occupancy = "{SLAM_OFFICE.parent}/slam_office.yaml"'
    )
    bare = tmp_path / "bare.toml"
    bare.write_text(text.replace("speckle_max_px = 4 ", "speckle_max_px = 0 "))
    with pytest.raises(MapError, match="source_region: overlaps the occupied or unknown cells"):
        load_map(bare)
    shallow = tmp_path / "shallow.toml"
    shallow.write_text(text.replace("opening_depth_m = 0.5 ", "opening_depth_m = 0.05 "))
    with pytest.raises(
        MapError, match=r"inlets\[0\]: the wall behind it at y = .* is thicker than area.opening_depth_m"
    ):
        load_map(shallow)


def test_the_slam_example_is_what_its_script_writes(tmp_path):
    import importlib.util
    import shutil

    script = SLAM_OFFICE.parent / "make_slam_office.py"
    copy = shutil.copy(script, tmp_path / "make_slam_office.py")
    spec = importlib.util.spec_from_file_location("make_slam_office", copy)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.main()
    for name in ("slam_office.pgm", "slam_office.yaml"):
        assert (tmp_path / name).read_bytes() == (SLAM_OFFICE.parent / name).read_bytes(), name


def test_a_real_slam_map_loads_as_saved():
    """ROBOTIS's TurtleBot3 world, as map_saver wrote it (configs/maps/examples/turtlebot3_world,
    copied unchanged): cropped from its 384 x 384 pixels of mostly unknown to the arena, padded to
    whole 0.1 m cells, its drawn walls opened behind the vent and the return the TOML adds."""
    spec = load_map(SLAM_OFFICE.parent / "turtlebot3_world" / "turtlebot3_world.toml")
    occ = spec.occupancy
    assert occ.pixel_shape == (384, 384) and occ.crop_px == (132, 236, 141, 254)
    assert (occ.origin_x_m, occ.origin_y_m) == pytest.approx((-10.0 + 141 * 0.05, -10.0 + (384 - 236) * 0.05))
    assert occ.solid.shape == (104, 114)  # 113 columns padded by one solid column to whole 0.1 m cells
    assert occ.solid[:40, -1].all() and occ.opened_cells == 80 and occ.pocket_cells == 0
    assert occ.unknown_misread_pixels == 0  # its free_thresh 0.196 reads 205 as unknown already


def test_the_map_frame_and_the_world_frame_convert_both_ways():
    spec = load_map(SLAM_OFFICE)
    assert spec.frame_origin_m == (spec.occupancy.origin_x_m, spec.occupancy.origin_y_m) == pytest.approx((-3.7, -1.4))
    world = np.array([1.23456, 0.5])
    assert spec.to_map_frame(world) == (round(1.2346 - 3.7, 4), round(0.5 - 1.4, 4))
    np.testing.assert_allclose(spec.to_world_frame(spec.to_map_frame(world)), [1.2346, 0.5], atol=1e-12)
    office = resolve_map("office")
    assert office.frame_origin_m == (0.0, 0.0) and office.to_map_frame(world) == (1.2346, 0.5)


def test_an_absolute_image_path_of_another_machine_falls_back_to_the_file_beside_the_yaml(tmp_path, caplog):
    """ROS 1's map_saver wrote the saving machine's absolute path (``image: /home/user/map.pgm``)."""
    make_map(tmp_path)  # lab.pgm beside lab.yaml
    write_yaml(tmp_path / "lab.yaml", "/home/someone/maps/lab.pgm")
    with caplog.at_level("WARNING", logger="world.rosmap"):
        spec = load_map(tmp_path / "lab.toml")
    assert spec.occupancy.image_path == str(tmp_path / "lab.pgm")
    assert "/home/someone/maps/lab.pgm does not exist here" in caplog.text
    write_yaml(tmp_path / "lab.yaml", "/home/someone/maps/other.pgm")  # nothing of that name here
    with pytest.raises(OccupancyMapError, match="other.pgm: <file>: cannot read image"):
        load_map(tmp_path / "lab.toml")
