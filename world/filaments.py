"""Gas ground truth: an intermittent filament model (Farrell et al. 2002, as in GADEN), vectorised.

Each filament is a 2-D Gaussian puff of mass ``M`` (ppm·m²) at a position ``x_f`` with a width
``σ_f``. Per step of ``dt``:

- **release**: ``release_rate_hz · dt`` filaments through a fractional accumulator (a
  deterministic count); each new filament is placed at the source (±``source_jitter_m``) and is
  advanced only for the part of the step after its release instant, so the release is continuous
  in time and does not depend on ``dt``;
- **advection**: by the bilinear cell-centre wind rotated by a global wind-angle meander
  ``θ_t`` (``R(θ_t)·u(x)``), midpoint rule by default (Euler on request);
- **random walk**: ``N(0, 2·D·dt)`` per axis;
- **width growth**: ``σ² ← σ² + γ·dt`` (Farrell's ``dσ/dt = γ/(2σ)``);
- **walls and obstacles**: the move is tried in full; if it ends in a solid cell or leaves the
  domain through a wall or inlet face, the y part of the move is dropped; failing that the x
  part; failing that the filament stays where it was (GADEN-like removal of the wall-normal
  component; for the random walk this is a Metropolis rejection against a uniform density, so
  walls are zero-flux);
- **outlet**: a move that leaves the domain through an outlet face deletes the filament;
- **meander**: ``θ`` follows an Ornstein–Uhlenbeck process (std ``meander_std_rad``, time scale
  ``meander_time_s``) with its exact discretisation, so its statistics do not depend on ``dt``.

Concentration at a point: ``C(q) = Σ_f M_f/(2πσ_f²) · exp(−|q − x_f|²/(2σ_f²))`` (ppm), cut off
beyond ``kernel_cutoff_sigmas·σ_f``.

Pure: the only randomness is the ``np.random.Generator`` passed in; the same seed gives the same
run bit for bit. The derived wind arrays of a (wind, grid) pair are memoised by identity (both are
immutable by contract).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numba
import numpy as np

from world.flow import WindField, bilinear
from world.geometry import OUTLET, Grid

_OK, _BLOCKED, _GONE = 0, 1, 2


@dataclass(frozen=True)
class FilamentParams:
    """Parameters of the filament model (the defaults of docs/architecture.md as docs/gas.md tuned them)."""

    dt_s: float = 0.1
    release_rate_hz: float = 50.0  # filaments per second
    release_ppm_m2ps: float = 10.0  # source strength of the 2-D source, ppm·m²/s
    initial_width_m: float = 0.1  # σ0
    width_growth_m2ps: float = 1e-4  # γ in σ² = σ0² + γ·age
    diffusivity_m2ps: float = 0.04  # D of the random walk, step N(0, 2·D·dt) per axis (docs/gas.md)
    meander: bool = True  # wind-angle meander on/off
    meander_std_rad: float = 0.2  # stationary std of the OU angle (docs/gas.md: why not 0.35)
    meander_time_s: float = 3.0  # OU correlation time
    source_jitter_m: float = 0.01  # new filaments uniform in ±jitter around the source
    max_filaments: int = 20000  # cap on live filaments (the oldest are dropped)
    kernel_cutoff_sigmas: float = 4.0  # kernel is 0 beyond this many σ (inf: no cut-off)
    advection: str = "midpoint"  # "midpoint" (2nd order) or "euler"
    warm_up_s: float = 80.0  # default warm-up before robots start

    def __post_init__(self):
        positive = ("dt_s", "release_rate_hz", "initial_width_m", "meander_time_s", "kernel_cutoff_sigmas")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"FilamentParams.{name} must be > 0, got {getattr(self, name)}")
        for name in (
            "release_ppm_m2ps",
            "width_growth_m2ps",
            "diffusivity_m2ps",
            "meander_std_rad",
            "source_jitter_m",
            "warm_up_s",
        ):
            if not getattr(self, name) >= 0:
                raise ValueError(f"FilamentParams.{name} must be >= 0, got {getattr(self, name)}")
        if self.max_filaments < 1:
            raise ValueError(f"FilamentParams.max_filaments must be >= 1, got {self.max_filaments}")
        if self.advection not in ("midpoint", "euler"):
            raise ValueError(f"FilamentParams.advection must be 'midpoint' or 'euler', got {self.advection!r}")

    @property
    def filament_mass_ppm_m2(self) -> float:
        """Mass carried by one filament: Q / rate."""
        return self.release_ppm_m2ps / self.release_rate_hz

    @property
    def effective_diffusivity_m2ps(self) -> float:
        """K = D + γ/2: the eddy diffusivity the mean plume sees (random walk plus kernel growth)."""
        return self.diffusivity_m2ps + 0.5 * self.width_growth_m2ps

    @property
    def meander_on(self) -> bool:
        return self.meander and self.meander_std_rad > 0.0


@dataclass(frozen=True, eq=False)
class FilamentState:
    """The live filaments (stored oldest first) and the model's scalar state.

    positions_m (N, 2); sigma2_m2 (N,) kernel variance σ²; mass_ppm_m2 (N,); ids (N,) int64,
    the release index of each filament (0, 1, 2, ...). Counters: released = live + removed at the
    outlet + dropped by the cap.
    """

    positions_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    sigma2_m2: np.ndarray = field(default_factory=lambda: np.zeros(0))
    mass_ppm_m2: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    meander_rad: float = 0.0
    release_accumulator: float = 0.0
    time_s: float = 0.0
    n_released: int = 0
    n_removed_outlet: int = 0
    n_removed_cap: int = 0

    @property
    def n_live(self) -> int:
        return int(self.positions_m.shape[0])


def empty_state() -> FilamentState:
    """No filaments, meander angle 0, t = 0."""
    return FilamentState()


@dataclass(frozen=True, eq=False)
class _Domain:
    h: float
    width_m: float
    height_m: float
    vel: np.ndarray  # (ny, nx, 2) cell-centre wind, zero in solids
    solid: np.ndarray  # (ny, nx)
    outlet: tuple  # west (ny,), east (ny,), south (nx,), north (nx,) bool: face is an outlet


@lru_cache(maxsize=8)
def _domain(wind: WindField, grid: Grid) -> _Domain:
    if wind.shape != grid.shape or abs(wind.cell_size_m - grid.cell_size_m) > 1e-12:
        raise ValueError(
            f"wind grid {wind.shape} @ {wind.cell_size_m} m does not match map grid {grid.shape} @ {grid.cell_size_m} m"
        )
    ny, nx = grid.shape
    h = grid.cell_size_m
    solid = np.ascontiguousarray(np.asarray(grid.solid, dtype=bool) | np.asarray(wind.solid, dtype=bool))
    vel = wind.cell_velocity_mps()
    vel[solid] = 0.0
    outlet = tuple(
        np.ascontiguousarray(np.asarray(k) == OUTLET)
        for k in (grid.west_kind, grid.east_kind, grid.south_kind, grid.north_kind)
    )
    return _Domain(h=h, width_m=nx * h, height_m=ny * h, vel=vel, solid=solid, outlet=outlet)


def _move(dom: _Domain, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Apply the wall rule to the proposed moves p -> q: (new positions, keep mask)."""
    return _move_kernel(
        np.ascontiguousarray(p, dtype=np.float64),
        np.ascontiguousarray(q, dtype=np.float64),
        dom.solid,
        dom.h,
        dom.width_m,
        dom.height_m,
        *dom.outlet,
    )


@numba.njit(cache=True, error_model="numpy")
def _status(px, py, qx, qy, solid, h, width, height, out_w, out_e, out_s, out_n):
    ny, nx = solid.shape
    if 0.0 <= qx < width and 0.0 <= qy < height:
        i = min(int(qx / h), nx - 1)
        j = min(int(qy / h), ny - 1)
        return _BLOCKED if solid[j, i] else _OK
    dx = qx - px
    dy = qy - py
    t_best = np.inf
    side = 0
    for s in range(4):
        if s == 0:
            t = -px / dx if qx < 0.0 else np.inf
        elif s == 1:
            t = (width - px) / dx if qx >= width else np.inf
        elif s == 2:
            t = -py / dy if qy < 0.0 else np.inf
        else:
            t = (height - py) / dy if qy >= height else np.inf
        if t < t_best:
            t_best = t
            side = s
    t_best = min(max(t_best, 0.0), 1.0)
    along = (py + t_best * dy) if side < 2 else (px + t_best * dx)
    k = int(along / h)
    mask = out_w if side == 0 else out_e if side == 1 else out_s if side == 2 else out_n
    k = min(max(k, 0), mask.size - 1)
    return _GONE if mask[k] else _BLOCKED


@numba.njit(cache=True, error_model="numpy")
def _move_kernel(p, q, solid, h, width, height, out_w, out_e, out_s, out_n):
    n = p.shape[0]
    new = q.copy()
    keep = np.ones(n, dtype=np.bool_)
    for k in range(n):
        px, py, qx, qy = p[k, 0], p[k, 1], q[k, 0], q[k, 1]
        st = _status(px, py, qx, qy, solid, h, width, height, out_w, out_e, out_s, out_n)
        if st == _BLOCKED:  # drop the y move, then the x move, then stay
            st = _status(px, py, qx, py, solid, h, width, height, out_w, out_e, out_s, out_n)
            if st == _OK:
                new[k, 1] = py
            elif st == _BLOCKED:
                st = _status(px, py, px, qy, solid, h, width, height, out_w, out_e, out_s, out_n)
                if st == _OK:
                    new[k, 0] = px
                elif st == _BLOCKED:
                    new[k, 0] = px
                    new[k, 1] = py
        if st == _GONE:
            keep[k] = False
    return new, keep


def _is_free(dom: _Domain, pts: np.ndarray) -> np.ndarray:
    x, y = pts[:, 0], pts[:, 1]
    inside = (x >= 0.0) & (x < dom.width_m) & (y >= 0.0) & (y < dom.height_m)
    ny, nx = dom.solid.shape
    i = np.clip((x / dom.h).astype(np.int64), 0, nx - 1)
    j = np.clip((y / dom.h).astype(np.int64), 0, ny - 1)
    return inside & ~dom.solid[j, i]


def _release(
    state: FilamentState, dom: _Domain, src: np.ndarray, params: FilamentParams, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, int, int, np.ndarray]:
    """The release stage: drop the oldest filaments over the cap and append this step's new ones.

    Returns (positions, σ², mass, ids, accumulator, n_new, n_cap, remaining), ``remaining`` being
    the part of the step left after each kept new filament's release instant (one per new filament
    kept). Draws the jitter of the new filaments (2·n_new uniforms).
    """
    dt = params.dt_s
    pos, s2, mass, ids = state.positions_m, state.sigma2_m2, state.mass_ppm_m2, state.ids
    acc = state.release_accumulator
    if not _is_free(dom, src[None, :])[0]:
        raise ValueError(f"source {tuple(src)} is not in a fluid cell of the map")
    rate_dt = params.release_rate_hz * dt
    total = acc + rate_dt
    n_new = int(math.floor(total + 1e-12))
    # emission k (1..n_new) happens when the accumulator crosses k: at (k - acc)/rate into the step
    remaining = dt - (np.arange(1, n_new + 1) - acc) / params.release_rate_hz
    remaining = np.clip(remaining, 0.0, dt)
    acc = total - n_new
    n_new_kept = min(n_new, params.max_filaments)
    remaining = remaining[n_new - n_new_kept :]
    excess = pos.shape[0] + n_new_kept - params.max_filaments
    n_cap = (n_new - n_new_kept) + max(excess, 0)
    if excess > 0:
        pos, s2, mass, ids = pos[excess:], s2[excess:], mass[excess:], ids[excess:]
    if n_new_kept:
        jitter = rng.uniform(-params.source_jitter_m, params.source_jitter_m, size=(n_new_kept, 2))
        newp = src[None, :] + jitter
        bad = ~_is_free(dom, newp)
        newp[bad] = src
        first_id = state.n_released + (n_new - n_new_kept)
        pos = np.concatenate([pos, newp])
        s2 = np.concatenate([s2, np.full(n_new_kept, params.initial_width_m**2)])
        mass = np.concatenate([mass, np.full(n_new_kept, params.filament_mass_ppm_m2)])
        ids = np.concatenate([ids, np.arange(first_id, first_id + n_new_kept, dtype=np.int64)])
    return pos, s2, mass, ids, acc, n_new, n_cap, remaining


def _rotated_wind(dom: _Domain, points: np.ndarray, theta: float) -> np.ndarray:
    """The bilinear cell-centre wind at ``points`` rotated by the meander angle ``theta``."""
    v = bilinear(dom.vel, dom.h, points)
    if theta != 0.0:
        c, s = math.cos(theta), math.sin(theta)
        v = np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]], axis=1)
    return v


def _transport(
    dom: _Domain,
    filaments: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    remaining: np.ndarray,
    theta: float,
    params: FilamentParams,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Advection, random walk, width growth and the wall/outlet rule for one step.

    ``filaments`` is (positions, σ², mass, ids), the newest ``remaining.size`` of them advanced only
    for their ``remaining`` time. Returns the survivors and the count removed at an outlet. Draws
    the walk (N × 2 normals) when there are filaments.
    """
    pos, s2, mass, ids = filaments
    n = pos.shape[0]
    if not n:
        return pos, s2, mass, ids, 0
    tau = np.full(n, params.dt_s)
    if remaining.size:
        tau[n - remaining.size :] = remaining
    vel = _rotated_wind(dom, pos, theta)
    if params.advection == "midpoint":
        vel = _rotated_wind(dom, pos + (0.5 * tau)[:, None] * vel, theta)
    noise = rng.standard_normal((n, 2))
    disp = tau[:, None] * vel + np.sqrt(2.0 * params.diffusivity_m2ps * tau)[:, None] * noise
    pos, keep = _move(dom, pos, pos + disp)
    s2 = s2 + params.width_growth_m2ps * tau
    removed = 0
    if not keep.all():
        removed = int(n - keep.sum())
        pos, s2, mass, ids = pos[keep], s2[keep], mass[keep], ids[keep]
    return pos, s2, mass, ids, removed


def _meander_update(theta: float, params: FilamentParams, rng: np.random.Generator) -> float:
    """One exact OU step of the wind-angle meander (1 normal draw); ``theta`` unchanged when off."""
    if not params.meander_on:
        return theta
    a = math.exp(-params.dt_s / params.meander_time_s)
    return theta * a + params.meander_std_rad * math.sqrt(1.0 - a * a) * float(rng.standard_normal())


def step(
    state: FilamentState,
    wind: WindField,
    grid: Grid,
    source_xy,
    params: FilamentParams,
    rng: np.random.Generator,
    *,
    release: bool = True,
) -> FilamentState:
    """Advance the gas by ``params.dt_s``; ``release=False`` skips the source (puff experiments).

    RNG draws, in order: jitter of the new filaments (2·n_new uniforms), the walk (N × 2
    normals), the meander (1 normal, when on).
    """
    dom = _domain(wind, grid)
    src = np.asarray(source_xy, dtype=float).reshape(2)
    if release:
        pos, s2, mass, ids, acc, n_new, n_cap, remaining = _release(state, dom, src, params, rng)
    else:
        pos, s2, mass, ids = state.positions_m, state.sigma2_m2, state.mass_ppm_m2, state.ids
        acc, n_new, n_cap, remaining = state.release_accumulator, 0, 0, np.zeros(0)
    theta = state.meander_rad if params.meander_on else 0.0
    pos, s2, mass, ids, removed = _transport(dom, (pos, s2, mass, ids), remaining, theta, params, rng)
    theta = _meander_update(theta, params, rng)
    return FilamentState(
        positions_m=pos,
        sigma2_m2=s2,
        mass_ppm_m2=mass,
        ids=ids,
        meander_rad=theta,
        release_accumulator=acc,
        time_s=state.time_s + params.dt_s,
        n_released=state.n_released + n_new,
        n_removed_outlet=state.n_removed_outlet + removed,
        n_removed_cap=state.n_removed_cap + n_cap,
    )


def concentration(state: FilamentState, points_m: np.ndarray, params: FilamentParams) -> np.ndarray:
    """Concentration (ppm) at points (P, 2) m -> (P,), the sum of the filaments' Gaussian kernels."""
    pts = np.asarray(points_m, dtype=float).reshape(-1, 2)
    out = np.zeros(pts.shape[0])
    n = state.n_live
    if n == 0 or pts.shape[0] == 0:
        return out
    fx, fy = state.positions_m[:, 0], state.positions_m[:, 1]
    inv = -0.5 / state.sigma2_m2
    w = state.mass_ppm_m2 / (2.0 * math.pi * state.sigma2_m2)
    cut = params.kernel_cutoff_sigmas
    lim = -0.5 * cut**2
    finite = math.isfinite(cut)
    n_pts = pts.shape[0]
    chunk = max(1, 65536 // n)  # keep the (chunk, N) block in cache
    cull = finite and n_pts >= 48  # many queries: only filaments within reach in x
    order = np.arange(n_pts)
    if cull:
        order = np.argsort(pts[:, 0], kind="stable")
        forder = np.argsort(fx, kind="stable")
        fx, fy, inv, w = fx[forder], fy[forder], inv[forder], w[forder]
        reach = cut * math.sqrt(float(state.sigma2_m2.max()))
        chunk = 8
    for a in range(0, n_pts, chunk):
        rows = order[a : a + chunk]
        p = pts[rows]
        if cull:
            lo, hi = np.searchsorted(fx, [p[:, 0].min() - reach, p[:, 0].max() + reach], side="left")
            sl = slice(lo, max(lo, hi))
        else:
            sl = slice(None)
        e = (p[:, 0:1] - fx[sl]) ** 2
        e += (p[:, 1:2] - fy[sl]) ** 2
        e *= inv[sl]
        if finite:
            np.putmask(e, e < lim, -np.inf)  # exp(-inf) = 0 exactly, and fast
        np.exp(e, out=e)
        out[rows] = e @ w[sl]
    return out


def simulate(
    state: FilamentState,
    wind: WindField,
    grid: Grid,
    source_xy,
    params: FilamentParams,
    rng: np.random.Generator,
    n_steps: int,
    probes_m: np.ndarray | None = None,
    every: int = 1,
) -> tuple[FilamentState, np.ndarray]:
    """Run ``n_steps`` steps; sample the concentration at ``probes_m`` (P, 2) after every
    ``every``-th step. Returns (final state, series (n_steps // every, P) ppm)."""
    probes = np.zeros((0, 2)) if probes_m is None else np.asarray(probes_m, dtype=float).reshape(-1, 2)
    series = np.zeros((n_steps // every, probes.shape[0]))
    for k in range(n_steps):
        state = step(state, wind, grid, source_xy, params, rng)
        if probes.shape[0] and (k + 1) % every == 0 and (k + 1) // every <= series.shape[0]:
            series[(k + 1) // every - 1] = concentration(state, probes, params)
    return state, series


def warm_up(
    wind: WindField,
    grid: Grid,
    source_xy,
    params: FilamentParams,
    rng: np.random.Generator,
    duration_s: float | None = None,
    state: FilamentState | None = None,
) -> FilamentState:
    """Advance the plume for ``duration_s`` (default ``params.warm_up_s``) from ``state`` (default:
    empty, with the meander angle drawn from its stationary law) so it is established."""
    if state is None:
        theta0 = params.meander_std_rad * float(rng.standard_normal()) if params.meander_on else 0.0
        state = replace(empty_state(), meander_rad=theta0)
    n = int(round((params.warm_up_s if duration_s is None else duration_s) / params.dt_s))
    for _ in range(n):
        state = step(state, wind, grid, source_xy, params, rng)
    return state
