"""The robots' prior knowledge, built from the model's own description of the environment: the
map they plan on, the candidate cells, the occupancy and the plume model's prediction table.

Nothing here reads the ground truth: the description says which map, which turbulent mixing and
which plume model the robots assume (tools/mission/build.py makes it from a mission's config, by
default as copies of the truth's values), and the shared solvers (``world.wind``) turn it into a
wind of the model's own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from knowledge.mixing import TurbulentMixing
from knowledge.plume import PlumeParams
from knowledge.plume_models import plume_model
from swarm.grids import BeliefGrid, OccupancyGrid, PredictionTable
from world.flow import WindField
from world.geometry import rasterize
from world.maps import MapSpec, Opening
from world.wind import load_wind


@dataclass(frozen=True)
class WindPrior:
    """What the robots' model does not know for sure about the airflow, as an ensemble of plume
    models over the map's boundary conditions (docs/mismatch.md): besides the map as written, each
    inlet moved along its wall by each of ``inlet_shifts_m`` (where the moved inlet still fits on its
    wall, clear of solids and of the other openings; a wind solved on the moved inlet's map) and
    every inlet's speed × each of ``inlet_speed_factors`` (the nominal wind × the factor: the mean
    flow's quasi-linear response to its supply rate, docs/world.md, with no solve of its own), and
    the nominal wind with the plume's eddy diffusivity × each of ``mixing_factors`` (the model unsure
    of the mixing: an inflow that varies in time, or a flow the model's solver resolves less well,
    spreads the time-mean plume wider than the steady model's; docs/mismatch.md §6), and each inlet
    put on every other outer wall, centred at each of ``inlet_wall_fractions`` of that wall's length
    (where it fits; the model unsure which wall a supply is on — a wind solved each). The nominal
    model has prior weight ``nominal_weight``, the variants share the rest equally. Empty tuples =
    the single model of the map (the default).
    """

    inlet_shifts_m: tuple[float, ...] = ()
    inlet_speed_factors: tuple[float, ...] = ()
    nominal_weight: float = 0.5
    mixing_factors: tuple[float, ...] = ()
    inlet_wall_fractions: tuple[float, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "inlet_shifts_m", tuple(float(v) for v in self.inlet_shifts_m))
        object.__setattr__(self, "inlet_speed_factors", tuple(float(v) for v in self.inlet_speed_factors))
        object.__setattr__(self, "mixing_factors", tuple(float(v) for v in self.mixing_factors))
        object.__setattr__(self, "inlet_wall_fractions", tuple(float(v) for v in self.inlet_wall_fractions))
        if not all(math.isfinite(v) and 0 < v < 1 for v in self.inlet_wall_fractions):
            raise ValueError(f"inlet_wall_fractions must lie in (0, 1), got {self.inlet_wall_fractions}")
        if not all(math.isfinite(v) and v != 0.0 for v in self.inlet_shifts_m):
            raise ValueError(f"inlet_shifts_m must be finite and non-zero, got {self.inlet_shifts_m}")
        if not all(math.isfinite(v) and v > 0 and v != 1.0 for v in self.inlet_speed_factors):
            raise ValueError(f"inlet_speed_factors must be positive and not 1, got {self.inlet_speed_factors}")
        if not all(math.isfinite(v) and v > 0 and v != 1.0 for v in self.mixing_factors):
            raise ValueError(f"mixing_factors must be positive and not 1, got {self.mixing_factors}")
        if not (math.isfinite(self.nominal_weight) and 0 < self.nominal_weight <= 1):
            raise ValueError(f"nominal_weight must be in (0, 1], got {self.nominal_weight}")

    @property
    def empty(self) -> bool:
        return not (self.inlet_shifts_m or self.inlet_speed_factors or self.mixing_factors or self.inlet_wall_fractions)

    def variants(self, spec: MapSpec) -> list[tuple[str, MapSpec, float, float]]:
        """(label, map, wind scale, mixing factor) of every model of the ensemble, the map as
        written first: a model's wind is solved on its map and multiplied by its scale (1 but for
        speed variants, whose map is the nominal one), and its plume's eddy diffusivity is the
        matched one × its mixing factor (1 but for mixing variants)."""
        out = [("nominal", spec, 1.0, 1.0)]
        for k, op in enumerate(spec.inlets):
            for shift in self.inlet_shifts_m:
                moved = replace(op, start_m=op.start_m + shift, end_m=op.end_m + shift)
                others = spec.inlets[:k] + spec.inlets[k + 1 :] + spec.outlets
                if _opening_fits(spec, moved, others):
                    inlets = spec.inlets[:k] + (moved,) + spec.inlets[k + 1 :]
                    out.append((f"inlet{k}{shift:+g}m", replace(spec, inlets=inlets), 1.0, 1.0))
        for factor in self.inlet_speed_factors:
            out.append((f"speed×{factor:g}", spec, factor, 1.0))
        for factor in self.mixing_factors:
            out.append((f"mixing×{factor:g}", spec, 1.0, factor))
        for k, op in enumerate(spec.inlets):
            others = spec.inlets[:k] + spec.inlets[k + 1 :] + spec.outlets
            for wall in ("west", "east", "south", "north"):
                if wall == op.wall:
                    continue
                length = spec.height_m if wall in ("east", "west") else spec.width_m
                for frac in self.inlet_wall_fractions:
                    h = spec.cell_size_m
                    start = round((frac * length - op.length_m / 2) / h) * h  # on the cell grid
                    moved = replace(op, wall=wall, start_m=start, end_m=start + op.length_m)
                    if _opening_fits(spec, moved, others):
                        inlets = spec.inlets[:k] + (moved,) + spec.inlets[k + 1 :]
                        out.append((f"inlet{k}@{wall}{frac:g}", replace(spec, inlets=inlets), 1.0, 1.0))
        return out

    def log_weights(self, n_models: int) -> np.ndarray:
        """(K,) normalized log prior of K models, the nominal first."""
        if n_models == 1:
            return np.zeros(1)
        w = np.full(n_models, (1.0 - self.nominal_weight) / (n_models - 1))
        w[0] = self.nominal_weight
        with np.errstate(divide="ignore"):
            return np.log(w / w.sum())


def plume_grid_wind(wind: WindField, cell_size_m: float) -> np.ndarray:
    """(ny, nx, 2) the wind's cell velocities on the plume grid of ``cell_size_m``."""
    coarse = wind.coarsen(round(cell_size_m / wind.cell_size_m))
    return coarse.cell_velocity_mps()


def scaled_mixing(mixing: TurbulentMixing, factor: float) -> TurbulentMixing:
    """``mixing`` whose matched eddy diffusivity is ``factor`` × its own: every term of
    K = D + γ/2 + θ_s²·|u|·min(|u|·T, L) scaled (D and γ × factor, θ_s × √factor)."""
    if factor == 1.0:
        return mixing
    return replace(
        mixing,
        diffusivity_m2ps=mixing.diffusivity_m2ps * factor,
        width_growth_m2ps=mixing.width_growth_m2ps * factor,
        meander_std_rad=mixing.meander_std_rad * math.sqrt(factor),
    )


def _opening_fits(spec: MapSpec, op: Opening, others: tuple[Opening, ...]) -> bool:
    """Whether an opening lies on its wall, overlaps no other opening of that wall, and opens onto
    free cells all along (checked one cell inside the wall)."""
    length = spec.height_m if op.wall in ("east", "west") else spec.width_m
    if op.start_m < -1e-9 or op.end_m > length + 1e-9:
        return False
    if any(o.wall == op.wall and o.start_m < op.end_m and op.start_m < o.end_m for o in others):
        return False
    h = spec.cell_size_m
    for a in np.arange(op.start_m + h / 2, op.end_m, h):
        x, y = {
            "east": (spec.width_m - h / 2, a),
            "west": (h / 2, a),
            "north": (a, spec.height_m - h / 2),
            "south": (a, h / 2),
        }[op.wall]
        if not spec.is_free(float(x), float(y)):
            return False
    return True


@dataclass(frozen=True)
class ModelDescription:
    """The environment as the robots' model describes it.

    spec: the map the robots plan on and solve their wind on.
    mixing: the turbulent mixing the plume model assumes.
    plume: the plume model's parameters (its grid among them).
    plume_model: the registered plume model's name (knowledge.plume_models).
    belief_cell_m: the candidate cells' size, m.
    robot_radius_m: the robots' radius the planner keeps clear of obstacles, m.
    wind_prior: the uncertain boundary conditions, for an ensemble of plume models (WindPrior).
    """

    spec: MapSpec
    mixing: TurbulentMixing
    plume: PlumeParams
    plume_model: str
    belief_cell_m: float
    robot_radius_m: float
    wind_prior: WindPrior = WindPrior()


@dataclass(frozen=True, eq=False)
class Knowledge:
    """What every robot knows before it starts: the map it plans on, the candidate cells and the
    plume model's prediction table (built from the model's description, never from the world's
    ground truth)."""

    spec: MapSpec
    grid: BeliefGrid
    occupancy: OccupancyGrid
    table: PredictionTable
    robot_radius_m: float


def belief_grid(spec: MapSpec, cell_size_m: float) -> BeliefGrid:
    """Candidate cells of ``cell_size_m`` whose centre is in free space."""
    nx = round(spec.width_m / cell_size_m)
    ny = round(spec.height_m / cell_size_m)
    xs = (np.arange(nx) + 0.5) * cell_size_m
    ys = (np.arange(ny) + 0.5) * cell_size_m
    free = np.array([[spec.is_free(x, y) for x in xs] for y in ys])
    return BeliefGrid(cell_size_m=cell_size_m, free=free)


def build_knowledge(description: ModelDescription, cache_dir: str | Path | None = None) -> Knowledge:
    """The map, belief grid and plume table the robots use, from ``description`` alone (the wind
    solved, or read from the cache, on the description's map)."""
    spec = description.spec
    grid = belief_grid(spec, description.belief_cell_m)
    model = plume_model(description.plume_model, params=description.plume)
    variants = description.wind_prior.variants(spec)
    blocks, winds = [], []
    for _label, variant, scale, mixing_factor in variants:  # the nominal model first, then the variants
        wind = load_wind(variant, cache_dir=cache_dir)
        if scale != 1.0:
            wind = replace(wind, u_face_mps=wind.u_face_mps * scale, v_face_mps=wind.v_face_mps * scale)
        mixing = scaled_mixing(description.mixing, mixing_factor)
        blocks.append(model.table(variant, wind, grid.centers_m(), mixing, cache_dir=cache_dir))
        winds.append(plume_grid_wind(wind, model.params.cell_size_m))
    cell_m = model.params.cell_size_m
    coarse_shape = (round(spec.height_m / cell_m), round(spec.width_m / cell_m))
    # the model winds on the plume grid (None where the coarsened wind is not on the table's grid)
    model_wind = None
    if all(w.shape[:2] == coarse_shape for w in winds):
        model_wind = np.ascontiguousarray(np.stack([w.reshape(-1, 2) for w in winds]), dtype=np.float32)
    if len(blocks) == 1:
        table = PredictionTable(cell_size_m=cell_m, shape=coarse_shape, values=blocks[0], model_wind_mps=model_wind)
    else:
        log_prior = tuple(float(v) for v in description.wind_prior.log_weights(len(blocks)))
        values = np.ascontiguousarray(np.concatenate(blocks, axis=1))
        table = PredictionTable(
            cell_size_m=cell_m, shape=coarse_shape, values=values, model_log_prior=log_prior, model_wind_mps=model_wind
        )
    occupancy = OccupancyGrid(cell_size_m=spec.cell_size_m, solid=rasterize(spec).solid)
    return Knowledge(spec, grid, occupancy, table, description.robot_radius_m)
