"""Gas detection without calibration: a per-robot adaptive threshold on the sensor's own readings,
for the field baselines (surge-cast, infotaxis) that act on hits rather than on ranks.

A MOX unit reads Rs = R0·(1 + d)·r(C) with r(C) = (1 + C/C_s)^(−α) the sensor type's curve, R0
unknown per unit and d a slow drift. So the drop of log Rs below the unit's own clean-air level,

    drop = log Rs_air − log Rs = α·log(1 + C/C_s),

is the same function of C for every unit of the type whatever its R0: a threshold θ on the drop
is a threshold in ppm, C_θ = C_s·(exp(θ/α) − 1), that no unit needs calibrating for. The
clean-air level is a high quantile of the unit's own recovered resistances so far (gas only ever
lowers Rs, and a quantile ignores the noise's outliers); the resistance is the lag-inverted one
(swarm/response.py), so a hit starts and ends within a reading of the gas, not τ_decay = 16 s
later. A hit also needs the drop to stand ``noise_k`` noise levels above the unit's own reading
noise (the robust spread of its reading-to-reading differences), so a noisy unit does not hit on
its noise. A calibrated sensor reads C itself: its drop is α·log(1 + C/C_s), the same threshold.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from swarm.response import ResponseInverter, ResponseParams, SensorType


@dataclass(frozen=True)
class DetectionParams:
    """threshold: θ, the log-resistance drop below clean air that counts as gas (0.1 ≈ 0.7 ppm
    for the TGS2620 curve); noise_k: the drop must also exceed noise_k × the unit's noise level;
    air_quantile: the quantile of the unit's resistances so far taken as its clean-air level;
    noise_window: the readings the noise level is estimated over; min_readings: readings before
    the first hit can be called (the clean-air level needs a few)."""

    threshold: float = 0.1
    noise_k: float = 4.0
    air_quantile: float = 0.95
    noise_window: int = 60
    min_readings: int = 5

    def __post_init__(self):
        if not (math.isfinite(self.threshold) and self.threshold > 0):
            raise ValueError(f"DetectionParams.threshold must be > 0, got {self.threshold!r}")
        if not (math.isfinite(self.noise_k) and self.noise_k >= 0):
            raise ValueError(f"DetectionParams.noise_k must be >= 0, got {self.noise_k!r}")
        if not 0.5 <= self.air_quantile <= 1:
            raise ValueError(f"DetectionParams.air_quantile must be in [0.5, 1], got {self.air_quantile!r}")
        if self.noise_window < 3:
            raise ValueError(f"DetectionParams.noise_window must be >= 3, got {self.noise_window!r}")
        if self.min_readings < 1:
            raise ValueError(f"DetectionParams.min_readings must be >= 1, got {self.min_readings!r}")


@dataclass(frozen=True)
class CurveType:
    """What the detector may know of the sensor: its type's curve and dynamics, and its board."""

    curve_scale_ppm: float
    curve_exponent: float
    response: SensorType
    calibrated: bool

    def threshold_ppm(self, drop: float) -> float:
        """The concentration whose drop is ``drop`` on this type's curve."""
        return self.curve_scale_ppm * math.expm1(drop / self.curve_exponent)

    def drop_of_ppm(self, c_ppm: float) -> float:
        return self.curve_exponent * math.log1p(max(c_ppm, 0.0) / self.curve_scale_ppm)


class Detector:
    """One robot's readings, in time order → (hit, drop) per reading."""

    def __init__(self, params: DetectionParams, curve: CurveType):
        self.params = params
        self.curve = curve
        self._inverter = ResponseInverter(ResponseParams(mode="invert"), curve.response)
        self._log_rs: list[float] = []
        self._diffs: deque[float] = deque(maxlen=params.noise_window)
        self.readings = 0
        self.hits = 0

    def noise_level(self) -> float:
        """The robust standard deviation of one reading's log resistance (from the MAD of the
        reading-to-reading differences, which the slow drift and the plume's structure barely move)."""
        if len(self._diffs) < 3:
            return 0.0
        d = np.asarray(self._diffs)
        return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(2.0))

    def update(self, t_s: float, value: float) -> tuple[bool, float]:
        """The reading ``value`` taken at ``t_s`` (output volts, or ppm when calibrated): whether
        it is a hit and its drop below clean air (log units, ≥ 0)."""
        self.readings += 1
        if self.curve.calibrated:
            drop = self.curve.drop_of_ppm(value)
            hit = self.readings >= self.params.min_readings and drop > self.params.threshold
            self.hits += hit
            return hit, drop
        rs = -self._inverter.feature(t_s, value)  # the lag-inverted resistance
        log_rs = math.log(max(rs, 1e-9 * self.curve.response.load_ohm))
        if self._log_rs:
            self._diffs.append(log_rs - self._log_rs[-1])
        self._log_rs.append(log_rs)
        air = float(np.quantile(self._log_rs, self.params.air_quantile))
        drop = max(air - log_rs, 0.0)
        hit = (
            self.readings >= self.params.min_readings
            and drop > self.params.threshold
            and drop > self.params.noise_k * self.noise_level()
        )
        self.hits += hit
        return hit, drop
