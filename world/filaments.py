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
  ``meander_time_s``) with its exact discretisation, so its statistics do not depend on ``dt``;
- **unsteady inflow** (off by default; :class:`InflowVariation`): the caller may scale the wind by
  ``s`` and add a deterministic swing ``φ`` to the meander angle for a step, ``s·R(θ_t + φ)·u(x)``
  (``step``'s ``wind_scale`` and ``wind_swing_rad``); at ``s = 1, φ = 0`` the step is the steady
  model's, bit for bit.

Concentration at a point: ``C(q) = Σ_f M_f/(2πσ_f²) · exp(−|q − x_f|²/(2σ_f²))`` (ppm), cut off
beyond ``kernel_cutoff_sigmas·σ_f``.

Pure: the only randomness is the ``np.random.Generator`` passed in; the same seed gives the same
run bit for bit. The per-filament arithmetic runs in numba kernels (no fastmath) that keep the
operation order of the numpy expressions they replaced, so a run is bit-identical to that numpy
model (tests/world/test_filaments_fast.py keeps a copy of it as the reference). The derived wind
arrays of a (wind, grid) pair are memoised by identity (both are immutable by contract).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from functools import lru_cache
from numbers import Real

import numba
import numpy as np

from world.flow import WindField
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


@dataclass(frozen=True)
class InflowVariation:
    """A deterministic, truth-side time variation of the inflow, for model-mismatch experiments
    (the robots' plume model assumes a steady wind). Off by default (``active`` is False), and then
    the world is bit for bit the steady one: the world takes its old code path.

    At world time ``t`` (s; ``World.t_s``, 0 when the robots start, negative in the warm-up):

    - the wind speed is scaled by ``s(t) = 1 + speed_amplitude·sin(2π·t/speed_period_s + speed_phase_rad)``;
    - the wind direction swings by ``φ(t) = swing_deg·sin(2π·t/swing_period_s)`` (in degrees),
      added to the meander angle: the filaments see ``s(t)·R(θ_meander + φ(t))·u(x)``, the
      anemometer (``World.sense``'s ``wind_mps``) ``s(t)·R(φ(t))·u(x)`` at each sample's time
      (it never saw the meander).

    The approximation: ``u`` stays the steady LBM field of the map's nominal inlets. Scaling it is
    the quasi-steady response of the mean flow to a slowly varying inflow speed (at this Reynolds
    number the LBM flow is nearly linear in the inlet speed: solved at 0.6× and 1.4× and divided
    by the factor it is within 7–16 % of the nominal field, relative L2, docs/world.md; and periods
    of minutes are long against the room's transit time of ~15 s); the transients of the flow
    (spin-up of recirculation zones) and the change of its shape with speed are not modelled. The
    source strength stays Q, so the mixed concentration downstream goes as 1/s(t). The swing
    rotates the whole field, walls and obstacles included, as the meander does: it is a slow,
    large-scale meander, not a wind entering through another opening. It makes no random draws:
    a run with it on is as reproducible under a seed as one with it off.
    """

    speed_amplitude: float = 0.0  # A, relative: s(t) in [1 - A, 1 + A]
    speed_period_s: float = 240.0
    swing_deg: float = 0.0  # amplitude of φ(t), degrees
    swing_period_s: float = 600.0
    speed_phase_rad: float = 0.0  # phase of s(t) at t = 0

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value):
                raise ValueError(f"InflowVariation.{f.name} must be a finite number, got {value!r}")
        if not 0.0 <= self.speed_amplitude < 1.0:
            raise ValueError(f"InflowVariation.speed_amplitude must be in [0, 1), got {self.speed_amplitude}")
        for name in ("speed_period_s", "swing_period_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"InflowVariation.{name} must be > 0, got {getattr(self, name)}")
        if not abs(self.swing_deg) <= 90.0:
            raise ValueError(f"InflowVariation.swing_deg must be in [-90, 90], got {self.swing_deg}")

    @property
    def active(self) -> bool:
        """Whether the inflow varies at all (else the world runs its steady code path)."""
        return self.speed_amplitude != 0.0 or self.swing_deg != 0.0

    def speed_scale(self, t_s):
        """s(t) at world time(s) ``t_s`` (float or array, the same shape back)."""
        arg = 2.0 * math.pi * np.asarray(t_s, dtype=float) / self.speed_period_s + self.speed_phase_rad
        return 1.0 + self.speed_amplitude * np.sin(arg)

    def swing_rad(self, t_s):
        """φ(t) in radians at world time(s) ``t_s`` (float or array, the same shape back)."""
        return math.radians(self.swing_deg) * np.sin(2.0 * math.pi * np.asarray(t_s, dtype=float) / self.swing_period_s)

    def modulate(self, t_s: np.ndarray, wind_mps: np.ndarray) -> np.ndarray:
        """``s(t_k)·R(φ(t_k))·u_k`` for times (K,) and steady winds (K, 2) -> (K, 2) m/s, in the
        form the filament kernel uses (``c = s·cos φ``, ``s·sin φ``, then the rotation); the
        anemometer's wind: no meander in it."""
        t = np.asarray(t_s, dtype=float).reshape(-1)
        u = np.asarray(wind_mps, dtype=float).reshape(-1, 2)
        scale, phi = self.speed_scale(t), self.swing_rad(t)
        c, s = scale * np.cos(phi), scale * np.sin(phi)
        return np.stack([c * u[:, 0] - s * u[:, 1], s * u[:, 0] + c * u[:, 1]], axis=-1)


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
    outlet: np.ndarray  # west (ny,), east (ny,), south (nx,), north (nx,) bool, end to end: face is an outlet
    outlet_start: np.ndarray  # (5,) int64: side s (west, east, south, north) is outlet[start[s]:start[s + 1]]


@lru_cache(maxsize=8)
def _domain(wind: WindField, grid: Grid) -> _Domain:
    if wind.shape != grid.shape or abs(wind.cell_size_m - grid.cell_size_m) > 1e-12:
        raise ValueError(
            f"wind grid {wind.shape} @ {wind.cell_size_m} m does not match map grid {grid.shape} @ {grid.cell_size_m} m"
        )
    ny, nx = grid.shape
    h = grid.cell_size_m
    solid = np.ascontiguousarray(np.asarray(grid.solid, dtype=bool) | np.asarray(wind.solid, dtype=bool))
    vel = np.ascontiguousarray(wind.cell_velocity_mps(), dtype=np.float64)
    vel[solid] = 0.0
    sides = [
        np.asarray(k).reshape(-1) == OUTLET for k in (grid.west_kind, grid.east_kind, grid.south_kind, grid.north_kind)
    ]
    start = np.cumsum([0] + [side.size for side in sides]).astype(np.int64)
    return _Domain(
        h=h, width_m=nx * h, height_m=ny * h, vel=vel, solid=solid, outlet=np.concatenate(sides), outlet_start=start
    )


# The per-filament work runs in the loops of the kernels below (_release_kernel, _transport_kernel,
# _exponents); the helpers they call there for every filament take scalars only, as an array passed
# to a compiled function is reference-counted at every call, which costs more than the arithmetic.


@numba.njit(cache=True, error_model="numpy", inline="always")
def _exit_face(px, py, qx, qy, h, width, height):
    """For a move p -> q that ends outside the domain: the side it leaves through (0 west, 1 east,
    2 south, 3 north; the first crossed) and the index of the boundary face it crosses (unclamped)."""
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
    return side, int(along / h)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _is_free_at(x, y, solid, h, width, height):
    """Whether the point (x, y) is inside the domain and in a fluid cell."""
    ny, nx = solid.shape
    if not (x >= 0.0 and x < width and y >= 0.0 and y < height):
        return False
    return not solid[min(int(y / h), ny - 1), min(int(x / h), nx - 1)]


def _release(
    state: FilamentState, dom: _Domain, src: np.ndarray, params: FilamentParams, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, int, int, np.ndarray]:
    """The release stage: drop the oldest filaments over the cap and append this step's new ones.

    Returns (positions, σ², mass, ids, accumulator, n_new, n_cap, remaining), ``remaining`` being
    the part of the step left after each kept new filament's release instant (one per new filament
    kept). Draws the jitter of the new filaments (2·n_new uniforms).
    """
    acc = state.release_accumulator
    if not _is_free_at(src[0], src[1], dom.solid, dom.h, dom.width_m, dom.height_m):
        raise ValueError(f"source {tuple(src)} is not in a fluid cell of the map")
    total = acc + params.release_rate_hz * params.dt_s
    n_new = int(math.floor(total + 1e-12))
    n_new_kept = min(n_new, params.max_filaments)
    excess = state.n_live + n_new_kept - params.max_filaments
    n_cap = (n_new - n_new_kept) + max(excess, 0)
    jitter = _NO_POINTS
    if n_new_kept:
        jitter = rng.uniform(-params.source_jitter_m, params.source_jitter_m, size=(n_new_kept, 2))
    pos, s2, mass, ids, remaining = _release_kernel(
        (state.positions_m, state.sigma2_m2, state.mass_ppm_m2, state.ids),
        max(excess, 0),
        jitter,
        src,
        (float(params.dt_s), float(params.release_rate_hz), float(acc), n_new),
        (float(params.initial_width_m**2), float(params.filament_mass_ppm_m2), state.n_released + (n_new - n_new_kept)),
        (dom.solid, dom.h, dom.width_m, dom.height_m),
    )
    return pos, s2, mass, ids, total - n_new, n_new, n_cap, remaining


_NO_POINTS = np.zeros((0, 2))


@numba.njit(cache=True, error_model="numpy")
def _release_kernel(filaments, excess, jitter, src, timing, new, domain):
    """The arrays of ``_release``: the filaments without their ``excess`` oldest, then the new
    ones at ``src + jitter`` (at ``src`` where that is not free), and their remaining times."""
    pos, s2, mass, ids = filaments
    dt, rate, acc, n_new = timing
    s2_new, mass_new, first_id = new
    solid, h, width, height = domain
    n_old = pos.shape[0] - excess
    n_kept = jitter.shape[0]
    n = n_old + n_kept
    out_pos = np.empty((n, 2))
    out_s2 = np.empty(n)
    out_mass = np.empty(n)
    out_ids = np.empty(n, dtype=np.int64)
    out_pos[:n_old] = pos[excess:]
    out_s2[:n_old] = s2[excess:]
    out_mass[:n_old] = mass[excess:]
    out_ids[:n_old] = ids[excess:]
    remaining = np.empty(n_kept)
    for k in range(n_kept):
        x = src[0] + jitter[k, 0]
        y = src[1] + jitter[k, 1]
        if not _is_free_at(x, y, solid, h, width, height):
            x, y = src[0], src[1]
        out_pos[n_old + k, 0] = x
        out_pos[n_old + k, 1] = y
        out_s2[n_old + k] = s2_new
        out_mass[n_old + k] = mass_new
        out_ids[n_old + k] = first_id + k
        # emission e (1..n_new) happens when the accumulator crosses e: at (e - acc)/rate into the step
        r = dt - (float(n_new - n_kept + k + 1) - acc) / rate
        r = r if r > 0.0 else 0.0
        remaining[k] = r if r < dt else dt
    return out_pos, out_s2, out_mass, out_ids, remaining


@numba.njit(cache=True, error_model="numpy", inline="always")
def _bilinear_cell(x, y, h, nx, ny):
    """World.flow's bilinear interpolation at (x, y): the lower-left cell centre (i, j) and the
    weights (tx, ty), the same operations in the same order."""
    fx = min(max(x / h - 0.5, 0.0), nx - 1.000001)
    fy = min(max(y / h - 0.5, 0.0), ny - 1.000001)
    i = int(fx)
    j = int(fy)
    return i, j, fx - i, fy - j


@numba.njit(cache=True, error_model="numpy", inline="always")
def _lerp2(tx, ty, f00, f01, f10, f11):
    """World.flow's bilinear combination of the four corner values (f_ji), in its order."""
    return (1 - ty) * ((1 - tx) * f00 + tx * f01) + ty * ((1 - tx) * f10 + tx * f11)


def _transport(
    dom: _Domain,
    filaments: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    remaining: np.ndarray,
    theta: float,
    params: FilamentParams,
    rng: np.random.Generator,
    scale: float = 1.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Advection, random walk, width growth and the wall/outlet rule for one step.

    ``filaments`` is (positions, σ², mass, ids), the newest ``remaining.size`` of them advanced only
    for their ``remaining`` time; the wind is ``scale·R(theta)·u``. Returns the survivors and the
    count removed at an outlet. Draws the walk (N × 2 normals) when there are filaments.
    """
    pos, s2, mass, ids = filaments
    n = pos.shape[0]
    if not n:
        return pos, s2, mass, ids, 0
    noise = rng.standard_normal((n, 2))
    c, s = (math.cos(theta), math.sin(theta)) if theta != 0.0 else (1.0, 0.0)
    if scale != 1.0:  # the kernel's rotation [[c, -s], [s, c]] then is a scaled rotation
        c, s = scale * c, scale * s
    pos, s2, mass, ids = _transport_kernel(
        (pos, s2, mass, ids),
        np.asarray(remaining, dtype=np.float64),
        noise,
        (float(params.dt_s), 2.0 * params.diffusivity_m2ps, float(params.width_growth_m2ps)),
        (theta != 0.0 or scale != 1.0, c, s, params.advection == "midpoint"),
        (dom.vel, dom.solid, dom.h, dom.width_m, dom.height_m, dom.outlet, dom.outlet_start),
    )
    return pos, s2, mass, ids, n - pos.shape[0]


@numba.njit(cache=True, error_model="numpy")
def _transport_kernel(filaments, remaining, noise, coefs, flow, domain):
    """One step of every filament in the operation order of the numpy model it replaced: the
    (midpoint) wind ``R(θ)·u``, the proposed move ``p + (tau·u + sqrt(2·D·tau)·noise)``, the wall
    rule, then ``σ² + γ·tau``. Filaments that leave through an outlet are dropped, order kept.

    Wall rule: the move is tried in full, then without its y part, then without its x part, else
    the filament stays; a try ending in a solid cell or leaving through a wall or inlet face is
    blocked, one leaving through an outlet face removes the filament.
    """
    pos, s2, mass, ids = filaments
    dt, two_d, gamma = coefs
    rotate, c, s, midpoint = flow
    vel, solid, h, width, height, outlet, outlet_start = domain
    ny, nx = solid.shape
    n = pos.shape[0]
    first_new = n - remaining.size
    out_pos = np.empty((n, 2))
    out_s2 = np.empty(n)
    out_mass = np.empty(n)
    out_ids = np.empty(n, dtype=np.int64)
    m = 0
    for k in range(n):
        tau = dt if k < first_new else remaining[k - first_new]
        px, py = pos[k, 0], pos[k, 1]
        x, y, vx, vy = px, py, 0.0, 0.0
        for stage in range(2 if midpoint else 1):
            if stage == 1:
                half = 0.5 * tau
                x, y = px + half * vx, py + half * vy
            i, j, tx, ty = _bilinear_cell(x, y, h, nx, ny)
            vx = _lerp2(tx, ty, vel[j, i, 0], vel[j, i + 1, 0], vel[j + 1, i, 0], vel[j + 1, i + 1, 0])
            vy = _lerp2(tx, ty, vel[j, i, 1], vel[j, i + 1, 1], vel[j + 1, i, 1], vel[j + 1, i + 1, 1])
            if rotate:
                vx, vy = c * vx - s * vy, s * vx + c * vy
        walk = math.sqrt(two_d * tau)
        qx = px + (tau * vx + walk * noise[k, 0])
        qy = py + (tau * vy + walk * noise[k, 1])
        x, y, gone = px, py, False  # stays put when every try is blocked
        for attempt in range(3):
            ax, ay = (qx, qy) if attempt == 0 else (qx, py) if attempt == 1 else (px, qy)
            if 0.0 <= ax < width and 0.0 <= ay < height:
                if not solid[min(int(ay / h), ny - 1), min(int(ax / h), nx - 1)]:
                    x, y = ax, ay
                    break
            else:
                side, f = _exit_face(px, py, ax, ay, h, width, height)
                lo, hi = outlet_start[side], outlet_start[side + 1]
                if outlet[lo + min(max(f, 0), hi - lo - 1)]:
                    gone = True
                    break
        if not gone:
            out_pos[m, 0] = x
            out_pos[m, 1] = y
            out_s2[m] = s2[k] + gamma * tau
            out_mass[m] = mass[k]
            out_ids[m] = ids[k]
            m += 1
    if m == n:
        return out_pos, out_s2, out_mass, out_ids
    return out_pos[:m].copy(), out_s2[:m].copy(), out_mass[:m].copy(), out_ids[:m].copy()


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
    wind_scale: float = 1.0,
    wind_swing_rad: float = 0.0,
) -> FilamentState:
    """Advance the gas by ``params.dt_s``; ``release=False`` skips the source (puff experiments).

    ``wind_scale`` (s > 0) and ``wind_swing_rad`` (φ) vary the inflow for this step (an
    :class:`InflowVariation` at the step's time): the filaments move with ``s·R(θ + φ)·u``, θ the
    meander angle, whose own OU update is unchanged (φ is not part of the state). The defaults
    (1, 0) are the steady model, bit for bit.

    RNG draws, in order: jitter of the new filaments (2·n_new uniforms), the walk (N × 2
    normals), the meander (1 normal, when on). The inflow variation draws nothing.
    """
    if not (wind_scale > 0.0 and math.isfinite(wind_scale) and math.isfinite(wind_swing_rad)):
        raise ValueError(
            f"wind_scale must be finite and > 0 and wind_swing_rad finite, got {wind_scale}, {wind_swing_rad}"
        )
    dom = _domain(wind, grid)
    src = np.asarray(source_xy, dtype=float).reshape(2)
    if release:
        pos, s2, mass, ids, acc, n_new, n_cap, remaining = _release(state, dom, src, params, rng)
    else:
        pos, s2, mass, ids = state.positions_m, state.sigma2_m2, state.mass_ppm_m2, state.ids
        acc, n_new, n_cap, remaining = state.release_accumulator, 0, 0, np.zeros(0)
    theta = state.meander_rad if params.meander_on else 0.0
    flow_theta = theta + wind_swing_rad if wind_swing_rad != 0.0 else theta
    pos, s2, mass, ids, removed = _transport(dom, (pos, s2, mass, ids), remaining, flow_theta, params, rng, wind_scale)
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
        e = np.empty((rows.size, fx[sl].size))
        # exp only where the kernel is not cut off (exp(-inf) = 0 exactly elsewhere): np.exp is
        # elementwise, so on a contiguous array of those exponents, in place as on the whole block,
        # it gives the same bits; the block product e @ w (its summation order) is unchanged
        if finite:
            live, where = np.empty(e.size), np.empty(e.size, dtype=np.int64)
            live = live[: _cut_exponents(e, live, where, p, fx[sl], fy[sl], inv[sl], lim)]
            np.exp(live, out=live)
            np.put(e, where[: live.size], live)
        else:
            _exponents(e, p, fx[sl], fy[sl], inv[sl])
            np.exp(e, out=e)
        out[rows] = e @ w[sl]
    return out


@numba.njit(cache=True, error_model="numpy")
def _exponents(e, p, fx, fy, inv):
    """The kernels' exponents e[a, k] = ((p_a,x − fx_k)² + (p_a,y − fy_k)²)·inv_k, in the
    operation order of the numpy model."""
    for a in range(p.shape[0]):
        x, y = p[a, 0], p[a, 1]
        for k in range(fx.size):
            dx = x - fx[k]
            dy = y - fy[k]
            e[a, k] = (dx * dx + dy * dy) * inv[k]


@numba.njit(cache=True, error_model="numpy")
def _cut_exponents(e, live, where, p, fx, fy, inv, lim):
    """The exponents of ``_exponents`` with a cut-off: e = 0 where the exponent is below ``lim``
    (the kernel is cut off: exp(-inf) = 0 exactly); the other exponents are put in ``live`` and
    their flat indices into e in ``where``, for np.exp. Returns how many."""
    n_live = 0
    for a in range(p.shape[0]):
        x, y = p[a, 0], p[a, 1]
        for k in range(fx.size):
            dx = x - fx[k]
            dy = y - fy[k]
            v = (dx * dx + dy * dy) * inv[k]
            if v < lim:
                e[a, k] = 0.0
            else:
                live[n_live] = v
                where[n_live] = a * fx.size + k
                n_live += 1
    return n_live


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
    inflow: InflowVariation | None = None,
) -> FilamentState:
    """Advance the plume for ``duration_s`` (default ``params.warm_up_s``) from ``state`` (default:
    empty, with the meander angle drawn from its stationary law) so it is established.

    With an active ``inflow`` the warm-up is on the world's clock, ending at t = 0: its n steps
    of ``dt`` cover [−n·dt, 0], step k seeing the inflow at its mid-time (k + ½ − n)·dt."""
    if state is None:
        theta0 = params.meander_std_rad * float(rng.standard_normal()) if params.meander_on else 0.0
        state = replace(empty_state(), meander_rad=theta0)
    n = int(round((params.warm_up_s if duration_s is None else duration_s) / params.dt_s))
    if inflow is None or not inflow.active:
        for _ in range(n):
            state = step(state, wind, grid, source_xy, params, rng)
        return state
    for k in range(n):
        t_mid = (k + 0.5 - n) * params.dt_s
        scale, swing = float(inflow.speed_scale(t_mid)), float(inflow.swing_rad(t_mid))
        state = step(state, wind, grid, source_xy, params, rng, wind_scale=scale, wind_swing_rad=swing)
    return state
