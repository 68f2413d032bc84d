"""The steady mean wind of a map: lattice Boltzmann D2Q9 to steady state, projected onto MAC faces.

Pipeline (docs/wind.md):

1. :func:`solve_wind` runs a D2Q9 BGK lattice Boltzmann model (optional Smagorinsky) on the map's
   cell grid until the velocity stops changing, with half-way bounce-back on walls and obstacles,
   velocity inlets and ρ = 1 pressure outlets by non-equilibrium extrapolation (Guo et al. 2002).
2. The cell-centred momentum is averaged to the MAC faces, faces touching solids and wall faces
   are zeroed, inlet faces get the prescribed inflow, and one pressure-Poisson solve (φ = 0 on the
   outlet faces, zero normal gradient elsewhere) removes the discrete divergence. Only a gradient
   is removed, so the jets, wakes and recirculation of the LBM flow stay.
3. :func:`load_wind` caches the result on disk under a key of the map's content, the parameters
   and :data:`SOLVER_VERSION`.

The numerical core (kernels, projection) is pure; only the ``solve_wind``/``load_wind`` shell
reads the clock, and only for logging and the report.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numba
import numpy as np

from world.cache import content_key, default_cache_dir, load_arrays, save_arrays
from world.flow import WindField
from world.geometry import INLET, OUTLET, WALL, Grid, rasterize
from world.maps import MapError, MapSpec

log = logging.getLogger(__name__)

SOLVER_VERSION = "lbm-d2q9-bgk-nee/projection-1"


class WindSolveError(RuntimeError):
    """The lattice Boltzmann run blew up (NaN or a density far from 1)."""


@dataclass(frozen=True)
class WindParams:
    """Parameters of the steady wind solve.

    eddy_viscosity_m2ps: the effective (turbulent) kinematic viscosity of the mean flow. Real
        indoor air at 0.7 m/s has Re ≈ 5·10⁴ per metre with molecular viscosity (1.5e-5 m²/s):
        turbulent, unsteady, and impossible to resolve on a 5 cm 2D grid. The mean flow is
        modelled instead with an eddy viscosity (a mixing-length estimate u'·ℓ ≈ 0.07 m/s × 0.4 m
        ≈ 0.03 m²/s for 10 % turbulence and ℓ = H/10 in a 4 m room). The default 0.03 m²/s,
        2000× molecular, gives Re_H = U_in·H/ν = 93 on the 4 m room height (H, the inlet span of
        the wind tunnel) and 23 per metre of length. Smaller values were measured not to settle
        on the wind_tunnel map, whose 1.5 m gaps accelerate the flow into 4 m/s jets: 0.015 m²/s
        (Re_H 190) had not settled after 120k steps (residual rising), 0.02 m²/s (Re_H 140)
        needed 150k steps (≈ 40 s at the unloaded step rate, over the budget).
    lattice_inlet_speed: the fastest inlet speed in lattice units (sets the time step,
        dt = U_lb·h/U_in). The jets of the built-in maps reach 6× the inlet speed, so 0.03 keeps
        them at lattice speed ≈ 0.18 (Ma ≈ 0.3); larger is faster but more compressible.
    smagorinsky_cs: Smagorinsky constant added on top of the eddy viscosity (0 = off, i.e. a
        uniform viscosity). 0.1–0.17 stabilises runs at a small ``eddy_viscosity_m2ps``.
    tolerance: steady when max|Δu|/U_lb per step, averaged over ``check_every`` steps, is below it.
    max_steps: give up (with a warning) after this many lattice steps.
    check_every: lattice steps between convergence checks (and INFO log lines every 10 checks).
    """

    eddy_viscosity_m2ps: float = 0.03
    lattice_inlet_speed: float = 0.03
    smagorinsky_cs: float = 0.0
    tolerance: float = 1e-6
    max_steps: int = 200_000
    check_every: int = 250

    def __post_init__(self):
        if not self.eddy_viscosity_m2ps > 0:
            raise ValueError(f"eddy_viscosity_m2ps must be positive, got {self.eddy_viscosity_m2ps}")
        if not 0 < self.lattice_inlet_speed <= 0.2:
            raise ValueError(f"lattice_inlet_speed must be in (0, 0.2], got {self.lattice_inlet_speed}")
        if self.smagorinsky_cs < 0:
            raise ValueError(f"smagorinsky_cs must be >= 0, got {self.smagorinsky_cs}")
        if not self.tolerance > 0:
            raise ValueError(f"tolerance must be positive, got {self.tolerance}")
        if self.max_steps < 1 or self.check_every < 1:
            raise ValueError("max_steps and check_every must be >= 1")

    def reynolds(self, inlet_speed_mps: float, length_m: float) -> float:
        """Effective Reynolds number U·L/ν."""
        return inlet_speed_mps * length_m / self.eddy_viscosity_m2ps

    def tau(self, inlet_speed_mps: float, cell_size_m: float) -> float:
        """BGK relaxation time in lattice units: τ = ½ + 3ν_lb, ν_lb = ν·U_lb/(U_in·h)."""
        nu_lb = self.eddy_viscosity_m2ps * self.lattice_inlet_speed / (inlet_speed_mps * cell_size_m)
        return 0.5 + 3.0 * nu_lb


@dataclass(frozen=True)
class WindSolveReport:
    """What one solve did: lattice steps, final residual, whether it met the tolerance."""

    steps: int
    residual: float  # max|Δu|/U_lb per step over the last check interval
    converged: bool
    tau: float
    reynolds: float  # U_in·H/ν on the domain height H
    max_divergence_before_per_s: float
    max_divergence_after_per_s: float
    lbm_wall_s: float
    projection_wall_s: float


# ---------------------------------------------------------------------------------------------
# D2Q9 lattice: directions 0 rest, 1 E, 2 N, 3 W, 4 S, 5 NE, 6 NW, 7 SW, 8 SE.
_CX = np.array([0, 1, 0, -1, 0, 1, -1, -1, 1], dtype=np.int64)
_CY = np.array([0, 0, 1, 0, -1, 1, 1, -1, -1], dtype=np.int64)
_W = np.array([4 / 9, 1 / 9, 1 / 9, 1 / 9, 1 / 9, 1 / 36, 1 / 36, 1 / 36, 1 / 36])
_OPP = np.array([0, 3, 4, 1, 2, 7, 8, 5, 6], dtype=np.int64)


@numba.njit(cache=True, inline="always")
def _feq(q, rho, ux, uy):
    cu = 3.0 * (_CX[q] * ux + _CY[q] * uy)
    return _W[q] * rho * (1.0 + cu + 0.5 * cu * cu - 1.5 * (ux * ux + uy * uy))


@numba.njit(cache=True, parallel=True)
def _advance(f, g, links, solid, nsteps2, omega0, cs2, bnd_cells, bnd_kind, bnd_u):
    """Run 2·nsteps2 fused pull-stream + collide steps (f -> g -> f); the result is in ``f``.

    links[j, i]: bit q set when the cell upstream along direction q is fluid and inside the
    domain; otherwise the population is half-way bounced back. Boundary cells (bnd_cells: rows
    of j, i, j_inner, i_inner) are overwritten after each step by non-equilibrium extrapolation:
    kind INLET imposes bnd_u with ρ from the inner cell, kind OUTLET imposes ρ = 1 with u from it.
    """
    ny, nx = solid.shape
    tau0 = 1.0 / omega0
    fq = np.empty(9)
    for step in range(2 * nsteps2):
        src = f if step % 2 == 0 else g
        dst = g if step % 2 == 0 else f
        for j in numba.prange(ny):
            fl = np.empty(9)
            for i in range(nx):
                if solid[j, i]:
                    continue
                m = links[j, i]
                for q in range(9):
                    if (m >> q) & 1:
                        fl[q] = src[q, j - _CY[q], i - _CX[q]]
                    else:
                        fl[q] = src[_OPP[q], j, i]
                rho = 0.0
                mx = 0.0
                my = 0.0
                for q in range(9):
                    rho += fl[q]
                    mx += _CX[q] * fl[q]
                    my += _CY[q] * fl[q]
                ux = mx / rho
                uy = my / rho
                omega = omega0
                if cs2 > 0.0:
                    pxx = 0.0
                    pyy = 0.0
                    pxy = 0.0
                    for q in range(9):
                        fn = fl[q] - _feq(q, rho, ux, uy)
                        pxx += _CX[q] * _CX[q] * fn
                        pyy += _CY[q] * _CY[q] * fn
                        pxy += _CX[q] * _CY[q] * fn
                    qn = math.sqrt(2.0 * (pxx * pxx + pyy * pyy + 2.0 * pxy * pxy))
                    omega = 2.0 / (tau0 + math.sqrt(tau0 * tau0 + 18.0 * cs2 * qn / rho))
                for q in range(9):
                    dst[q, j, i] = fl[q] - omega * (fl[q] - _feq(q, rho, ux, uy))
        for k in range(bnd_cells.shape[0]):
            j = bnd_cells[k, 0]
            i = bnd_cells[k, 1]
            jn = bnd_cells[k, 2]
            inn = bnd_cells[k, 3]
            rho_n = 0.0
            mx = 0.0
            my = 0.0
            for q in range(9):
                fq[q] = dst[q, jn, inn]
                rho_n += fq[q]
                mx += _CX[q] * fq[q]
                my += _CY[q] * fq[q]
            ux_n = mx / rho_n
            uy_n = my / rho_n
            if bnd_kind[k] == 1:  # INLET: bnd_u is the lattice inflow velocity
                rho_b, ux_b, uy_b = rho_n, bnd_u[k, 0], bnd_u[k, 1]
            else:  # OUTLET: bnd_u is the unit inward normal; inflow through it is cut off
                un = ux_n * bnd_u[k, 0] + uy_n * bnd_u[k, 1]
                if un > 0.0:
                    ux_n_out = ux_n - un * bnd_u[k, 0]
                    uy_n_out = uy_n - un * bnd_u[k, 1]
                else:
                    ux_n_out = ux_n
                    uy_n_out = uy_n
                rho_b, ux_b, uy_b = 1.0, ux_n_out, uy_n_out
            for q in range(9):
                dst[q, j, i] = _feq(q, rho_b, ux_b, uy_b) + fq[q] - _feq(q, rho_n, ux_n, uy_n)


@numba.njit(cache=True, parallel=True)
def _moments(f, solid):
    """Density and momentum (ρ, ρu_x, ρu_y) of every cell; solid cells get (1, 0, 0)."""
    ny, nx = solid.shape
    rho = np.ones((ny, nx))
    mx = np.zeros((ny, nx))
    my = np.zeros((ny, nx))
    for j in numba.prange(ny):
        for i in range(nx):
            if solid[j, i]:
                continue
            r = 0.0
            a = 0.0
            b = 0.0
            for q in range(9):
                v = f[q, j, i]
                r += v
                a += _CX[q] * v
                b += _CY[q] * v
            rho[j, i] = r
            mx[j, i] = a
            my[j, i] = b
    return rho, mx, my


def _equilibrium(rho: np.ndarray, ux: np.ndarray, uy: np.ndarray) -> np.ndarray:
    cu = 3.0 * (_CX[:, None, None] * ux + _CY[:, None, None] * uy)
    return _W[:, None, None] * rho * (1.0 + cu + 0.5 * cu * cu - 1.5 * (ux * ux + uy * uy))


def _link_mask(solid: np.ndarray) -> np.ndarray:
    """Bit q of cell (j, i) is set when cell (j - c_qy, i - c_qx) exists and is fluid."""
    ny, nx = solid.shape
    padded = np.ones((ny + 2, nx + 2), dtype=bool)
    padded[1:-1, 1:-1] = solid
    links = np.zeros((ny, nx), dtype=np.int64)
    for q in range(9):
        upstream = padded[1 - _CY[q] : 1 - _CY[q] + ny, 1 - _CX[q] : 1 - _CX[q] + nx]
        links |= (~upstream).astype(np.int64) << q
    return links


def _boundary_cells(grid: Grid, u_scale: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cells behind inlet/outlet faces: (j, i, j_inner, i_inner), kind, lattice velocity.

    An inlet face wins over an outlet face of the same (corner) cell; a cell with inlet faces on
    two walls gets the sum of both inflow vectors. Outlet cells carry their unit inward normal
    instead of a velocity. The inner cell is one step inward along the
    face normal(s); if it is solid the cell's own equilibrium is used (inner = itself).
    """
    ny, nx = grid.shape
    cells: dict[tuple[int, int], list] = {}  # (j, i) -> [kind, ux, uy, dj, di]

    def add(j, i, kind, inflow, nj, ni):
        entry = cells.setdefault((j, i), [OUTLET, 0.0, 0.0, 0, 0])
        if kind == INLET:
            if entry[0] == OUTLET:
                entry[:] = [INLET, 0.0, 0.0, 0, 0]
            entry[1] += inflow * ni * u_scale
            entry[2] += inflow * nj * u_scale
        elif entry[0] == INLET:
            return
        entry[3] += nj
        entry[4] += ni

    for wall, kinds, inflow, nj, ni in (
        ("west", grid.west_kind, grid.west_inflow_mps, 0, 1),
        ("east", grid.east_kind, grid.east_inflow_mps, 0, -1),
        ("south", grid.south_kind, grid.south_inflow_mps, 1, 0),
        ("north", grid.north_kind, grid.north_inflow_mps, -1, 0),
    ):
        for k in np.flatnonzero(kinds != WALL):
            if wall in ("west", "east"):
                j, i = int(k), (0 if wall == "west" else nx - 1)
            else:
                j, i = (0 if wall == "south" else ny - 1), int(k)
            if grid.solid[j, i]:
                continue
            add(j, i, int(kinds[k]), float(inflow[k]), nj, ni)

    rows, kind_list, vel = [], [], []
    for (j, i), (kind, ux, uy, dj, di) in sorted(cells.items()):
        jn = min(max(j + int(np.sign(dj)), 0), ny - 1)
        inn = min(max(i + int(np.sign(di)), 0), nx - 1)
        if grid.solid[jn, inn]:
            jn, inn = j, i
        rows.append((j, i, jn, inn))
        kind_list.append(kind)
        if kind == OUTLET:
            norm = math.hypot(di, dj)
            vel.append((di / norm, dj / norm))
        else:
            vel.append((ux, uy))
    return (
        np.array(rows, dtype=np.int64).reshape(-1, 4),
        np.array(kind_list, dtype=np.int64),
        np.array(vel, dtype=np.float64).reshape(-1, 2),
    )


def _fastest_inlet_mps(grid: Grid) -> float:
    speeds = np.concatenate([grid.west_inflow_mps, grid.east_inflow_mps, grid.south_inflow_mps, grid.north_inflow_mps])
    return float(speeds.max()) if speeds.size else 0.0


# ---------------------------------------------------------------------------------------------
# MAC projection


def _active_cells(grid: Grid) -> np.ndarray:
    """Fluid cells in a connected region (4-connectivity) that touches an outlet face.

    Fluid pockets without an outlet carry no mean flow; one with an inlet but no outlet is an
    error (no steady incompressible flow exists).
    """
    import scipy.ndimage  # solving only: a robot reads its wind from the cache

    fluid = ~grid.solid
    labels, n = scipy.ndimage.label(fluid)
    with_outlet = np.zeros(n + 1, dtype=bool)
    with_inlet = np.zeros(n + 1, dtype=bool)
    for kinds, lab in (
        (grid.west_kind, labels[:, 0]),
        (grid.east_kind, labels[:, -1]),
        (grid.south_kind, labels[0, :]),
        (grid.north_kind, labels[-1, :]),
    ):
        with_outlet[lab[kinds == OUTLET]] = True
        with_inlet[lab[kinds == INLET]] = True
    with_outlet[0] = with_inlet[0] = False
    bad = np.flatnonzero(with_inlet & ~with_outlet)
    if bad.size:
        raise ValueError(
            f"{bad.size} fluid region(s) have an inlet but no outlet: no steady incompressible flow exists"
        )
    return with_outlet[labels]


def _initial_faces(
    grid: Grid, cell_u: np.ndarray | None, cell_v: np.ndarray | None, active: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Face velocities before projection: averaged cell velocity on free faces, 0 on faces
    touching solid (or inactive) cells and on wall faces, the prescribed inflow on inlet faces."""
    ny, nx = grid.shape
    u = np.zeros((ny, nx + 1))
    v = np.zeros((ny + 1, nx))
    if cell_u is not None:
        assert cell_v is not None  # the cell velocities come as a pair
        free_u = active[:, :-1] & active[:, 1:]
        free_v = active[:-1, :] & active[1:, :]
        u[:, 1:-1] = np.where(free_u, 0.5 * (cell_u[:, :-1] + cell_u[:, 1:]), 0.0)
        v[1:-1, :] = np.where(free_v, 0.5 * (cell_v[:-1, :] + cell_v[1:, :]), 0.0)
        u[:, 0] = np.where((grid.west_kind == OUTLET) & active[:, 0], cell_u[:, 0], 0.0)
        u[:, -1] = np.where((grid.east_kind == OUTLET) & active[:, -1], cell_u[:, -1], 0.0)
        v[0, :] = np.where((grid.south_kind == OUTLET) & active[0, :], cell_v[0, :], 0.0)
        v[-1, :] = np.where((grid.north_kind == OUTLET) & active[-1, :], cell_v[-1, :], 0.0)
    u[:, 0] = np.where(grid.west_kind == INLET, grid.west_inflow_mps, u[:, 0])
    u[:, -1] = np.where(grid.east_kind == INLET, -grid.east_inflow_mps, u[:, -1])
    v[0, :] = np.where(grid.south_kind == INLET, grid.south_inflow_mps, v[0, :])
    v[-1, :] = np.where(grid.north_kind == INLET, -grid.north_inflow_mps, v[-1, :])
    return u, v


def project(
    grid: Grid, u_face: np.ndarray, v_face: np.ndarray, active: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Make MAC face velocities discretely divergence-free: u ← u − ∇φ.

    φ lives on active fluid cells, with φ = 0 on outlet faces (half a cell from the cell centre)
    and zero normal gradient across walls, inlet faces and faces touching solids, which therefore
    keep their values. Solved directly (sparse LU), so the divergence left is round-off.
    """
    if active is None:
        active = _active_cells(grid)
    h = grid.cell_size_m
    ny, nx = grid.shape
    idx = -np.ones((ny, nx), dtype=np.int64)
    n = int(active.sum())
    idx[active] = np.arange(n)
    div = (np.diff(u_face, axis=1) + np.diff(v_face, axis=0)) / h

    free_u = active[:, :-1] & active[:, 1:]
    free_v = active[:-1, :] & active[1:, :]
    a_u, b_u = idx[:, :-1][free_u], idx[:, 1:][free_u]
    a_v, b_v = idx[:-1, :][free_v], idx[1:, :][free_v]
    out_w = (grid.west_kind == OUTLET) & active[:, 0]
    out_e = (grid.east_kind == OUTLET) & active[:, -1]
    out_s = (grid.south_kind == OUTLET) & active[0, :]
    out_n = (grid.north_kind == OUTLET) & active[-1, :]
    out_cells = np.concatenate([idx[:, 0][out_w], idx[:, -1][out_e], idx[0, :][out_s], idx[-1, :][out_n]])

    a = np.concatenate([a_u, a_v])
    b = np.concatenate([b_u, b_v])
    diag = (np.bincount(a, minlength=n) + np.bincount(b, minlength=n) + 2 * np.bincount(out_cells, minlength=n)).astype(
        float
    )
    rows = np.concatenate([a, b, np.arange(n)])
    cols = np.concatenate([b, a, np.arange(n)])
    vals = np.concatenate([-np.ones(a.size), -np.ones(b.size), diag])
    import scipy.sparse.linalg  # solving only, as above

    k = scipy.sparse.csc_matrix((vals, (rows, cols)), shape=(n, n))
    rhs = -h * h * div[active]
    phi_active = scipy.sparse.linalg.spsolve(k, rhs)
    # one step of iterative refinement takes the residual down to round-off
    phi_active += scipy.sparse.linalg.spsolve(k, rhs - k @ phi_active)
    phi = np.zeros((ny, nx))
    phi[active] = phi_active

    u = u_face.copy()
    v = v_face.copy()
    u[:, 1:-1] -= np.where(free_u, (phi[:, 1:] - phi[:, :-1]) / h, 0.0)
    v[1:-1, :] -= np.where(free_v, (phi[1:, :] - phi[:-1, :]) / h, 0.0)
    u[:, 0] -= np.where(out_w, phi[:, 0] / (0.5 * h), 0.0)
    u[:, -1] -= np.where(out_e, -phi[:, -1] / (0.5 * h), 0.0)
    v[0, :] -= np.where(out_s, phi[0, :] / (0.5 * h), 0.0)
    v[-1, :] -= np.where(out_n, -phi[-1, :] / (0.5 * h), 0.0)
    return u, v


def _project_outflow_only(
    grid: Grid, u_face: np.ndarray, v_face: np.ndarray, active: np.ndarray, max_rounds: int = 50
) -> tuple[np.ndarray, np.ndarray, int]:
    """:func:`project`, then close outlet faces that take air in and project again, until no
    outlet face has inflow. Returns (u, v, number of faces closed)."""
    eps = 1e-9 * max(float(np.abs(u_face).max()), float(np.abs(v_face).max()), 1e-30)
    g = grid
    u0, v0 = u_face.copy(), v_face.copy()
    closed = 0
    for _ in range(max_rounds):
        u, v = project(g, u0, v0, active)
        back = {
            "west": (g.west_kind == OUTLET) & (u[:, 0] > eps),
            "east": (g.east_kind == OUTLET) & (u[:, -1] < -eps),
            "south": (g.south_kind == OUTLET) & (v[0, :] > eps),
            "north": (g.north_kind == OUTLET) & (v[-1, :] < -eps),
        }
        n_back = sum(int(b.sum()) for b in back.values())
        if n_back == 0:
            return u, v, closed
        closed += n_back
        g = replace(
            g,
            west_kind=_closed(g.west_kind, back["west"]),
            east_kind=_closed(g.east_kind, back["east"]),
            south_kind=_closed(g.south_kind, back["south"]),
            north_kind=_closed(g.north_kind, back["north"]),
        )
        u0[:, 0][back["west"]] = 0.0
        u0[:, -1][back["east"]] = 0.0
        v0[0, :][back["south"]] = 0.0
        v0[-1, :][back["north"]] = 0.0
    raise WindSolveError(f"outlet backflow did not vanish after {max_rounds} projection rounds")


def _closed(kind: np.ndarray, back: np.ndarray) -> np.ndarray:
    """A wall's face kinds with the faces flagged in ``back`` turned into WALL (int8)."""
    return np.where(back, WALL, kind).astype(np.int8)


def potential_flow(grid: Grid) -> WindField:
    """The irrotational flow with the same inlets, outlets and obstacles (a baseline, not the wind)."""
    active = _active_cells(grid)
    u, v = _initial_faces(grid, None, None, active)
    u, v = project(grid, u, v, active)
    return WindField(cell_size_m=grid.cell_size_m, solid=grid.solid.copy(), u_face_mps=u, v_face_mps=v)


def vorticity_per_s(field: WindField) -> np.ndarray:
    """Circulation per area ∂v/∂x − ∂u/∂y at interior grid nodes, (ny-1, nx-1) in 1/s."""
    h = field.cell_size_m
    dv = np.diff(field.v_face_mps[1:-1, :], axis=1)
    du = np.diff(field.u_face_mps[:, 1:-1], axis=0)
    return (dv - du) / h


# ---------------------------------------------------------------------------------------------
# Shell: solve, report, cache


def _relax(
    f: np.ndarray,
    g: np.ndarray,
    links: np.ndarray,
    solid: np.ndarray,
    omega0: float,
    cs2: float,
    boundary: tuple,
    u_lb: float,
    params: WindParams,
    t_start: float,
) -> tuple[int, float, np.ndarray, np.ndarray]:
    """Step the lattice until the velocity change per step falls below ``params.tolerance`` (or
    ``max_steps``); returns the steps taken, the last residual and the momenta (ρu, ρv)."""
    bnd_cells, bnd_kind, bnd_u = boundary
    fluid = ~solid
    chunk2 = max(1, params.check_every // 2)
    per_check = 2 * chunk2
    rho, mx, my = _moments(f, solid)
    prev_u, prev_v = mx / rho, my / rho
    steps = 0
    residual = math.inf
    checks = 0
    while steps < params.max_steps:
        _advance(f, g, links, solid, chunk2, omega0, cs2, bnd_cells, bnd_kind, bnd_u)
        steps += per_check
        checks += 1
        rho, mx, my = _moments(f, solid)
        ux, uy = mx / rho, my / rho
        rho_f = rho[fluid]
        if not np.all(np.isfinite(rho_f)) or rho_f.min() < 0.5 or rho_f.max() > 1.5:
            raise WindSolveError(
                f"LBM diverged after {steps} steps (rho in [{np.nanmin(rho_f):.3g}, "
                f"{np.nanmax(rho_f):.3g}]); raise eddy_viscosity_m2ps or lower "
                "lattice_inlet_speed"
            )
        delta = np.maximum(np.abs(ux - prev_u), np.abs(uy - prev_v))[fluid].max()
        residual = float(delta / (u_lb * per_check))
        prev_u, prev_v = ux, uy
        if checks % 10 == 0:
            log.info("wind solve: step %d, residual %.3g, %.1f s", steps, residual, time.perf_counter() - t_start)
        if residual < params.tolerance:
            break
    return steps, residual, mx, my


def _stable_tau(grid: Grid, params: WindParams, u_in: float) -> float:
    """The BGK relaxation time for the fastest inlet ``u_in``; refuses a grid without an inlet and
    a τ too close to ½ for a stable run."""
    ny = grid.shape[0]
    h = grid.cell_size_m
    if u_in <= 0:
        raise ValueError("the grid has no inlet face: there is no wind to solve for")
    tau = params.tau(u_in, h)
    if tau < 0.5005 or (tau < 0.51 and params.smagorinsky_cs == 0):
        raise ValueError(
            f"τ = {tau:.4f} is too close to ½ for a stable run "
            f"(Re_H {params.reynolds(u_in, ny * h):.0f}); raise eddy_viscosity_m2ps or "
            "lattice_inlet_speed, or set smagorinsky_cs ≈ 0.15"
        )
    return tau


def _initial_populations(grid: Grid, scale: float) -> np.ndarray:
    """Equilibrium populations at ρ = 1 of the potential flow (lattice units): the jets then only
    have to form, not travel the domain."""
    ny, nx = grid.shape
    pot = potential_flow(grid)
    vel0 = pot.cell_velocity_mps() * scale
    return _equilibrium(np.ones((ny, nx)), vel0[..., 0], vel0[..., 1])


def _log_solve_start(grid: Grid, params: WindParams, u_in: float, tau: float) -> None:
    ny, nx = grid.shape
    h = grid.cell_size_m
    log.info(
        "wind solve: %dx%d cells, U_in %.3g m/s, nu_eff %.3g m2/s, Re_H %.0f (H = %.1f m), tau %.4f, "
        "U_lb %.3g, Cs %.3g",
        ny,
        nx,
        u_in,
        params.eddy_viscosity_m2ps,
        params.reynolds(u_in, ny * h),
        ny * h,
        tau,
        params.lattice_inlet_speed,
        params.smagorinsky_cs,
    )


def _log_relax_outcome(
    params: WindParams, converged: bool, steps: int, residual: float, reynolds: float, wall_s: float
) -> None:
    if converged:
        log.info("wind solve: steady after %d steps, residual %.3g, %.1f s", steps, residual, wall_s)
    else:
        log.warning(
            "wind solve: NOT steady after %d steps (residual %.3g > tolerance %.3g); the flow "
            "may be unsteady at Re_H %.0f: raise eddy_viscosity_m2ps",
            steps,
            residual,
            params.tolerance,
            reynolds,
        )


def _faces_from_momentum(
    grid: Grid, cell_u: np.ndarray, cell_v: np.ndarray, active: np.ndarray
) -> tuple[WindField, float, float, int]:
    """The cell momenta (m/s) on MAC faces, projected (outlet backflow closed): (field, max|div|
    before and after the projection in 1/s, outlet faces closed)."""
    h = grid.cell_size_m
    u0, v0 = _initial_faces(grid, cell_u, cell_v, active)
    div0 = float(np.abs((np.diff(u0, axis=1) + np.diff(v0, axis=0)) / h).max())
    u, v, n_closed = _project_outflow_only(grid, u0, v0, active)
    field = WindField(cell_size_m=h, solid=grid.solid.copy(), u_face_mps=u, v_face_mps=v)
    div1 = float(np.abs(field.divergence_per_s()).max())
    return field, div0, div1, n_closed


def solve_wind_report(grid: Grid, params: WindParams = WindParams()) -> tuple[WindField, WindSolveReport]:
    """:func:`solve_wind` that also returns what the solve did."""
    t_start = time.perf_counter()
    ny = grid.shape[0]
    h = grid.cell_size_m
    u_in = _fastest_inlet_mps(grid)
    tau = _stable_tau(grid, params, u_in)
    u_lb = params.lattice_inlet_speed
    scale = u_lb / u_in  # lattice velocity per m/s
    active = _active_cells(grid)
    solid = np.ascontiguousarray(grid.solid)
    links = _link_mask(solid)
    boundary = _boundary_cells(grid, scale)
    f = _initial_populations(grid, scale)
    g = f.copy()
    omega0 = 1.0 / tau
    cs2 = params.smagorinsky_cs**2
    _log_solve_start(grid, params, u_in, tau)

    steps, residual, mx, my = _relax(f, g, links, solid, omega0, cs2, boundary, u_lb, params, t_start)
    converged = residual < params.tolerance
    t_lbm = time.perf_counter()
    _log_relax_outcome(params, converged, steps, residual, params.reynolds(u_in, ny * h), t_lbm - t_start)

    # momentum ρu in m/s: divergence-free in the steady state
    field, div0, div1, n_closed = _faces_from_momentum(grid, mx / scale, my / scale, active)
    t_end = time.perf_counter()
    log.info(
        "wind projection: max|div| %.3g -> %.3g 1/s, %d outlet faces with backflow closed, %.2f s; total %.1f s",
        div0,
        div1,
        n_closed,
        t_end - t_lbm,
        t_end - t_start,
    )
    report = WindSolveReport(
        steps=steps,
        residual=residual,
        converged=converged,
        tau=tau,
        reynolds=params.reynolds(u_in, ny * h),
        max_divergence_before_per_s=div0,
        max_divergence_after_per_s=div1,
        lbm_wall_s=t_lbm - t_start,
        projection_wall_s=t_end - t_lbm,
    )
    return field, report


def solve_wind(grid: Grid, params: WindParams = WindParams()) -> WindField:
    """The steady, discretely divergence-free wind of ``grid`` (LBM to steady state, projected)."""
    return solve_wind_report(grid, params)[0]


def wind_cache_key(spec: MapSpec, params: WindParams) -> str:
    return content_key(spec.content_hash(), asdict(params), SOLVER_VERSION)


def wind_cache_path(spec: MapSpec, params: WindParams = WindParams(), cache_dir=None) -> Path:
    """``default_cache_dir(cache_dir)/wind/<key>.npz``."""
    return default_cache_dir(cache_dir) / "wind" / f"{wind_cache_key(spec, params)}.npz"


def save_wind(path: Path, key: str, field: WindField) -> None:
    save_arrays(
        path,
        key,
        {
            "cell_size_m": np.array(field.cell_size_m),
            "solid": field.solid,
            "u_face_mps": field.u_face_mps,
            "v_face_mps": field.v_face_mps,
        },
    )


def _field_from_arrays(arrays: dict[str, np.ndarray], grid: Grid) -> WindField | None:
    try:
        h = float(arrays["cell_size_m"])
        solid = arrays["solid"]
        u = arrays["u_face_mps"]
        v = arrays["v_face_mps"]
    except (KeyError, TypeError, ValueError):
        return None
    ny, nx = grid.shape
    if (
        h != grid.cell_size_m
        or solid.shape != (ny, nx)
        or u.shape != (ny, nx + 1)
        or v.shape != (ny + 1, nx)
        or not np.array_equal(solid, grid.solid)
    ):
        return None
    return WindField(cell_size_m=h, solid=solid.astype(bool), u_face_mps=u, v_face_mps=v)


IMPORTED_MAX_RELATIVE_DIVERGENCE = 1e-10


def load_imported_wind(spec: MapSpec, grid: Grid) -> WindField:
    """The imported mean wind a map names (``wind = "x.npz"``): MAC faces on the map's grid, checked
    for shape, solid mask, finiteness and discrete divergence (max|div|·h / max|u| ≤ 1e-10)."""
    assert spec.wind_file is not None
    path = Path(spec.wind_file.path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in ("cell_size_m", "solid", "u_face_mps", "v_face_mps")}
    except (OSError, ValueError, KeyError, EOFError) as exc:
        raise MapError(path, "wind", f"not a wind .npz with cell_size_m, solid, u_face_mps, v_face_mps: {exc}") from exc
    field = _field_from_arrays(arrays, grid)
    if field is None:
        raise MapError(path, "wind", f"does not match the map's {grid.shape} grid of {grid.cell_size_m} m cells")
    if not (np.all(np.isfinite(field.u_face_mps)) and np.all(np.isfinite(field.v_face_mps))):
        raise MapError(path, "wind", "face velocities are not all finite")
    top = max(float(np.abs(field.u_face_mps).max()), float(np.abs(field.v_face_mps).max()), 1e-300)
    rel = float(np.abs(field.divergence_per_s()).max()) * grid.cell_size_m / top
    if rel > IMPORTED_MAX_RELATIVE_DIVERGENCE:
        raise MapError(path, "wind", f"relative divergence {rel:.2e} exceeds {IMPORTED_MAX_RELATIVE_DIVERGENCE:g}")
    log.debug("imported wind of map %r read from %s", spec.name, path)
    return field


def load_wind(spec: MapSpec, params: WindParams = WindParams(), cache_dir=None) -> WindField:
    """The wind of ``spec``: from the on-disk cache when an intact file for these inputs exists,
    else solved once and stored. Cache dir: ``cache_dir``, else $GSL_SWARM_CACHE, else
    ~/.cache/gsl-swarm; files are ``<dir>/wind/<key>.npz``."""
    grid = rasterize(spec)
    if spec.wind_file is not None:  # an imported wind (world-import-gaden): read, not solved
        return load_imported_wind(spec, grid)
    key = wind_cache_key(spec, params)
    path = default_cache_dir(cache_dir) / "wind" / f"{key}.npz"
    t0 = time.perf_counter()
    arrays = load_arrays(path, key)
    if arrays is not None:
        field = _field_from_arrays(arrays, grid)
        if field is not None:
            log.debug("wind of map %r loaded from %s in %.3f s", spec.name, path, time.perf_counter() - t0)
            return field
        log.warning("cache file %s does not match map %r's grid; rebuilding", path, spec.name)
    # INFO on a cache miss only: the solve takes seconds to a minute, and a command line shows it
    log.info("solving the wind of map %r (first run, cached afterwards) ...", spec.name)
    field = solve_wind(grid, params)
    save_wind(path, key, field)
    log.info("wind of map %r solved and stored at %s in %.1f s", spec.name, path, time.perf_counter() - t0)
    return field
