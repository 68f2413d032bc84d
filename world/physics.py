"""The default physics of a trial and the plume model matched to it.

One place decides how the estimator's plume model is tied to the ground-truth gas: the plume
model's eddy diffusivity is derived from the filament parameters (K = D + γ/2, plus the Taylor
dispersion of the wind-angle meander when it is on), on the same wind coarsened to the plume grid.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from world.filaments import FilamentParams
from world.flow import WindField
from world.maps import MapSpec
from world.plume import PlumeModel, PlumeParams, eddy_diffusivity_m2ps
from world.simulation import WorldParams

MIXED_CONCENTRATION_PPM = 10.0


def world_params(spec: MapSpec | None = None, mixed_concentration_ppm: float = MIXED_CONCENTRATION_PPM) -> WorldParams:
    """The defaults of docs/architecture.md as this project tuned them (docs/gas.md), for ``spec``.

    The source strength is set per map so that, once the gas is fully mixed downstream, its
    concentration is ``mixed_concentration_ppm``: Q = C_mix · Φ with Φ the map's total inlet
    volume flux (m²/s). With C_mix = 10 ppm ≈ 2·C_s of the TGS2620-like MOX curve (C_s = 4.57 ppm)
    the robots' side of every map sits in the sensor's responsive range and the plume near the
    source reaches a few hundred ppm, well below saturation (docs/gas.md).
    """
    params = WorldParams()
    if spec is None:
        return params
    if not mixed_concentration_ppm > 0:
        raise ValueError(f"mixed_concentration_ppm must be positive, got {mixed_concentration_ppm}")
    inflow_m2ps = sum(op.speed_mps * op.length_m for op in spec.inlets)
    return replace(params, gas=replace(params.gas, release_ppm_m2ps=mixed_concentration_ppm * inflow_m2ps))


MEANDER_MIXING_LENGTH_M = 1.0


def matched_diffusivity_m2ps(
    wind: WindField,
    gas: FilamentParams,
    plume: PlumeParams = PlumeParams(),
    include_meander: bool | None = None,
    mixing_length_m: float | None = MEANDER_MIXING_LENGTH_M,
) -> np.ndarray:
    """Per-cell eddy diffusivity (ny, nx) on the plume grid matched to the filament model.

    K = D + γ/2, plus, when the gas meanders (``include_meander`` defaults to that), the meander's
    dispersion θ_s²·|u|·min(|u|·T, L) with L = ``mixing_length_m`` (None: the uncapped Taylor
    term θ_s²·T·|u|²). L = 1 m matched the filament mean best on the built-in maps
    (docs/benchmarks-plume-match.md).
    """
    coarse = wind.coarsen(round(plume.cell_size_m / wind.cell_size_m))
    meander = gas.meander_on if include_meander is None else include_meander
    speed = np.linalg.norm(coarse.cell_velocity_mps(), axis=-1)
    k = eddy_diffusivity_m2ps(
        gas.diffusivity_m2ps,
        gas.width_growth_m2ps,
        include_meander=meander,
        meander_std_rad=gas.meander_std_rad,
        meander_time_s=gas.meander_time_s,
        speed_mps=speed,
        mixing_length_m=mixing_length_m,
    )
    return np.broadcast_to(np.asarray(k, dtype=float), coarse.shape).copy()


def matched_plume_model(
    spec: MapSpec,
    wind: WindField,
    gas: FilamentParams | None = None,
    plume: PlumeParams = PlumeParams(),
    include_meander: bool | None = None,
    candidates_xy: np.ndarray | None = None,
) -> PlumeModel:
    """The exact plume model of ``spec`` on ``wind`` with K matched to ``gas`` (default: the
    world's filament defaults for ``spec``)."""
    gas = world_params(spec).gas if gas is None else gas
    k = matched_diffusivity_m2ps(wind, gas, plume, include_meander)
    return PlumeModel(wind, plume, diffusivity_m2ps=k, candidates_xy=candidates_xy)
