"""The robots' prior knowledge, built from the model's own description of the environment: the
map they plan on, the candidate cells, the occupancy and the plume model's prediction table.

Nothing here reads the ground truth: the description says which map, which turbulent mixing and
which plume model the robots assume (tools/mission/build.py makes it from a mission's config, by
default as copies of the truth's values), and the shared solvers (``world.wind``) turn it into a
wind of the model's own.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from knowledge.mixing import TurbulentMixing
from knowledge.plume import PlumeParams
from knowledge.plume_models import plume_model
from swarm.grids import BeliefGrid, OccupancyGrid, PredictionTable
from world.geometry import rasterize
from world.maps import MapSpec
from world.wind import load_wind


@dataclass(frozen=True)
class ModelDescription:
    """The environment as the robots' model describes it.

    spec: the map the robots plan on and solve their wind on.
    mixing: the turbulent mixing the plume model assumes.
    plume: the plume model's parameters (its grid among them).
    plume_model: the registered plume model's name (knowledge.plume_models).
    belief_cell_m: the candidate cells' size, m.
    robot_radius_m: the robots' radius the planner keeps clear of obstacles, m.
    """

    spec: MapSpec
    mixing: TurbulentMixing
    plume: PlumeParams
    plume_model: str
    belief_cell_m: float
    robot_radius_m: float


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
    wind = load_wind(spec, cache_dir=cache_dir)
    grid = belief_grid(spec, description.belief_cell_m)
    model = plume_model(description.plume_model, params=description.plume)
    values = model.table(spec, wind, grid.centers_m(), description.mixing, cache_dir=cache_dir)
    cell_m = model.params.cell_size_m
    coarse_shape = (round(spec.height_m / cell_m), round(spec.width_m / cell_m))
    table = PredictionTable(cell_size_m=cell_m, shape=coarse_shape, values=values)
    occupancy = OccupancyGrid(cell_size_m=spec.cell_size_m, solid=rasterize(spec).solid)
    return Knowledge(spec, grid, occupancy, table, description.robot_radius_m)
