"""The default physics of a trial: the ground truth's parameters as this project tuned them.

The robots' plume model is matched to them elsewhere (knowledge/mixing.py, from a copy that
tools/mission/build.py makes): nothing of the truth imports the robots' model.

The truth's time-varying inflow (model-mismatch experiments) is off here; a caller turns it on
with ``replace(world_params(spec), inflow=InflowVariation(...))`` (``InflowVariation`` is
world/filaments.py's, importable from here too).
"""

from __future__ import annotations

from dataclasses import replace

from world.filaments import InflowVariation
from world.maps import MapSpec
from world.simulation import WorldParams

__all__ = ["MIXED_CONCENTRATION_PPM", "InflowVariation", "world_params"]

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
