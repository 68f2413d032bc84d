"""The turbulent mixing the robots' plume model assumes, and the eddy diffusivity matched to it.

The exact plume model's eddy diffusivity is derived from the model's own mixing parameters
(K = D + γ/2, plus the Taylor dispersion of the wind-angle meander when it is on), on the wind
coarsened to the plume grid. By default (tools/mission/build.py) those parameters are copied from
the ground truth's filament defaults, so the model matches the gas the world releases.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from knowledge.plume import PlumeModel, PlumeParams, eddy_diffusivity_m2ps
from world.flow import WindField

MEANDER_MIXING_LENGTH_M = 1.0


@dataclass(frozen=True)
class TurbulentMixing:
    """The gas's mixing as the plume model assumes it (the filament model's terms, docs/gas.md).

    diffusivity_m2ps: D of the filaments' random walk.
    width_growth_m2ps: γ of the filaments' width growth σ² = σ0² + γ·age.
    meander: whether the wind angle meanders.
    meander_std_rad: stationary std θ_s of the meander angle.
    meander_time_s: its correlation time T.
    """

    diffusivity_m2ps: float
    width_growth_m2ps: float
    meander: bool
    meander_std_rad: float
    meander_time_s: float

    @property
    def meander_on(self) -> bool:
        return self.meander and self.meander_std_rad > 0.0


def matched_diffusivity_m2ps(
    wind: WindField,
    mixing: TurbulentMixing,
    plume: PlumeParams = PlumeParams(),
    include_meander: bool | None = None,
    mixing_length_m: float | None = MEANDER_MIXING_LENGTH_M,
) -> np.ndarray:
    """Per-cell eddy diffusivity (ny, nx) on the plume grid matched to ``mixing``.

    K = D + γ/2, plus, when the gas meanders (``include_meander`` defaults to that), the meander's
    dispersion θ_s²·|u|·min(|u|·T, L) with L = ``mixing_length_m`` (None: the uncapped Taylor
    term θ_s²·T·|u|²). L = 1 m matched the filament mean best on the built-in maps
    (docs/benchmarks-plume-match.md).
    """
    coarse = wind.coarsen(round(plume.cell_size_m / wind.cell_size_m))
    meander = mixing.meander_on if include_meander is None else include_meander
    speed = np.linalg.norm(coarse.cell_velocity_mps(), axis=-1)
    k = eddy_diffusivity_m2ps(
        mixing.diffusivity_m2ps,
        mixing.width_growth_m2ps,
        include_meander=meander,
        meander_std_rad=mixing.meander_std_rad,
        meander_time_s=mixing.meander_time_s,
        speed_mps=speed,
        mixing_length_m=mixing_length_m,
    )
    return np.broadcast_to(np.asarray(k, dtype=float), coarse.shape).copy()


def matched_plume_model(
    wind: WindField,
    mixing: TurbulentMixing,
    plume: PlumeParams = PlumeParams(),
    include_meander: bool | None = None,
    candidates_xy: np.ndarray | None = None,
) -> PlumeModel:
    """The exact plume model on ``wind`` with K matched to ``mixing``."""
    k = matched_diffusivity_m2ps(wind, mixing, plume, include_meander)
    return PlumeModel(wind, plume, diffusivity_m2ps=k, candidates_xy=candidates_xy)
