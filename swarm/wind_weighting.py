"""Which plume model's wind is right: the robot's anemometer readings against each model of an
ensemble (docs/mismatch.md §6).

Every model k of a prediction table's ensemble comes with the wind it was computed on
(``PredictionTable.model_wind_mps``, the cell velocities on the plume grid). A reading v at x
has, under model k, the error model v − u_k(x) ~ N(0, σ_k² I) with
σ_k² = error_mps² + (error_relative·|u_k(x)|)²: the instrument's noise and the model's own error,
which grows with the speed it predicts. The readings along a path share the model's error over
about ``spacing_m`` (the plume grid's features), so a reading counts only once the robot is
``spacing_m`` from the last one counted: a parked robot adds nothing. The sum over the counted
readings is each model's wind log-likelihood, added to the ensemble's gas evidence.

The fit is 1 − Σ|v − u_k|² / Σ|v|² over the counted readings, for the model k of the largest wind
likelihood: 1 when the model's wind is the one measured, 0 when it explains the readings no better
than calm air would, negative when worse (clipped at −1: a wind the wrong way).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from swarm.anemometer import Anemometer, AnemometerParams
from swarm.grids import PredictionTable


@dataclass(frozen=True)
class WindWeightParams:
    """The anemometer that weighs the plume models of an ensemble by the wind they predict.

    on: whether the robot carries one (then the paper's methods weigh their models with it; the
    gas readings alone otherwise). error_mps, error_relative: the reading's error under a model,
    σ² = error_mps² + (error_relative·|u|)². spacing_m: readings closer than this to the last
    counted one are not counted. anemometer: the instrument.
    """

    on: bool = False
    # the gas readings' evidence × max(wind fit, temper_floor) once the fit is known: a model whose
    # wind is wrong carries its plume wrong too, so its predictions are trusted less (off: the
    # wind only weighs the models)
    temper: bool = False
    temper_floor: float = 0.1
    # the credible region is that of the belief spread by a Gaussian of σ = region_m · e, e the
    # best model's relative wind error (WindWeighting.model_error; region_net: less the
    # instrument's own noise): a plume model whose wind is wrong by that fraction carries the plume
    # off, so the cell it points to is off too (0: the belief's own region; docs/mismatch.md §8)
    region_m: float = 0.0
    region_net: bool = True
    error_mps: float = 0.05
    error_relative: float = 0.3
    spacing_m: float = 0.5
    anemometer: AnemometerParams = field(default_factory=AnemometerParams)

    def __post_init__(self):
        for name in ("on", "temper", "region_net"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"WindWeightParams.{name} must be true or false, got {getattr(self, name)!r}")
        floor = self.temper_floor
        if isinstance(floor, bool) or not isinstance(floor, (int, float)) or not 0 < floor <= 1:
            raise ValueError(f"WindWeightParams.temper_floor must be in (0, 1], got {floor!r}")
        for name in ("error_mps", "error_relative", "spacing_m", "region_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"WindWeightParams.{name} must be a finite number >= 0, got {value!r}")
        if self.error_mps == 0 and self.error_relative == 0:
            raise ValueError("WindWeightParams: error_mps and error_relative must not both be 0")
        if not isinstance(self.anemometer, AnemometerParams):
            raise ValueError(f"WindWeightParams.anemometer must be AnemometerParams, got {self.anemometer!r}")


def region_sigma_m(region_m: float, error: float | None) -> float:
    """σ (m) of the spread of the credible region's belief: ``region_m`` · the relative wind error
    (:meth:`WindWeighting.model_error`, clipped to [0, 1]); 0 without one."""
    if error is None or region_m <= 0.0:
        return 0.0
    return float(region_m) * min(1.0, max(0.0, float(error)))


class WindWeighting:
    """One robot's running wind log-likelihood of the K models of ``table``."""

    def __init__(self, table: PredictionTable, params: WindWeightParams, rng: np.random.Generator):
        if table.model_wind_mps is None:
            raise ValueError("the prediction table carries no model winds (knowledge.build makes them)")
        self.table = table
        self._wind: np.ndarray = table.model_wind_mps  # (K, rows, 2)
        self.params = params
        self.anemometer = Anemometer(params.anemometer, rng)
        self.log_likelihood = np.zeros(table.n_models)
        self._sq_error = np.zeros(table.n_models)  # Σ |v − u_k|² over the counted readings
        self._readings: list[np.ndarray] = []  # the counted readings (J, 2)
        self._last_xy: np.ndarray | None = None

    @property
    def n_counted(self) -> int:
        return len(self._readings)

    def update(self, t_s: np.ndarray, wind_mps: np.ndarray, positions_m: np.ndarray) -> bool:
        """Take the world's wind at K samples (times, winds (K, 2), positions (K, 2)); True when a
        reading was counted."""
        readings = self.anemometer.read(t_s, wind_mps)
        if len(readings) == 0:
            return False
        times = np.asarray(t_s, dtype=float).reshape(-1)
        index = np.searchsorted(times, readings.times_s)  # each reading's sample (its time is one)
        positions = np.asarray(positions_m, dtype=float).reshape(-1, 2)[np.clip(index, 0, len(times) - 1)]
        # a reading below the instrument's threshold is calm (its direction is unknown, its speed ~0)
        measured = np.nan_to_num(readings.velocity_mps, nan=0.0)
        counted = False
        for v, xy in zip(measured, positions):
            if self._last_xy is not None and np.hypot(*(xy - self._last_xy)) < self.params.spacing_m:
                continue
            self._last_xy = xy
            u = self._wind[:, self.table.rows_at(xy[None])[0]].astype(np.float64)  # (K, 2)
            var = self.params.error_mps**2 + (self.params.error_relative * np.hypot(u[:, 0], u[:, 1])) ** 2
            sq = np.sum((v[None] - u) ** 2, axis=1)
            self.log_likelihood -= 0.5 * sq / var + np.log(var)  # the 2-D Gaussian's −log(2πσ²), constant dropped
            self._sq_error += sq
            self._readings.append(v)
            counted = True
        return counted

    def evidence_weight(self) -> float:
        """The gas evidence's weight: max(wind fit, temper_floor) with ``temper`` on and the fit
        known, else 1."""
        fit = self.fit() if self.params.temper else None
        return 1.0 if fit is None else min(1.0, max(fit, self.params.temper_floor))

    def model_error(self, net: bool = True) -> float | None:
        """The best model's relative wind error in [0, 1]: √(1 − fit), with ``net`` less the share
        the instrument's own noise adds — (noise_relative² + direction_noise_rad²) of the speed and
        2·noise_mps² per reading (AnemometerParams) — so a model whose wind is the world's has an
        error near 0, not the noise's. None without a fit."""
        fit = self.fit()
        if fit is None:
            return None
        share = 1.0 - fit
        if net:
            a = self.params.anemometer
            spread = float(np.sum(np.array(self._readings) ** 2))
            additive = 2.0 * a.noise_mps**2 * len(self._readings) / spread
            share -= a.noise_relative**2 + a.direction_noise_rad**2 + additive
        return math.sqrt(min(1.0, max(0.0, share)))

    def fit(self) -> float | None:
        """1 − Σ|v − u_k|² / Σ|v|² of the best model k, at least −1 (module doc); None before three counted
        readings or when all of them were calm."""
        if len(self._readings) < 3:
            return None
        spread = float(np.sum(np.array(self._readings) ** 2))
        if spread <= 0.0:
            return None
        best = int(np.argmax(self.log_likelihood))
        return max(-1.0, 1.0 - float(self._sq_error[best]) / spread)
