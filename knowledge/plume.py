"""The exact plume model: the steady advection-diffusion solution for every candidate source.

This is what the robots' estimator believes (docs/architecture.md, architecture): ``ĉ(x | S=i)``, the steady mean
concentration at ``x`` when the source is candidate ``i``, on the same wind as the gas ground
truth and with an eddy diffusivity matched to the filament model (:func:`eddy_diffusivity_m2ps`).

Equation, per unit depth (2-D), c in ppm, release Q in ppm·m²/s::

    ∇·(u c) − ∇·(K ∇c) = Q δ(x − x_s)

Discretisation (cell-centred finite volumes on the plume grid, docs/plume-model.md):

* the wind is the MAC :class:`world.flow.WindField` coarsened to the plume cell size, so the
  advective face fluxes are exactly the (divergence-free) face fluxes of the physics wind;
* the flux through a face between cells P and N (P upstream side of the face's +x or +y
  direction) is the exponential / Scharfetter–Gummel flux, exact for 1-D steady
  advection–diffusion::

      Φ = K_f · [B(−Pe) c_P − B(Pe) c_N],   Pe = u_f h / K_f,   B(z) = z / (e^z − 1)

  (Φ per unit depth, the face length h times the flux density). It reduces to central
  differencing at Pe → 0 and to pure upwind at |Pe| → ∞; both coefficients are ≥ 0, so the
  matrix is an M-matrix and A⁻¹ ≥ 0. ``scheme="upwind"`` (first-order upwind plus central
  diffusion) is kept for comparison only;
* K on a face is the harmonic mean of the two cells' K (``face_mean="arithmetic"`` optional);
* boundary faces carry no diffusive flux; where the face flux leaves the domain the cell loses
  ``u_out h c_P`` (upwind outflow), where it enters the inflowing air carries c = 0;
* faces to solid cells carry nothing (the wind is zero there, and there is no diffusion into
  solids); solid cells are not unknowns. Fluid regions with no outflow face anywhere (sealed
  pockets) would make the system singular and are dropped (their concentration is 0);
* a point source is spread over the four fluid cell centres around it with bilinear weights,
  renormalised over the fluid ones; the cell equation integrated over the cell balances Q.

Column sums of A equal the outflow coefficients, so Σ outflow = Q exactly for any face fluxes
(discrete conservation, independent of the wind's residual divergence).
"""

from __future__ import annotations

import hashlib
import logging
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from world.cache import content_key, default_cache_dir, load_arrays, save_arrays
from world.flow import WindField

if TYPE_CHECKING:
    import scipy.sparse as sp

log = logging.getLogger(__name__)

PLUME_VERSION = "plume-fv-sg-1"

# The project's filament defaults (world/filaments.py, docs/gas.md): random-walk D = 0.04 m²/s
# (the defaults started from 0.002; a plume of that width is narrower than one 0.1 m plume cell and
# drowns in the scheme's cross-wind false diffusion; GADEN's default is 0.05), width growth
# γ = 1e-4 m²/s.
FILAMENT_RANDOM_WALK_M2PS = 0.04
FILAMENT_GROWTH_GAMMA_M2PS = 1e-4
FILAMENT_MEANDER_STD_RAD = 0.2
FILAMENT_MEANDER_TIME_S = 3.0


def eddy_diffusivity_m2ps(
    random_walk_m2ps: float = FILAMENT_RANDOM_WALK_M2PS,
    growth_gamma_m2ps: float = FILAMENT_GROWTH_GAMMA_M2PS,
    *,
    include_meander: bool = False,
    meander_std_rad: float = FILAMENT_MEANDER_STD_RAD,
    meander_time_s: float = FILAMENT_MEANDER_TIME_S,
    speed_mps: float | np.ndarray | None = None,
    mixing_length_m: float | None = None,
) -> float | np.ndarray:
    """The eddy diffusivity K (m²/s) whose steady ADE matches a filament model's mean plume.

    Plain match (default): a filament's centre does a random walk with step N(0, 2D·dt), so its
    position variance per axis grows as 2D·t; its Gaussian puff has variance σ0² + γ·t per axis.
    The time-mean concentration is the puff convolved with the spread of centres, variance
    σ0² + (2D + γ)·t = σ0² + 2K·t, hence **K = D + γ/2** (σ0 only blurs the source, it adds no
    diffusivity). The project's defaults give K = 0.04 + 5e-5 = 0.04005 m²/s.

    ``include_meander=True`` adds the long-time (Taylor) dispersion of an Ornstein–Uhlenbeck
    wind-angle meander of std θ_s and time scale T: rotating the wind by θ gives a cross-wind
    velocity ≈ |u|·θ of variance θ_s²|u|², whose integral time scale is T, so
    K_T = θ_s²·T·|u|² per cell (``speed_mps`` is the cell speed, scalar or (ny, nx) array; the
    result then has its shape). This is the t ≫ T limit: it over-spreads the plume within about
    |u|·T of the source, and it is isotropic here although the real meander is cross-wind only.
    Off by default.

    ``mixing_length_m`` = L caps the meander's decorrelation length |u|·T at L (a room-scale
    mixing length): K_T = θ_s²·|u|·min(|u|·T, L). In a 4 m/s jet the uncapped Taylor term is
    ~6 m²/s although a filament crosses the jet in well under T; the cap keeps K realistic there
    (benchmarks/bench_plume_match.py measures the match for both).
    """
    if random_walk_m2ps < 0 or growth_gamma_m2ps < 0:
        raise ValueError("random_walk_m2ps and growth_gamma_m2ps must be >= 0")
    k = random_walk_m2ps + 0.5 * growth_gamma_m2ps
    if not include_meander:
        return float(k)
    if speed_mps is None:
        raise ValueError("include_meander=True needs speed_mps (scalar or per-cell array)")
    speed = np.asarray(speed_mps, dtype=float)
    if mixing_length_m is None:
        k_t = meander_std_rad**2 * meander_time_s * speed**2
    else:
        if not mixing_length_m > 0:
            raise ValueError(f"mixing_length_m must be positive, got {mixing_length_m}")
        k_t = meander_std_rad**2 * speed * np.minimum(speed * meander_time_s, mixing_length_m)
    out = k + k_t
    return float(out) if out.ndim == 0 else out


@dataclass(frozen=True)
class PlumeParams:
    """Frozen parameters of the plume model (the cache key includes all of them).

    cell_size_m: plume-grid cell (docs/architecture.md, defaults: 0.1 m); the physics wind is coarsened to it.
    diffusivity_m2ps: scalar eddy diffusivity K (default: the plain filament match
        D + γ/2 of the filament defaults, docs/gas.md); a per-cell array is passed to
        :class:`PlumeModel` separately.
    relative_floor: per source, values below floor × (max of that source's field) become 0.
    scheme: "exponential" (Scharfetter–Gummel, default) or "upwind" (for comparison only).
    face_mean: how K is averaged onto a face from its two cells: "harmonic" or "arithmetic".
    batch_columns: right-hand sides per SuperLU solve call. 1 (default) solves one column at a
        time: SuperLU's multi-column solve goes through BLAS level 3, and with OpenBLAS's threads on
        a busy 2-core machine it measured 20–50× slower per column; with OPENBLAS_NUM_THREADS=1,
        blocks of 16–256 are about 1.5–2× faster per column than single solves.
    """

    cell_size_m: float = 0.1
    diffusivity_m2ps: float = FILAMENT_RANDOM_WALK_M2PS + 0.5 * FILAMENT_GROWTH_GAMMA_M2PS
    relative_floor: float = 1e-6
    scheme: str = "exponential"
    face_mean: str = "harmonic"
    batch_columns: int = 1

    def __post_init__(self) -> None:
        if not self.cell_size_m > 0:
            raise ValueError(f"cell_size_m must be positive, got {self.cell_size_m}")
        if not self.diffusivity_m2ps > 0:
            raise ValueError(f"diffusivity_m2ps must be positive, got {self.diffusivity_m2ps}")
        if not 0 <= self.relative_floor < 1:
            raise ValueError(f"relative_floor must be in [0, 1), got {self.relative_floor}")
        if self.scheme not in ("exponential", "upwind"):
            raise ValueError(f"scheme must be 'exponential' or 'upwind', got {self.scheme!r}")
        if self.face_mean not in ("harmonic", "arithmetic"):
            raise ValueError(f"face_mean must be 'harmonic' or 'arithmetic', got {self.face_mean!r}")
        if self.batch_columns < 1:
            raise ValueError(f"batch_columns must be >= 1, got {self.batch_columns}")


def bernoulli(z: np.ndarray) -> np.ndarray:
    """B(z) = z / (e^z − 1) with B(0) = 1, stable for any z ≥ 0 (and for z < 0)."""
    z = np.asarray(z, dtype=float)
    out = np.ones_like(z)
    small = np.abs(z) < 1e-6
    out[small] = 1.0 - 0.5 * z[small]
    big = ~small
    with np.errstate(over="ignore"):
        out[big] = z[big] / np.expm1(z[big])
    return out


def _reachable_fluid(fluid: np.ndarray, outflow_cells: np.ndarray) -> np.ndarray:
    """Fluid cells whose 4-connected fluid component has at least one outflow face."""
    from scipy import ndimage  # here, not at the top: a robot reads its table from the cache and never solves

    labels, n = ndimage.label(fluid)
    if n == 0:
        return fluid.copy()
    keep = np.zeros(n + 1, dtype=bool)
    keep[np.unique(labels[outflow_cells & fluid])] = True
    keep[0] = False
    return keep[labels]


class PlumeModel:
    """Sparse-LU steady ADE on the plume grid, factorised once.

    ``wind`` is the physics wind (coarsened here by ``params.cell_size_m / wind.cell_size_m``,
    an integer) or a wind already on the plume grid. ``diffusivity_m2ps`` overrides
    ``params.diffusivity_m2ps`` with a scalar or an (ny, nx) plume-grid array.
    ``candidates_xy`` (N_e, 2) are the candidate sources used by :meth:`adjoint`.

    Attributes: ``wind`` (plume grid), ``shape`` (ny, nx), ``n_cells`` (ny·nx), ``unknown``
    ((ny, nx) bool: cells solved for), ``n_unknowns``, ``matrix`` (CSC), ``timings_s``
    (assembly, factorization).
    """

    def __init__(
        self,
        wind: WindField,
        params: PlumeParams = PlumeParams(),
        *,
        diffusivity_m2ps: float | np.ndarray | None = None,
        candidates_xy: np.ndarray | None = None,
    ):
        self.params = params
        ratio = params.cell_size_m / wind.cell_size_m
        factor = round(ratio)
        if factor < 1 or abs(ratio - factor) > 1e-6:
            raise ValueError(
                f"plume cell {params.cell_size_m} m is not a whole multiple of the wind cell {wind.cell_size_m} m"
            )
        self.wind = wind.coarsen(factor)
        self.h = self.wind.cell_size_m
        self.shape = self.wind.shape
        ny, nx = self.shape
        self.n_cells = ny * nx
        k = params.diffusivity_m2ps if diffusivity_m2ps is None else diffusivity_m2ps
        k_cells = np.broadcast_to(np.asarray(k, dtype=float), self.shape).copy()
        if k_cells.shape != self.shape or not np.all(np.isfinite(k_cells)) or np.any(k_cells[~self.wind.solid] <= 0):
            raise ValueError("diffusivity must be a positive scalar or a positive (ny, nx) array on the plume grid")
        self.diffusivity_cells_m2ps = k_cells
        t0 = time.perf_counter()
        self.matrix = self._assemble()
        t1 = time.perf_counter()
        from scipy.sparse.linalg import splu  # solving only (the robots read the cached table)

        self._lu = splu(self.matrix)
        t2 = time.perf_counter()
        self.timings_s = {"assembly": t1 - t0, "factorization": t2 - t1}
        self._candidates: np.ndarray | None = None
        self._cand_weights: sp.csc_matrix | None = None
        self._cand_max: np.ndarray | None = None
        if candidates_xy is not None:
            self.set_candidates(candidates_xy)

    # ----------------------------------------------------------------- assembly
    def _assemble(self) -> sp.csc_matrix:
        w = self.wind
        h = self.h
        ny, nx = self.shape
        fluid = ~w.solid
        # outward velocities through the four boundaries, per boundary cell
        out_w = -w.u_face_mps[:, 0]
        out_e = w.u_face_mps[:, nx]
        out_s = -w.v_face_mps[0, :]
        out_n = w.v_face_mps[ny, :]
        outflow = np.zeros(self.shape)  # Σ u_out·h over each cell's outflow boundary faces
        outflow[:, 0] += np.maximum(out_w, 0.0) * h
        outflow[:, -1] += np.maximum(out_e, 0.0) * h
        outflow[0, :] += np.maximum(out_s, 0.0) * h
        outflow[-1, :] += np.maximum(out_n, 0.0) * h
        unknown = _reachable_fluid(fluid, outflow > 0)
        dropped = int(fluid.sum() - unknown.sum())
        if dropped:
            log.warning("plume grid: %d fluid cells lie in regions with no outflow; their concentration is 0", dropped)
        if not unknown.any():
            raise ValueError("the wind has no outflow face: the steady plume does not exist")
        self.unknown = unknown
        self.n_unknowns = int(unknown.sum())
        index = np.full(self.shape, -1, dtype=np.int64)
        index[unknown] = np.arange(self.n_unknowns)
        self.index = index
        self._flat_unknowns = np.flatnonzero(unknown.ravel())

        kc = self.diffusivity_cells_m2ps
        rows, cols, vals = [], [], []
        diag = outflow[unknown].copy()

        def faces(kp, kn, vel, ip, in_):
            """Interior faces between P (low side) and N (high side), velocity + from P to N."""
            ok = (ip >= 0) & (in_ >= 0)
            kp, kn, vel, ip, in_ = kp[ok], kn[ok], vel[ok], ip[ok], in_[ok]
            if self.params.face_mean == "harmonic":
                kf = 2.0 * kp * kn / (kp + kn)
            else:
                kf = 0.5 * (kp + kn)
            pe = vel * h / kf
            if self.params.scheme == "exponential":
                a = bernoulli(np.abs(pe))
            else:
                a = np.ones_like(pe)
            coef_p = kf * (a + np.maximum(pe, 0.0))  # Φ = coef_p c_P − coef_n c_N
            coef_n = kf * (a + np.maximum(-pe, 0.0))
            np.add.at(diag, ip, coef_p)  # row P: +Φ leaves P
            np.add.at(diag, in_, coef_n)  # row N: −Φ leaves N
            rows.extend([ip, in_])
            cols.extend([in_, ip])
            vals.extend([-coef_n, -coef_p])

        # vertical faces (between columns i-1 and i, i = 1..nx-1)
        faces(
            kc[:, :-1].ravel(),
            kc[:, 1:].ravel(),
            w.u_face_mps[:, 1:nx].ravel(),
            index[:, :-1].ravel(),
            index[:, 1:].ravel(),
        )
        # horizontal faces (between rows j-1 and j, j = 1..ny-1)
        faces(
            kc[:-1, :].ravel(),
            kc[1:, :].ravel(),
            w.v_face_mps[1:ny, :].ravel(),
            index[:-1, :].ravel(),
            index[1:, :].ravel(),
        )
        n = self.n_unknowns
        rows.append(np.arange(n))
        cols.append(np.arange(n))
        vals.append(diag)
        import scipy.sparse as sp

        a = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
        self._outflow_coef = outflow[unknown]
        return a.tocsc()

    # --------------------------------------------------------------- geometry
    def cell_index(self, points_xy: np.ndarray) -> np.ndarray:
        """Row-major flat index (j·nx + i) of the plume cell containing each point; (N, 2) -> (N,)."""
        pts = np.asarray(points_xy, dtype=float).reshape(-1, 2)
        ny, nx = self.shape
        i = np.clip(np.floor(pts[:, 0] / self.h).astype(np.int64), 0, nx - 1)
        j = np.clip(np.floor(pts[:, 1] / self.h).astype(np.int64), 0, ny - 1)
        return j * nx + i

    def source_weights(self, sources_xy: np.ndarray) -> sp.csc_matrix:
        """(n_unknowns, N) bilinear weights of point sources over the surrounding fluid centres.

        Weights are renormalised over the cells that are unknowns; a source none of whose four
        surrounding centres is a fluid cell (a point deep inside an obstacle) is an error.
        """
        pts = np.asarray(sources_xy, dtype=float).reshape(-1, 2)
        ny, nx = self.shape
        fx = np.clip(pts[:, 0] / self.h - 0.5, 0.0, nx - 1.0)
        fy = np.clip(pts[:, 1] / self.h - 0.5, 0.0, ny - 1.0)
        i0 = np.minimum(np.floor(fx).astype(np.int64), max(nx - 2, 0))
        j0 = np.minimum(np.floor(fy).astype(np.int64), max(ny - 2, 0))
        tx = fx - i0
        ty = fy - j0
        cand_i = np.stack([i0, i0 + 1, i0, i0 + 1], axis=1)
        cand_j = np.stack([j0, j0, j0 + 1, j0 + 1], axis=1)
        wts = np.stack([(1 - tx) * (1 - ty), tx * (1 - ty), (1 - tx) * ty, tx * ty], axis=1)
        cand_i = np.minimum(cand_i, nx - 1)
        cand_j = np.minimum(cand_j, ny - 1)
        idx = self.index[cand_j, cand_i]
        wts = np.where(idx >= 0, wts, 0.0)
        total = wts.sum(axis=1)
        # a point exactly on a fluid centre next to solids can have all bilinear weight on
        # solid neighbours only if it is inside them; fall back to the containing cell
        flat = self.cell_index(pts)
        contain = self.index.ravel()[flat]
        fallback = (total <= 0) & (contain >= 0)
        if np.any(fallback):
            idx[fallback] = contain[fallback][:, None]
            wts[fallback] = np.array([1.0, 0.0, 0.0, 0.0])
            total = wts.sum(axis=1)
        bad = total <= 0
        if np.any(bad):
            raise ValueError(
                f"source(s) {pts[bad][:5].tolist()} have no fluid cell around them "
                "(inside an obstacle or a sealed region)"
            )
        wts = wts / total[:, None]
        col = np.repeat(np.arange(len(pts)), 4)
        keep = wts.ravel() > 0
        import scipy.sparse as sp

        return sp.csc_matrix(
            (wts.ravel()[keep], (np.maximum(idx.ravel(), 0)[keep], col[keep])), shape=(self.n_unknowns, len(pts))
        )

    # ---------------------------------------------------------------- solves
    def _scatter(self, x_unknowns: np.ndarray, dtype=np.float64) -> np.ndarray:
        """(n_unknowns, k) -> (n_cells, k) with zeros at solid / dropped cells."""
        out = np.zeros((self.n_cells, x_unknowns.shape[1]), dtype=dtype)
        out[self._flat_unknowns] = x_unknowns
        return out

    def _apply_floor(self, values: np.ndarray, maxima: np.ndarray) -> np.ndarray:
        """Zero entries below relative_floor × maxima (broadcast along the last axis)."""
        f = self.params.relative_floor
        if f > 0:
            values[values < f * maxima] = 0.0
        return values

    def _solve(self, rhs: np.ndarray, trans: str = "N") -> np.ndarray:
        """A⁻¹ rhs (or A⁻ᵀ rhs) for rhs (n_unknowns, k), ``params.batch_columns`` columns per call."""
        k = rhs.shape[1]
        out = np.empty((self.n_unknowns, k))
        b = self.params.batch_columns
        if b == 1:
            for s in range(k):
                out[:, s] = self._lu.solve(np.ascontiguousarray(rhs[:, s]), trans=trans)
        else:
            for s in range(0, k, b):
                block = np.asfortranarray(rhs[:, s : s + b])
                out[:, s : s + b] = self._lu.solve(block, trans=trans).reshape(self.n_unknowns, -1)
        return out

    def solve_unknowns(self, sources_xy: np.ndarray, release_ppm_m2ps: float = 1.0) -> np.ndarray:
        """Raw solutions on the unknowns, (n_unknowns, N) float64, no floor."""
        wts = self.source_weights(sources_xy)
        n_src = wts.shape[1]
        out = np.empty((self.n_unknowns, n_src))
        chunk = 256
        for s in range(0, n_src, chunk):
            out[:, s : s + chunk] = self._solve(wts[:, s : s + chunk].toarray() * release_ppm_m2ps)
        return out

    def forward(self, source_xy: Sequence[float], release_ppm_m2ps: float = 1.0, *, floor: bool = True) -> np.ndarray:
        """The steady field (ny, nx) in ppm for a point source at ``source_xy`` (m)."""
        x = self.solve_unknowns(np.asarray(source_xy, dtype=float).reshape(1, 2), release_ppm_m2ps)
        field = self._scatter(x)[:, 0]
        if floor:
            self._apply_floor(field, field.max())
        return field.reshape(self.shape)

    def table(self, candidates_xy: np.ndarray, release_ppm_m2ps: float = 1.0) -> np.ndarray:
        """Prediction table (n_cells, N_e) float32 by batched forward solves.

        Rows are the plume cells in row-major order over the full grid (solid rows are 0),
        columns the candidates; each column is floored relative to its own maximum.
        """
        cands = np.asarray(candidates_xy, dtype=float).reshape(-1, 2)
        out = np.zeros((self.n_cells, len(cands)), dtype=np.float32)
        chunk = 256
        for s in range(0, len(cands), chunk):
            x = self.solve_unknowns(cands[s : s + chunk], release_ppm_m2ps)
            self._apply_floor(x, x.max(axis=0))
            out[self._flat_unknowns, s : s + chunk] = x
        return out

    def predict(self, table: np.ndarray, points_xy: np.ndarray) -> np.ndarray:
        """Rows of ``table`` for the plume cells containing ``points_xy``: (N, 2) -> (N, N_e)."""
        if table.shape[0] != self.n_cells:
            raise ValueError(f"table has {table.shape[0]} rows, the plume grid has {self.n_cells} cells")
        return table[self.cell_index(points_xy)]

    # --------------------------------------------------------------- adjoint
    def set_candidates(self, candidates_xy: np.ndarray) -> None:
        """Candidate sources for :meth:`adjoint`; (N_e, 2) in m."""
        cands = np.asarray(candidates_xy, dtype=float).reshape(-1, 2)
        self._candidates = cands.copy()
        self._cand_weights = self.source_weights(cands)
        self._cand_max = None

    @property
    def candidates_xy(self) -> np.ndarray | None:
        return None if self._candidates is None else self._candidates.copy()

    def candidate_maxima(self) -> np.ndarray:
        """Max over the grid of each candidate's unit-release field, (N_e,), computed once.

        Needed for the floor on adjoint rows. Under a divergence-free wind the discrete maximum
        principle puts each maximum on one of the candidate's (≤ 4) source cells, but those
        entries still need one solve per candidate, so this costs one batched forward pass.
        """
        if self._candidates is None:
            raise ValueError("no candidates: pass candidates_xy or call set_candidates()")
        if self._cand_max is None:
            mx = np.empty(len(self._candidates))
            chunk = 256
            for s in range(0, len(mx), chunk):
                mx[s : s + chunk] = self.solve_unknowns(self._candidates[s : s + chunk]).max(axis=0)
            self._cand_max = mx
        return self._cand_max

    def adjoint(self, position_xy: np.ndarray, release_ppm_m2ps: float = 1.0, *, floor: bool = True) -> np.ndarray:
        """Concentration at the plume cell containing ``position_xy`` for every candidate source.

        Solves Aᵀ y = e_x (one solve per position; positions (N, 2) are solved as one batch)
        and combines the candidates' bilinear source weights: value_i = Σ_k w_ik y_k.
        (2,) -> (N_e,); (N, 2) -> (N, N_e). A position in a solid cell gives zeros.
        """
        if self._cand_weights is None:
            raise ValueError("no candidates: pass candidates_xy or call set_candidates()")
        pos = np.asarray(position_xy, dtype=float)
        single = pos.ndim == 1
        pos = pos.reshape(-1, 2)
        rows = self.index.ravel()[self.cell_index(pos)]
        ok = rows >= 0
        out = np.zeros((len(pos), self._cand_weights.shape[1]))
        chunk = 256  # bounds the dense (n_unknowns, chunk) blocks
        live = np.flatnonzero(ok)
        for s in range(0, len(live), chunk):
            sel = live[s : s + chunk]
            e = np.zeros((self.n_unknowns, len(sel)))
            e[rows[sel], np.arange(len(sel))] = 1.0
            y = self._solve(e, trans="T")
            out[sel] = (self._cand_weights.T @ y).T * release_ppm_m2ps
        if floor and self.params.relative_floor > 0:
            self._apply_floor(out, self.candidate_maxima() * release_ppm_m2ps)
        return out[0] if single else out

    # ------------------------------------------------------------- diagnostics
    def outflow_ppm_m2ps(self, field: np.ndarray) -> float:
        """Total advective outflow of a field (ny, nx) through the outlet faces (ppm·m²/s)."""
        return float(self._outflow_coef @ np.asarray(field).reshape(-1)[self._flat_unknowns])


def _array_digest(*arrays: np.ndarray) -> str:
    hsh = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        hsh.update(str(a.dtype).encode() + str(a.shape).encode())
        hsh.update(a.tobytes())
    return hsh.hexdigest()


def plume_table_key(
    wind: WindField,
    candidates_xy: np.ndarray,
    params: PlumeParams = PlumeParams(),
    release_ppm_m2ps: float = 1.0,
    *,
    diffusivity_m2ps: float | np.ndarray | None = None,
    key_parts: Sequence[object] = (),
) -> str:
    """Content key of a plume table: version, caller's parts (e.g. the map hash), params,
    the wind's arrays, K, the candidates and the release."""
    k = params.diffusivity_m2ps if diffusivity_m2ps is None else diffusivity_m2ps
    return content_key(
        PLUME_VERSION,
        list(key_parts),
        asdict(params),
        float(release_ppm_m2ps),
        repr(wind.cell_size_m),
        _array_digest(wind.solid, np.asarray(wind.u_face_mps, float), np.asarray(wind.v_face_mps, float)),
        _array_digest(np.asarray(k, dtype=float)),
        _array_digest(np.asarray(candidates_xy, dtype=float).reshape(-1, 2)),
    )


def load_plume_table(
    wind: WindField,
    candidates_xy: np.ndarray,
    params: PlumeParams = PlumeParams(),
    release_ppm_m2ps: float = 1.0,
    *,
    diffusivity_m2ps: float | np.ndarray | None = None,
    key_parts: Sequence[object] = (),
    label: str = "plume",
    cache_dir: str | Path | None = None,
) -> np.ndarray:
    """The (n_cells, N_e) float32 prediction table, from the disk cache or built and cached.

    The file is ``<cache>/plume/<label>-<key[:16]>.npz``; the key covers ``key_parts`` (pass the
    map's content hash), the params, the wind arrays, K, the candidates and the release. A stale
    or corrupted file (world.cache verifies key and digest) is rebuilt and overwritten.
    """
    key = plume_table_key(
        wind, candidates_xy, params, release_ppm_m2ps, diffusivity_m2ps=diffusivity_m2ps, key_parts=key_parts
    )
    path = default_cache_dir(cache_dir) / "plume" / f"{label}-{key[:16]}.npz"
    # read-only and memory-mapped: the N robots of a host share the table's pages (nobody writes
    # into a table: PredictionTable.predict and .nominal copy what they hand out)
    cached = load_arrays(path, key, mmap=True)
    if cached is not None and "table" in cached:
        return cached["table"]
    # INFO on a cache miss only: the build takes seconds to a minute, and a command line shows it
    log.info(
        "building the plume table of map %r for %d candidates (first run, cached afterwards) ...",
        label,
        len(candidates_xy),
    )
    t0 = time.perf_counter()
    model = PlumeModel(wind, params, diffusivity_m2ps=diffusivity_m2ps)
    table = model.table(candidates_xy, release_ppm_m2ps)
    save_arrays(path, key, {"table": table})
    log.info(
        "plume table of map %r built (%d x %d) and cached at %s in %.1f s",
        label,
        *table.shape,
        path,
        time.perf_counter() - t0,
    )
    return table
