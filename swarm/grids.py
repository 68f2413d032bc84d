"""The grids a robot knows: candidate source cells (the belief grid), the occupancy map it plans on,
and the plume model's prediction table — plain data handed to the robot, never the world itself."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class BeliefGrid:
    """Candidate source cells: a ny × nx grid of square cells of ``cell_size_m``.

    free: (ny, nx) bool, True for candidate cells (centre not inside an obstacle). Candidates are
    the free cells in row-major order; N_e = free.sum(). Cell (j, i) has its centre at
    ((i+½)·h, (j+½)·h) in the map frame.
    """

    cell_size_m: float
    free: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return self.free.shape

    @property
    def n_candidates(self) -> int:
        return int(self.free.sum())

    def cells(self) -> np.ndarray:
        """(N_e, 2) int (j, i) of each candidate."""
        return np.argwhere(self.free)

    def centers_m(self) -> np.ndarray:
        """(N_e, 2) centre (x, y) of each candidate in m."""
        ji = self.cells()
        return (ji[:, ::-1] + 0.5) * self.cell_size_m

    def index_grid(self) -> np.ndarray:
        """(ny, nx) int: the candidate index of each cell, −1 where not a candidate."""
        idx = np.full(self.shape, -1, dtype=np.int64)
        idx[self.free] = np.arange(self.n_candidates)
        return idx

    def to_image(self, values: np.ndarray, fill: float = np.nan) -> np.ndarray:
        """Scatter per-candidate values (N_e,) into a (ny, nx) image."""
        img = np.full(self.shape, fill, dtype=float)
        img[self.free] = values
        return img


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """The map as a robot plans on it: solid (ny, nx) bool cells of ``cell_size_m``; the area is
    enclosed by walls."""

    cell_size_m: float
    solid: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return self.solid.shape

    @property
    def width_m(self) -> float:
        return self.solid.shape[1] * self.cell_size_m

    @property
    def height_m(self) -> float:
        return self.solid.shape[0] * self.cell_size_m


@dataclass(frozen=True, eq=False)
class PredictionTable:
    """The plume model's predictions: ``values[r, i]`` = mean concentration (ppm) in plume cell r
    (row-major over a ``shape`` grid of ``cell_size_m`` cells) if the source is candidate i.

    values: (ny·nx, N_e) float32, exact zeros below the model's floor; for an ensemble of K plume
        models (knowledge.build.WindPrior), (ny·nx, K·N_e): model k's predictions in columns
        k·N_e … (k+1)·N_e − 1, so candidate k·N_e + i is "the source is cell i and model k is right".
    model_log_prior: (K,) the models' normalized log prior weights; () for a single model.
    model_wind_mps: (K, ny·nx, 2) float32, the wind each model was computed on, as cell velocities
        on the same plume grid (what an anemometer there would read under that model); None when
        the table was built without it.
    """

    cell_size_m: float
    shape: tuple[int, int]
    values: np.ndarray
    model_log_prior: tuple[float, ...] = ()
    model_wind_mps: np.ndarray | None = None

    @property
    def n_models(self) -> int:
        """K, the plume models the table holds (1 without an ensemble)."""
        return max(1, len(self.model_log_prior))

    def nominal(self) -> PredictionTable:
        """The table of the ensemble's first model (the map as written); itself without an ensemble."""
        if self.n_models == 1:
            return self
        n = self.values.shape[1] // self.n_models
        wind = None if self.model_wind_mps is None else self.model_wind_mps[:1]
        return PredictionTable(self.cell_size_m, self.shape, np.ascontiguousarray(self.values[:, :n]), (), wind)

    def rows_at(self, points_m: np.ndarray) -> np.ndarray:
        """Row index of the plume cell containing each point; (N, 2) m -> (N,) int."""
        pts = np.asarray(points_m, dtype=float).reshape(-1, 2)
        ny, nx = self.shape
        i = np.clip(np.floor(pts[:, 0] / self.cell_size_m).astype(np.int64), 0, nx - 1)
        j = np.clip(np.floor(pts[:, 1] / self.cell_size_m).astype(np.int64), 0, ny - 1)
        return j * nx + i

    def predict(self, points_m: np.ndarray) -> np.ndarray:
        """(N, N_e) predictions at the points."""
        return self.values[self.rows_at(points_m)]
