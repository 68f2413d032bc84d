"""ROS ``map_server`` occupancy maps (a YAML file naming a PGM or PNG image) read from the format's
specification and resampled conservatively onto the physics grid (docs/maps.md, "Occupancy-image maps").

Pixels are classified as occupied, free or unknown; occupied and unknown pixels block. A physics cell
is solid when any blocking pixel overlaps it (or it reaches beyond the image), so a one-pixel wall never
disappears; a free passage at least 2 cells wide (2·√2 cells at any angle) keeps a chain of whole free
cells, so a doorway that wide stays open. Pure: numpy and the error types only (Pillow, a dependency of
matplotlib, is imported to decode PNG).
"""

from __future__ import annotations

import hashlib
import logging
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarm.errors import MapError

log = logging.getLogger(__name__)

MODES = ("trinary", "scale", "raw")
# the grey values map_saver (ROS 1 map_server, Nav2 map_saver_cli) writes in a trinary PGM
SAVED_FREE, SAVED_OCCUPIED, SAVED_UNKNOWN = 254, 0, 205
_YAML_REQUIRED = frozenset({"image", "resolution", "origin", "occupied_thresh", "free_thresh"})
_YAML_OPTIONAL = frozenset({"negate", "mode"})
_EPS = 1e-9


class OccupancyMapError(MapError):
    """A ROS map YAML or its image is unreadable or invalid; names the file and what is wrong."""


@dataclass(frozen=True)
class RosMapYaml:
    """The validated fields of a map_server YAML; ``image`` resolved against the YAML's folder."""

    path: Path
    image: Path
    resolution_m: float
    origin_x_m: float
    origin_y_m: float
    negate: bool
    occupied_thresh: float
    free_thresh: float
    mode: str
    sha256: str


@dataclass(frozen=True)
class PixelImage:
    """Grey values (H, W) float (row 0 at the top, as stored), their maximum, the alpha or None."""

    values: np.ndarray
    maxval: int
    alpha: np.ndarray | None
    sha256: str


# ---- YAML (the flat subset map_server writes: ``key: scalar`` and ``key: [a, b, c]``) ----------------

_NUMBER = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


def _scalar(text: str) -> Any:
    text = text.strip()
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "'\"":
        return text[1:-1]
    if _NUMBER.match(text):
        return float(text) if any(c in text for c in ".eE") else int(text)
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    return text


def _strip_comment(line: str) -> str:
    quote = ""
    for k, ch in enumerate(line):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (k == 0 or line[k - 1].isspace()):
            return line[:k]
    return line


def parse_yaml(text: str, path: str | Path) -> dict[str, Any]:
    """Parse the flat ``key: value`` YAML of a ROS map; anything nested is refused by line number."""
    out: dict[str, Any] = {}
    for n, raw in enumerate(text.splitlines(), start=1):
        line = _strip_comment(raw).rstrip()
        if not line.strip() or line.strip() in ("---", "..."):
            continue
        key, sep, value = line.partition(":")
        if not sep or line[0].isspace() or not key.strip() or not value.strip():
            raise OccupancyMapError(path, f"line {n}", f"expected 'key: value' (a flat map_server YAML), got {raw!r}")
        key, value = key.strip(), value.strip()
        if key in out:
            raise OccupancyMapError(path, key, f"given twice (line {n})")
        if value.startswith("["):
            if not value.endswith("]"):
                raise OccupancyMapError(path, key, f"unterminated list on line {n}")
            inner = value[1:-1].strip()
            out[key] = [_scalar(v) for v in inner.split(",")] if inner else []
        else:
            out[key] = _scalar(value)
    return out


def _yaml_number(data: dict, key: str, path: Path) -> float:
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise OccupancyMapError(path, key, f"expected a finite number, got {value!r}")
    return float(value)


def _yaml_origin(data: dict, path: Path) -> tuple[float, float]:
    origin = data["origin"]
    if not isinstance(origin, list) or len(origin) != 3:
        raise OccupancyMapError(path, "origin", f"expected [x, y, yaw], got {origin!r}")
    for v in origin:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise OccupancyMapError(path, "origin", f"expected three finite numbers, got {origin!r}")
    if abs(origin[2]) > 1e-12:
        raise OccupancyMapError(
            path, "origin", f"yaw {origin[2]} is not supported (only 0: rotate the image so that x runs east)"
        )
    return float(origin[0]), float(origin[1])


def _yaml_thresholds(data: dict, path: Path) -> tuple[float, float]:
    occ = _yaml_number(data, "occupied_thresh", path)
    free = _yaml_number(data, "free_thresh", path)
    for key, value in (("occupied_thresh", occ), ("free_thresh", free)):
        if not 0.0 <= value <= 1.0:
            raise OccupancyMapError(path, key, f"must be in [0, 1], got {value}")
    if free >= occ:
        raise OccupancyMapError(path, "free_thresh", f"must be below occupied_thresh ({occ}), got {free}")
    return occ, free


def _image_path(yaml_path: Path, image: str) -> Path:
    """The YAML's ``image`` resolved against its folder. ROS 1's map_saver wrote the absolute path
    of the machine that saved the map (``image: /home/user/map.pgm``): when that file is not
    here but one of its name sits beside the YAML (the map was copied), that one is read, with a
    warning."""
    named = yaml_path.parent / image
    beside = yaml_path.parent / Path(image).name
    if Path(image).is_absolute() and not named.exists() and beside.exists():
        log.warning("%s: image %s does not exist here; reading %s beside the YAML", yaml_path, image, beside)
        return beside
    return named


def read_yaml(path: str | Path) -> RosMapYaml:
    """Read and validate a map_server YAML (every key checked, unknown keys refused)."""
    path = Path(path)
    try:
        blob = path.read_bytes()
        text = blob.decode("utf-8")
    except OSError as exc:
        raise OccupancyMapError(path, "<file>", f"cannot read: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise OccupancyMapError(path, "<file>", f"not UTF-8 text: {exc}") from exc
    data = parse_yaml(text, path)
    allowed = _YAML_REQUIRED | _YAML_OPTIONAL
    for key in data:
        if key not in allowed:
            raise OccupancyMapError(path, key, f"unknown key (allowed: {', '.join(sorted(allowed))})")
    for key in sorted(_YAML_REQUIRED):
        if key not in data:
            raise OccupancyMapError(path, key, "missing")
    image = data["image"]
    if not isinstance(image, str) or not image:
        raise OccupancyMapError(path, "image", f"expected a file name, got {image!r}")
    resolution = _yaml_number(data, "resolution", path)
    if resolution <= 0:
        raise OccupancyMapError(path, "resolution", f"must be positive, got {resolution}")
    negate = data.get("negate", 0)
    if negate not in (0, 1) or isinstance(negate, float):
        raise OccupancyMapError(path, "negate", f"must be 0 or 1, got {negate!r}")
    mode = data.get("mode", "trinary")
    if mode not in MODES:
        raise OccupancyMapError(path, "mode", f"must be one of {', '.join(MODES)}, got {mode!r}")
    occ, free = _yaml_thresholds(data, path)
    ox, oy = _yaml_origin(data, path)
    return RosMapYaml(
        path=path,
        image=_image_path(path, image),
        resolution_m=resolution,
        origin_x_m=ox,
        origin_y_m=oy,
        negate=bool(negate),
        occupied_thresh=occ,
        free_thresh=free,
        mode=mode,
        sha256=hashlib.sha256(blob).hexdigest(),
    )


# ---- images ----------------------------------------------------------------------------------------


def _pgm_header(blob: bytes, path: Path) -> tuple[str, int, int, int, int]:
    """Magic, width, height, maxval and the offset of the pixel data of a PGM file."""
    tokens: list[str] = []
    k = 0
    while len(tokens) < 4:
        while k < len(blob) and (blob[k : k + 1].isspace() or blob[k : k + 1] == b"#"):
            if blob[k : k + 1] == b"#":
                end = blob.find(b"\n", k)
                k = len(blob) if end < 0 else end + 1
            else:
                k += 1
        start = k
        while k < len(blob) and not blob[k : k + 1].isspace() and blob[k : k + 1] != b"#":
            k += 1
        if start == k:
            problem = f"truncated: {len(tokens)} of 4 fields (magic, width, height, maxval)"
            raise OccupancyMapError(path, "<pgm header>", problem)
        tokens.append(blob[start:k].decode("latin-1"))
    magic = tokens[0]
    try:
        width, height, maxval = (int(t) for t in tokens[1:])
    except ValueError as exc:
        problem = f"width, height and maxval must be integers, got {tokens[1:]}"
        raise OccupancyMapError(path, "<pgm header>", problem) from exc
    if width <= 0 or height <= 0:
        raise OccupancyMapError(path, "<pgm header>", f"size {width} x {height} must be positive")
    if not 1 <= maxval <= 65535:
        raise OccupancyMapError(path, "<pgm header>", f"maxval must be in [1, 65535], got {maxval}")
    return magic, width, height, maxval, k + 1  # one whitespace byte ends the header


def read_pgm(blob: bytes, path: Path) -> tuple[np.ndarray, int]:
    """Grey values (H, W) and maxval of a PGM file, P2 (ASCII) or P5 (binary, 8 or 16 bit)."""
    magic, width, height, maxval, offset = _pgm_header(blob, path)
    n = width * height
    if magic == "P5":
        size = 1 if maxval < 256 else 2
        data = blob[offset : offset + n * size]
        if len(data) < n * size:
            raise OccupancyMapError(
                path, "<pixels>", f"truncated: {len(data)} bytes of pixel data, {width} x {height} needs {n * size}"
            )
        values = np.frombuffer(data, dtype=np.uint8 if size == 1 else ">u2").astype(np.int64)
    else:
        body = re.sub(rb"#[^\n]*", b" ", blob[offset - 1 :]).split()
        if len(body) < n:
            raise OccupancyMapError(path, "<pixels>", f"truncated: {len(body)} values, {width} x {height} needs {n}")
        if len(body) > n:
            raise OccupancyMapError(path, "<pixels>", f"{len(body) - n} values beyond the {width} x {height} pixels")
        try:
            values = np.array([int(t) for t in body], dtype=np.int64)
        except ValueError as exc:
            raise OccupancyMapError(path, "<pixels>", f"not an integer: {exc}") from exc
    if values.min() < 0 or values.max() > maxval:
        raise OccupancyMapError(path, "<pixels>", f"values must be in [0, {maxval}] (maxval), got {values.max()}")
    return values.reshape(height, width), maxval


def read_png(path: Path) -> tuple[np.ndarray, int, np.ndarray | None]:
    """Grey values (H, W) (the mean of the colour channels), maxval and alpha (or None) of a PNG."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as img:
            img.load()
            mode = img.mode
            if mode in ("I;16", "I;16B", "I"):
                arr = np.asarray(img, dtype=np.int64)
                return arr.reshape(arr.shape[:2]), 65535, None
            has_alpha = mode in ("LA", "RGBA", "PA") or (mode == "P" and "transparency" in img.info)
            conv = img.convert("RGBA" if has_alpha else "RGB")
            arr = np.asarray(conv, dtype=np.int64)
    except (OSError, UnidentifiedImageError, ValueError) as exc:
        raise OccupancyMapError(path, "<png>", f"cannot decode: {exc}") from exc
    grey = np.rint(arr[..., :3].mean(axis=-1)).astype(np.int64) if mode not in ("L", "LA", "1") else arr[..., 0]
    return grey, 255, (arr[..., 3] if has_alpha else None)


def read_image(path: str | Path) -> PixelImage:
    """A PGM (P2/P5) or PNG image, told apart by its first bytes, not its name."""
    path = Path(path)
    try:
        blob = path.read_bytes()
    except OSError as exc:
        raise OccupancyMapError(path, "<file>", f"cannot read image: {exc.strerror or exc}") from exc
    digest = hashlib.sha256(blob).hexdigest()
    if blob[:2] in (b"P2", b"P5") and (len(blob) < 3 or blob[2:3].isspace() or blob[2:3] == b"#"):
        values, maxval = read_pgm(blob, path)
        return PixelImage(values.astype(float), maxval, None, digest)
    if blob[:8] == b"\x89PNG\r\n\x1a\n":
        grey, maxval, alpha = read_png(path)
        return PixelImage(grey.astype(float), maxval, alpha, digest)
    head = blob[:2].decode("latin-1", "replace")
    raise OccupancyMapError(path, "<pgm header>", f"unsupported image (magic {head!r}): expected PGM P2/P5 or PNG")


def classify(img: PixelImage, meta: RosMapYaml) -> np.ndarray:
    """Pixel classes (H, W) int8: 0 free, 1 occupied, -1 unknown (stored orientation, row 0 at the top).

    trinary and scale: p = (maxval − v)/maxval (v/maxval when negated); p > occupied_thresh is
    occupied, p < free_thresh free, anything between unknown (scale: fully transparent pixels too).
    raw: v is the occupancy in percent (maxval − v when negated), values above 100 unknown.
    """
    v = img.values
    if meta.mode == "raw":
        v = img.maxval - v if meta.negate else v
        p = v / 100.0
        unknown = v > 100
    else:
        p = v / img.maxval if meta.negate else (img.maxval - v) / img.maxval
        unknown = np.zeros(v.shape, dtype=bool)
        if meta.mode == "scale" and img.alpha is not None:
            unknown = img.alpha == 0
    out = np.full(v.shape, -1, dtype=np.int8)
    out[p > meta.occupied_thresh] = 1
    out[p < meta.free_thresh] = 0
    out[unknown | saved_unknown(img, meta)] = -1
    return out


def saved_unknown(img: PixelImage, meta: RosMapYaml) -> np.ndarray:
    """(H, W) bool: the pixels map_saver wrote as unknown (205 in an 8-bit trinary image, not
    negated), which are unknown whatever the thresholds say: with the ``free_thresh: 0.25`` Nav2's
    map_saver writes when none is given, p(205) = 0.196 would read as free."""
    if meta.mode != "trinary" or meta.negate or img.maxval != 255:
        return np.zeros(img.values.shape, dtype=bool)
    return img.values == SAVED_UNKNOWN


def unknown_misread(img: PixelImage, meta: RosMapYaml) -> int:
    """How many of the :func:`saved_unknown` pixels the thresholds alone would read as free or occupied."""
    mask = saved_unknown(img, meta)
    if not mask.any():
        return 0
    p = (img.maxval - img.values[mask]) / img.maxval
    return int(np.count_nonzero((p > meta.occupied_thresh) | (p < meta.free_thresh)))


# ---- cleaning and cropping (SLAM maps as saved) ------------------------------------------------------


def clean_speckles(classes: np.ndarray, max_px: int) -> tuple[np.ndarray, int, int]:
    """SLAM speckles removed: an occupied component (8-connected) of at most ``max_px`` pixels with
    only free pixels around it (glass, a person, noise) becomes free; a free component (4-connected)
    of at most ``max_px`` pixels (the laser through a gap into the unknown) becomes unknown.
    Returns the classes and the occupied and free pixels changed; ``max_px`` 0 changes nothing."""
    from scipy import ndimage

    out = classes.copy()
    if max_px <= 0:
        return out, 0, 0
    occupied, n_occ = ndimage.label(classes == 1, structure=np.ones((3, 3), dtype=bool))
    sizes = np.bincount(occupied.ravel(), minlength=n_occ + 1)
    small = np.flatnonzero(sizes <= max_px)
    small = small[small > 0]
    cleared = 0
    if len(small):
        candidate = np.isin(occupied, small)
        # a speckle touching the unknown is part of a wall's edge, not a speckle in free space
        near_unknown = ndimage.binary_dilation(classes == -1, structure=np.ones((3, 3), dtype=bool))
        touching = np.unique(occupied[candidate & near_unknown])
        speckle = candidate & ~np.isin(occupied, touching)
        out[speckle] = 0
        cleared = int(np.count_nonzero(speckle))
    free, n_free = ndimage.label(out == 0)
    sizes = np.bincount(free.ravel(), minlength=n_free + 1)
    small = np.flatnonzero(sizes <= max_px)
    small = small[small > 0]
    stray = np.isin(free, small) if len(small) else np.zeros(out.shape, dtype=bool)
    out[stray] = -1
    return out, cleared, int(np.count_nonzero(stray))


def building_window(classes: np.ndarray, path: Path) -> tuple[int, int, int, int]:
    """Rows r0:r1 and columns c0:c1 (stored orientation) of the smallest box holding the building:
    the largest free component (4-connected) and every occupied component (8-connected) touching
    it — its walls and furniture. A SLAM map's unknown margin, and what the laser saw through a
    window or a door beyond the walls, fall outside the box, so the box's edges are the drawn
    walls' outer faces."""
    from scipy import ndimage

    free, n_free = ndimage.label(classes == 0)
    if n_free == 0:
        raise OccupancyMapError(path, "<pixels>", "no free pixel: the map holds no floor")
    main = 1 + int(np.argmax(np.bincount(free.ravel(), minlength=n_free + 1)[1:]))
    room = free == main
    eight = np.ones((3, 3), dtype=bool)
    occupied, _ = ndimage.label(classes == 1, structure=eight)
    touching = np.unique(occupied[ndimage.binary_dilation(room, structure=eight) & (occupied > 0)])
    keep = room | np.isin(occupied, touching)
    rows = np.flatnonzero(keep.any(axis=1))
    cols = np.flatnonzero(keep.any(axis=0))
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


# ---- resampling ------------------------------------------------------------------------------------


def _spans(n_cells: int, n_pixels: int, cell_m: float, pixel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """First and one-past-last pixel index overlapping each cell with positive length (unclipped)."""
    edges = np.arange(n_cells + 1) * cell_m / pixel_m
    lo = np.floor(edges[:-1] + _EPS).astype(np.int64)
    hi = np.ceil(edges[1:] - _EPS).astype(np.int64)
    return lo, hi


def resample_solid(blocking: np.ndarray, pixel_m: float, cell_m: float) -> np.ndarray:
    """Conservative resampling: a cell is solid when any blocking pixel overlaps it with positive area,
    or when it reaches beyond the image (outside is unknown). ``blocking`` (H, W) has row 0 at the
    BOTTOM (min y); the result (ny, nx) covers ceil(extent / cell) cells from the image's lower-left corner.
    """
    h_px, w_px = blocking.shape
    nx = max(1, math.ceil(w_px * pixel_m / cell_m - 1e-6))
    ny = max(1, math.ceil(h_px * pixel_m / cell_m - 1e-6))
    c0, c1 = _spans(nx, w_px, cell_m, pixel_m)
    r0, r1 = _spans(ny, h_px, cell_m, pixel_m)
    table = np.zeros((h_px + 1, w_px + 1), dtype=np.int64)  # summed-area table of blocking pixels
    table[1:, 1:] = np.cumsum(np.cumsum(blocking.astype(np.int64), axis=0), axis=1)
    cc0, cc1 = np.minimum(c0, w_px), np.minimum(c1, w_px)
    rr0, rr1 = np.minimum(r0, h_px), np.minimum(r1, h_px)
    count = table[rr1][:, cc1] - table[rr0][:, cc1] - table[rr1][:, cc0] + table[rr0][:, cc0]
    beyond = (r1 > h_px)[:, None] | (c1 > w_px)[None, :]
    return (count > 0) | beyond


def solid_boxes(solid: np.ndarray, cell_m: float) -> np.ndarray:
    """An exact cover of the solid cells by disjoint axis-aligned boxes (N, 4) x0, y0, x1, y1 in m:
    runs of each row, merged with the identical run of the row below."""
    boxes: list[list[int]] = []  # [i0, j0, i1, j1] in cells
    open_runs: dict[tuple[int, int], int] = {}
    for j in range(solid.shape[0]):
        row = np.concatenate([[False], solid[j], [False]])
        d = np.flatnonzero(np.diff(row.astype(np.int8)))
        runs = list(zip(d[::2].tolist(), d[1::2].tolist(), strict=True))
        still: dict[tuple[int, int], int] = {}
        for run in runs:
            if run in open_runs:
                k = open_runs[run]
                boxes[k][3] = j + 1
            else:
                boxes.append([run[0], j, run[1], j + 1])
                k = len(boxes) - 1
            still[run] = k
        open_runs = still
    arr = np.array(boxes, dtype=float).reshape(-1, 4)
    return arr * cell_m


def coarse_solid(solid: np.ndarray, fine_m: float, cell_m: float, shape: tuple[int, int]) -> np.ndarray:
    """Solid mask on other cells: a cell is solid when its centre is interior to the fine solid set,
    i.e. every fine cell whose closure holds the centre is solid (the rectangles' centre rule)."""
    out = np.ones(shape, dtype=bool)
    axes = []
    for n_out, n_fine in ((shape[0], solid.shape[0]), (shape[1], solid.shape[1])):
        t = (np.arange(n_out) + 0.5) * cell_m / fine_m
        on_edge = np.abs(t - np.rint(t)) < 1e-6
        a = np.where(on_edge, np.rint(t) - 1, np.floor(t)).astype(np.int64)
        b = np.where(on_edge, np.rint(t), np.floor(t)).astype(np.int64)
        axes.append((np.clip(a, 0, n_fine - 1), np.clip(b, 0, n_fine - 1)))
    (ja, jb), (ia, ib) = axes
    for jj in (ja, jb):
        for ii in (ia, ib):
            out &= solid[jj[:, None], ii[None, :]]
    return out


@dataclass(frozen=True, eq=False)
class Occupancy:
    """An imported map's solid mask on the physics grid, with where it came from.

    solid: (ny, nx) bool, row 0 at the south (the world frame); boxes: the same cells as disjoint
    rectangles (N, 4) in m; origin_*: the map-frame position of the world's (0, 0).
    """

    yaml_path: str
    image_path: str
    image_sha256: str
    yaml_sha256: str
    resolution_m: float
    origin_x_m: float
    origin_y_m: float
    pixel_shape: tuple[int, int]
    unknown_pixels: int
    pocket_cells: int
    solid: np.ndarray
    boxes: np.ndarray
    # the load report of a SLAM map as saved (docs/maps.md): the crop (r0, r1, c0, c1) of the stored
    # image to the building, map_saver's unknown pixels the thresholds alone would have misread,
    # occupied speckle pixels freed, stray free pixels made unknown, wall cells opened behind openings
    crop_px: tuple[int, int, int, int] = (0, 0, 0, 0)
    unknown_misread_pixels: int = 0
    speckle_pixels: int = 0
    stray_free_pixels: int = 0
    opened_cells: int = 0

    def report(self) -> str:
        """One line of what loading changed, for logs and ``world-render``."""
        h, w = self.pixel_shape
        r0, r1, c0, c1 = self.crop_px
        crop = "" if (r0, r1, c0, c1) == (0, h, 0, w) else f", cropped to pixels [{r0}:{r1}, {c0}:{c1}] of {h} x {w}"
        return (
            f"{self.unknown_pixels} unknown pixels{crop}, {self.speckle_pixels} speckle and "
            f"{self.stray_free_pixels} stray free pixels cleaned, {self.opened_cells} wall cells opened "
            f"behind the openings, {self.pocket_cells} pocket cells filled"
        )

    def fingerprint(self) -> dict:
        """What a cache key needs: the image's and the YAML's content and the resulting mask."""
        return {
            "image_sha256": self.image_sha256,
            "yaml_sha256": self.yaml_sha256,
            "solid_sha256": hashlib.sha256(np.packbits(self.solid).tobytes()).hexdigest(),
            "shape": list(self.solid.shape),
        }

    def _gaps(self, x_m: float, y_m: float) -> tuple[np.ndarray, np.ndarray]:
        b = self.boxes
        dx = np.maximum(np.maximum(b[:, 0] - x_m, 0.0), x_m - b[:, 2])
        dy = np.maximum(np.maximum(b[:, 1] - y_m, 0.0), y_m - b[:, 3])
        return dx, dy

    def is_clear(self, x_m: float, y_m: float, clearance_m: float) -> bool:
        """No box within ``clearance_m`` of the point, nor touching it (the rectangle maps' rule)."""
        dx, dy = self._gaps(x_m, y_m)
        return not bool(np.any((dx * dx + dy * dy < clearance_m * clearance_m) | ((dx == 0.0) & (dy == 0.0))))

    def clearance(self, x_m: float, y_m: float, wall_m: float) -> float:
        """Distance to the nearest box or ``wall_m``; minus the depth inside the first box holding the point."""
        if len(self.boxes) == 0:
            return wall_m
        dx, dy = self._gaps(x_m, y_m)
        inside = np.flatnonzero((dx == 0.0) & (dy == 0.0))
        if len(inside):
            b = self.boxes[inside[0]]
            return -min(x_m - b[0], b[2] - x_m, y_m - b[1], b[3] - y_m)
        return min(wall_m, float(np.min(np.hypot(dx, dy))))


@dataclass(frozen=True, eq=False)
class LoadedGrid:
    """An occupancy image read, cleaned, cropped to the building and resampled.

    classes: (H, W) int8 pixel classes of the crop (stored orientation; 0 free, 1 occupied, -1
    unknown) after the speckles were cleaned; solid: (ny, nx) the resampled mask, row 0 at the
    south, before any pocket is filled; origin_*: the map-frame position of the crop's lower-left
    corner (the world's (0, 0)); crop: (r0, r1, c0, c1) the crop in the stored image; the counts of
    the load report: unknown pixels the thresholds alone would have misread, occupied speckle
    pixels freed, free speckle pixels made unknown.
    """

    meta: RosMapYaml
    image: PixelImage
    classes: np.ndarray
    solid: np.ndarray
    origin_x_m: float
    origin_y_m: float
    crop: tuple[int, int, int, int]
    unknown_misread: int
    speckles_cleared: int
    stray_free_cleared: int


def load_grid(yaml_path: str | Path, cell_m: float, speckle_max_px: int = 0) -> LoadedGrid:
    """The image of ``yaml_path`` classified, its speckles cleaned (``speckle_max_px``), cropped to
    the building (:func:`building_window`) and resampled onto ``cell_m`` cells (:class:`LoadedGrid`)."""
    meta = read_yaml(yaml_path)
    img = read_image(meta.image)
    classes, cleared, stray = clean_speckles(classify(img, meta), speckle_max_px)
    r0, r1, c0, c1 = building_window(classes, meta.image)
    h_px = classes.shape[0]
    crop = classes[r0:r1, c0:c1]
    solid = resample_solid(crop[::-1] != 0, meta.resolution_m, cell_m)
    return LoadedGrid(
        meta=meta,
        image=img,
        classes=crop,
        solid=solid,
        origin_x_m=round(meta.origin_x_m + c0 * meta.resolution_m, 9),
        origin_y_m=round(meta.origin_y_m + (h_px - r1) * meta.resolution_m, 9),
        crop=(r0, r1, c0, c1),
        unknown_misread=unknown_misread(img, meta),
        speckles_cleared=cleared,
        stray_free_cleared=stray,
    )
