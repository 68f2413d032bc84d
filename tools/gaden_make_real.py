"""A GADEN scenario built the way GADEN builds real ones (docs/maps.md, "GADEN scenarios"), its CFD
run as a point cloud, and their imports: ``configs/maps/examples/gaden_real/gaden_real.toml`` and
``gaden_real_cfd.toml``. (A tool, not data: it writes the scenario with world.gaden's writers, which
configs/, the data package, may not import.)

GADEN's preprocessing takes the bounding box of a building's STL as the domain, so the box is all
wall: here an 11 m x 12 m x 3 m box on 0.1 m cells (110 x 120 x 30) whose frame starts at
(-4.0, -3.0, 0.0), 0.4 m thick outer walls, a floor and a ceiling slab, a solid mass east of the
building that the flood fill cannot reach, two rooms joined by a doorway, a table (top and legs),
a shelf and a column. Outlets are code-2 cells inside the box: a window slab in the east wall
(behind a free niche), a door slab in the north wall, an exhaust grille in the ceiling; the box's
faces are all wall. Inlets are
not marked: a supply patch on the west wall's inner face and a ceiling diffuser, where the wind
points away from the wall face. The wind is a 3-D flow: the potential flow between those inlets and
outlets (discretely incompressible in 3-D, so the slice at robot height has air leaving and
entering vertically under the diffuser and the grille) plus a swirl in each room and a seeded 3 %
jitter (GADEN assigns each cell the nearest CFD cell's velocity), zero in solid cells.

    .venv/bin/python -m tools.gaden_make_real [--format binary-3.x] [--keep DIR]

writes the scenario and its CFD run as ParaView's cell-centres CSV (:func:`write_cell_centers`) in
a temp dir, or DIR, and imports both at 0.5 m: the scenario with world-import-gaden into
``gaden_real.toml``, the CSV with world-import-cfd into ``gaden_real_cfd.toml``. Deterministic: the same
arguments give the same files. :func:`build` takes ``cell_m`` so that tests build it coarser.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from tools.cli import ArgumentParser, out_folder
from world import gaden

ROOT = Path(__file__).resolve().parents[1]
HERE = ROOT / "configs" / "maps" / "examples"  # where the imports go

ORIGIN = (-4.0, -3.0, 0.0)
SIZE_M = (11.0, 12.0, 3.0)
INLET_SPEED_MPS = 0.8  # the west supply patch
DIFFUSER_SPEED_MPS = 0.5  # the ceiling diffuser, downwards
SWIRL_MPS = 0.12  # peak speed of each room's swirl
JITTER = 0.03  # relative, seeded
# the import's regions, GADEN frame (m): the source in the south room's west half under the diffuser,
# the robots start at its east end, downwind, by the window
SOURCE_REGION = "-3.2,0.6,-0.2,2.4"
START_REGION = "3.8,0.8,5.0,2.4"


@dataclass(frozen=True)
class Scenario:
    """codes (NZ, NX, NY) int8 and the cell-centred wind u, v, w (NZ, NX, NY) in m/s."""

    cell_m: float
    codes: np.ndarray
    u: np.ndarray
    v: np.ndarray
    w: np.ndarray


def _box(x, y, z, x0, x1, y0, y1, z0, z1):
    return (x > x0) & (x < x1) & (y > y0) & (y < y1) & (z > z0) & (z < z1)


def geometry(cell_m: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Codes (NZ, NX, NY) and the CFD run's boundary patches, boolean (NZ, NX, NY): "west" (cells
    whose west face supplies air), "ceiling" (whose top face supplies air), "out_x", "out_y",
    "out_z" (outlet cells whose east / north / top face is an outlet patch, pressure 0)."""
    n = [round(s / cell_m) for s in SIZE_M]
    x, y, z = (((np.arange(k) + 0.5) * cell_m) for k in n)
    Z, X, Y = np.meshgrid(z, x, y, indexing="ij")
    free = _box(X, Y, Z, 0.4, 9.4, 0.4, 11.6, 0.2, 2.6)
    free &= ~(_box(X, Y, Z, 0.4, 9.4, 5.8, 6.2, 0, 3) & ~_box(X, Y, Z, 4.0, 5.2, 5.8, 6.2, 0, 2.1))  # partition
    table_top = _box(X, Y, Z, 1.4, 3.4, 1.8, 3.2, 0.7, 0.8)
    legs = np.zeros_like(free)
    for lx in (1.5, 3.3):
        for ly in (1.9, 3.1):
            legs |= (np.abs(X - lx) < 0.5 * cell_m + 1e-9) & (np.abs(Y - ly) < 0.5 * cell_m + 1e-9) & (Z < 0.7)
    free &= ~(table_top | legs)
    free &= ~_box(X, Y, Z, 6.0, 6.4, 8.0, 11.0, 0, 2.0)  # shelf
    free &= ~(((X - 7.0) ** 2 + (Y - 3.0) ** 2 < 0.3**2) & (Z < 2.6))  # column
    codes = np.where(free, gaden.FREE, gaden.OBSTACLE).astype(np.int8)
    # the east window: a free niche in the wall's inner half, the outlet slab behind it; the rest solid
    window = _box(X, Y, Z, 9.4, 9.8, 1.6, 3.6, 0.3, 1.8)
    codes[window & (X < 9.6)] = gaden.FREE
    codes[window & (X > 9.6)] = gaden.OUTLET_CELL
    codes[_box(X, Y, Z, 6.8, 8.0, 11.6, 11.8, 0.2, 2.1)] = gaden.OUTLET_CELL  # the north door, in the wall
    codes[_box(X, Y, Z, 2.0, 3.0, 9.6, 10.6, 2.6, 2.6 + cell_m)] = gaden.OUTLET_CELL  # the ceiling grille
    west = _box(X, Y, Z, 0.4, 0.4 + cell_m, 8.0, 9.6, 0.2, 2.0)
    ceiling = _box(X, Y, Z, 2.0, 3.0, 3.5, 4.5, 2.6 - cell_m, 2.6)
    # the outlet patches of the CFD run: the outer faces of the outlet cells (axis 1 x, 2 y, 0 z, upwards)
    outlet = codes == gaden.OUTLET_CELL
    out_x = outlet & _box(X, Y, Z, 9.8 - cell_m, 9.8, 0, 12, 0, 3)
    out_y = outlet & _box(X, Y, Z, 0, 11, 11.8 - cell_m, 11.8, 0, 3)
    out_z = outlet & _box(X, Y, Z, 0, 11, 0, 12, 2.6, 2.6 + cell_m)
    return codes, {"west": west, "ceiling": ceiling, "out_x": out_x, "out_y": out_y, "out_z": out_z}


def potential_flow(codes: np.ndarray, inlets: dict[str, np.ndarray], cell_m: float) -> list[np.ndarray]:
    """Face velocities of the 3-D potential flow (u = −∇φ on the faces, ∇·u = 0 on every free or
    outlet cell): the inlet faces' normal velocity given, φ = 0 on the outlet patches, no flux
    through solids. Returns the z, x and y face velocities, (NZ+1, NX, NY), (NZ, NX+1, NY),
    (NZ, NX, NY+1)."""
    fluid = codes != gaden.OBSTACLE
    unknown = fluid
    idx = -np.ones(codes.shape, dtype=np.int64)
    idx[unknown] = np.arange(int(unknown.sum()))
    rows, cols, diag = [], [], np.zeros(int(unknown.sum()))
    for axis in range(3):
        a = [slice(None)] * 3
        b = [slice(None)] * 3
        a[axis], b[axis] = slice(None, -1), slice(1, None)
        pair = fluid[tuple(a)] & fluid[tuple(b)]
        ia, ib = idx[tuple(a)][pair], idx[tuple(b)][pair]
        for i, j in ((ia, ib), (ib, ia)):
            np.add.at(diag, i[i >= 0], 1.0)
            both = (i >= 0) & (j >= 0)
            rows.append(i[both])
            cols.append(j[both])
    for key in ("out_x", "out_y", "out_z"):
        np.add.at(diag, idx[inlets[key]], 2.0)  # φ = 0 half a cell away
    n = diag.size
    r = np.concatenate([*rows, np.arange(n)])
    c = np.concatenate([*cols, np.arange(n)])
    vals = np.concatenate([-np.ones(sum(len(k) for k in rows)), diag])
    mat = scipy.sparse.csr_matrix((vals, (r, c)), shape=(n, n))
    rhs = np.zeros(n)
    np.add.at(rhs, idx[inlets["west"]], cell_m * INLET_SPEED_MPS)
    np.add.at(rhs, idx[inlets["ceiling"]], cell_m * DIFFUSER_SPEED_MPS)
    phi_free, info = scipy.sparse.linalg.cg(mat, rhs, rtol=1e-10, maxiter=20000)
    if info != 0:
        raise RuntimeError(f"the potential flow did not converge (cg info {info})")
    phi = np.zeros(codes.shape)
    phi[unknown] = phi_free
    faces = []
    for axis in range(3):
        shape = list(codes.shape)
        shape[axis] += 1
        f = np.zeros(shape)
        a = [slice(None)] * 3
        b = [slice(None)] * 3
        a[axis], b[axis] = slice(None, -1), slice(1, None)
        pair = fluid[tuple(a)] & fluid[tuple(b)]
        inner = [slice(None)] * 3
        inner[axis] = slice(1, -1)
        f[tuple(inner)] = np.where(pair, (phi[tuple(a)] - phi[tuple(b)]) / cell_m, 0.0)
        faces.append(f)
    # the supplied faces: the west patch's west faces (x), the diffuser's top faces (z, downwards)
    zs, xs, ys = np.nonzero(inlets["west"])
    faces[1][zs, xs, ys] = INLET_SPEED_MPS
    zs, xs, ys = np.nonzero(inlets["ceiling"])
    faces[0][zs + 1, xs, ys] = -DIFFUSER_SPEED_MPS
    for axis, key in ((1, "out_x"), (2, "out_y"), (0, "out_z")):
        zs, xs, ys = np.nonzero(inlets[key])
        at = [zs, xs, ys]
        at[axis] = at[axis] + 1
        faces[axis][tuple(at)] = 2.0 * phi[zs, xs, ys] / cell_m
    return faces


def _swirl(codes: np.ndarray, cell_m: float) -> tuple[np.ndarray, np.ndarray]:
    """A divergence-free swirl in each room: u = ∂ψ/∂y, v = −∂ψ/∂x of ψ = S·sin·sin over the room,
    opposite senses in the two rooms, weaker near floor and ceiling."""
    nz, nx, ny = codes.shape
    x, y, z = (((np.arange(k) + 0.5) * cell_m) for k in (nx, ny, nz))
    xx, yy = np.meshgrid(x, y, indexing="ij")
    u = np.zeros((nx, ny))
    v = np.zeros((nx, ny))
    for (x0, x1, y0, y1), sense in (((0.4, 9.4, 0.4, 5.8), 1.0), ((0.4, 9.4, 6.2, 11.6), -1.0)):
        inside = (xx > x0) & (xx < x1) & (yy > y0) & (yy < y1)
        kx, ky = np.pi / (x1 - x0), np.pi / (y1 - y0)
        amp = sense * SWIRL_MPS / max(kx, ky)
        sx, cx = np.sin(kx * (xx - x0)), np.cos(kx * (xx - x0))
        sy, cy = np.sin(ky * (yy - y0)), np.cos(ky * (yy - y0))
        u += np.where(inside, amp * ky * sx * cy, 0.0)
        v += np.where(inside, -amp * kx * cx * sy, 0.0)
    prof = np.sin(np.pi * np.clip(z / SIZE_M[2], 0, 1))[:, None, None]
    return prof * u[None], prof * v[None]


def build(cell_m: float = 0.1, seed: int = 0) -> Scenario:
    codes, inlets = geometry(cell_m)
    fz, fx, fy = potential_flow(codes, inlets, cell_m)
    # a cell's velocity is the mean of its two faces on each axis (what a CFD cell centre holds)
    w = 0.5 * (fz[:-1] + fz[1:])
    u = 0.5 * (fx[:, :-1] + fx[:, 1:])
    v = 0.5 * (fy[:, :, :-1] + fy[:, :, 1:])
    su, sv = _swirl(codes, cell_m)
    u, v = u + su, v + sv
    rng = np.random.default_rng(seed)
    for c in (u, v, w):
        c *= 1.0 + JITTER * rng.standard_normal(c.shape)
        c[codes == gaden.OBSTACLE] = 0.0
    return Scenario(cell_m, codes, u, v, w)


def write(root: Path, scenario: Scenario, fmt: str) -> None:
    """The scenario as GADEN writes it: OccupancyGrid3D.csv and the wind of index 0 in ``fmt``."""
    root.mkdir(parents=True, exist_ok=True)
    gaden.write_occupancy(root / gaden.OCCUPANCY_FILE, ORIGIN, scenario.cell_m, scenario.codes)
    gaden.write_wind(root, fmt, 0, scenario.u, scenario.v, scenario.w)


def write_cell_centers(path: Path, scenario: Scenario, seed: int = 1) -> int:
    """The CFD run behind the scenario as ParaView's "Cell Centers" CSV export writes it: one row per
    CFD cell, unstructured (0 to 3 points at random places in each free or outlet cell, so some
    cells get none and some several), the wind of the cell with a 5 % seeded jitter per point;
    columns in ParaView's order with the pressure first, the header quoted. Returns the rows."""
    rng = np.random.default_rng(seed)
    nz, nx, ny = scenario.codes.shape
    fluid = np.argwhere(scenario.codes != gaden.OBSTACLE)  # (z, x, y)
    per_cell = rng.integers(0, 4, len(fluid))
    cells = np.repeat(fluid, per_cell, axis=0)
    z, x, y = cells.T
    xyz = (np.stack([x, y, z], axis=1) + rng.uniform(0.05, 0.95, (len(cells), 3))) * scenario.cell_m
    xyz += np.array(ORIGIN)
    vel = np.stack([c[z, x, y] for c in (scenario.u, scenario.v, scenario.w)], axis=1)
    vel *= 1.0 + 0.05 * rng.standard_normal(vel.shape)
    p = rng.standard_normal(len(cells))
    header = ",".join(f'"{c}"' for c in ("p", "U:0", "U:1", "U:2", "Points:0", "Points:1", "Points:2"))
    table = np.column_stack([p, vel, xyz])
    np.savetxt(path, table, delimiter=",", header=header, comments="", fmt="%.9g")
    return len(cells)


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="python -m tools.gaden_make_real", description=__doc__.split("\n\n")[0])
    parser.add_argument("--format", choices=gaden.FORMATS, default="binary-3.x")
    parser.add_argument("--keep", help="write the scenario and its CFD CSV into this folder instead of a temp dir")
    parser.add_argument(
        "--out",
        type=out_folder("gaden_real.toml"),
        default=str(HERE / "gaden_real"),
        help="folder of gaden_real.toml and gaden_real_cfd.toml (a path ending in .toml: the first)",
    )
    args = parser.parse_args(argv)
    out = Path(args.out)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.keep) if args.keep else Path(tmp) / "gaden_real"
        scenario = build()
        write(root, scenario, args.format)
        cells = root / "cell_centers.csv"
        write_cell_centers(cells, scenario)
        regions = ["--source-region", SOURCE_REGION, "--start-region", START_REGION]
        gaden_cmd = [sys.executable, "-m", "tools.gaden_import", str(root), "--height", "0.5", "--out", str(out)]
        cfd_out = out.with_name(f"{out.stem}_cfd.toml")
        cfd_cmd = [
            sys.executable,
            "-m",
            "tools.cfd_import",
            str(cells),
            "--occupancy",
            str(root / gaden.OCCUPANCY_FILE),
        ]
        cfd_cmd += ["--height", "0.5", "--out", str(cfd_out)]
        for cmd in (gaden_cmd, cfd_cmd):
            rc = subprocess.run([*cmd, *regions], cwd=ROOT, check=False).returncode
            if rc:
                return rc
        return 0


if __name__ == "__main__":
    sys.exit(main())
