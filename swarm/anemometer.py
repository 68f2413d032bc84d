"""A robot's 2-D ultrasonic anemometer: the world's wind at the robot in, a noisy averaged wind
reading out once per readout period (docs/wind.md has the world's wind).

The instrument averages the true wind over each readout window (samples after the previous
readout up to and including this one), then adds its errors: a multiplicative speed error, a
direction error and an additive per-component error. Below its starting threshold it reports
the speed but not the direction. Directions are the way the air moves *to*, in rad,
counter-clockwise from +x in the map frame (the pose's convention); the readings are of the wind
over the ground, in the map frame: the robot's own motion and heading are assumed compensated.

Pure numpy; all randomness comes from the generator handed in (``anemometer_rng``: a stream of
its own, so giving a robot an anemometer changes none of its other draws).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

# relative tolerance on the readout clock, as the gas sensor's (swarm.sensor): world times are
# sums of 0.1 s steps and are not exact
_READOUT_TOLERANCE = 1e-9
_DRAWS_PER_READING = 4  # speed, direction, then the two components


def anemometer_rng(seed: int, robot: int) -> np.random.Generator:
    """Robot ``robot``'s anemometer generator for trial ``seed``: child (4, robot) of the trial's
    SeedSequence (after the recovery stream's (3, robot); docs/architecture.md, seeds)."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(4, int(robot))))


@dataclass(frozen=True)
class AnemometerParams:
    """One anemometer's constants.

    Reading of a window's mean wind w̄ (speed s, direction θ):
    v = s·(1 + noise_relative·ε₁)⁺ · (cos, sin)(θ + direction_noise_rad·ε₂) + noise_mps·(ε₃, ε₄);
    its speed is |v|, its direction atan2(v) — unknown (NaN) when |v| < threshold_mps. One
    reading every period_s.
    """

    noise_mps: float = 0.02  # sd of the additive noise per component, m/s
    noise_relative: float = 0.05  # sd of the multiplicative speed noise
    direction_noise_rad: float = 0.05  # sd of the direction noise (≈ 3°)
    threshold_mps: float = 0.02  # starting threshold: below it the direction is unknown
    period_s: float = 0.5  # readout period

    def __post_init__(self):
        for name in ("noise_mps", "noise_relative", "direction_noise_rad", "threshold_mps", "period_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"AnemometerParams.{name}: expected a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"AnemometerParams.{name}: must be finite, got {value!r}")
            if value < 0 or (name == "period_s" and value == 0):
                bound = "> 0" if name == "period_s" else ">= 0"
                raise ValueError(f"AnemometerParams.{name}: must be {bound}, got {value!r}")

    def without_noise(self) -> AnemometerParams:
        """The same instrument with no noise (its threshold and period kept)."""
        return AnemometerParams(0.0, 0.0, 0.0, self.threshold_mps, self.period_s)


@dataclass(frozen=True)
class AnemometerReadings:
    """Readings of one ``read`` call: times_s (J,), speed_mps (J,) ≥ 0, direction_rad (J,) in
    (−π, π], NaN where the speed is below the threshold; samples (J,) int, how many true samples
    each reading averaged."""

    times_s: np.ndarray
    speed_mps: np.ndarray
    direction_rad: np.ndarray
    samples: np.ndarray

    def __len__(self) -> int:
        return int(self.times_s.shape[0])

    @property
    def velocity_mps(self) -> np.ndarray:
        """(J, 2) the readings as wind vectors; a row of NaN where the direction is unknown."""
        return self.speed_mps[:, None] * np.stack([np.cos(self.direction_rad), np.sin(self.direction_rad)], axis=-1)

    @property
    def known(self) -> np.ndarray:
        """(J,) bool: the readings whose direction is known (at or above the threshold)."""
        return ~np.isnan(self.direction_rad)

    @staticmethod
    def empty() -> AnemometerReadings:
        return AnemometerReadings(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64))


class Anemometer:
    """One robot's anemometer: its params, generator and readout clock.

    The clock runs as the gas sensor's (``swarm.sensor.sensor_update``): the first sample starts it,
    and a reading is taken at the first sample at or after each multiple of ``period_s``, with that
    sample's time. The window being averaged, and the clock, carry over from one ``read`` to the
    next, and the draws are made per reading, so the readings do not depend on how the samples
    are split into calls.
    """

    def __init__(self, params: AnemometerParams, rng: np.random.Generator):
        self.params = params
        self.rng = rng
        self._last_t = math.nan  # time of the last sample taken in
        self._next_readout = math.nan  # the next readout instant (NaN before the first sample)
        self._sum = np.zeros(2)  # the true wind summed over the open window
        self._count = 0

    def read(self, t_s: np.ndarray, wind_mps: np.ndarray | None) -> AnemometerReadings:
        """Take in K true samples — times t_s (K,) strictly increasing (also across calls), the
        world's wind wind_mps (K, 2) m/s — and return the readings that fall due. A sample with
        NaN wind (no anemometer data from the world), or ``wind_mps`` None, is not taken in:
        it gives no reading and moves no clock."""
        times = np.asarray(t_s, dtype=float).reshape(-1)
        if wind_mps is None:
            return AnemometerReadings.empty()
        wind = np.asarray(wind_mps, dtype=float)
        if wind.shape != (times.size, 2):
            raise ValueError(f"wind_mps of shape {wind.shape}, expected {(times.size, 2)} for {times.size} times")
        have = ~np.isnan(wind).any(axis=1)
        times, wind = times[have], wind[have]
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(wind))):
            raise ValueError("sample times and winds must be finite (NaN wind: no data)")
        if times.size and (np.any(np.diff(times) <= 0) or times[0] <= self._last_t):
            raise ValueError("sample times must be strictly increasing (also across calls)")
        period = self.params.period_s
        tol = _READOUT_TOLERANCE * period
        if math.isnan(self._next_readout) and times.size:
            self._next_readout = math.ceil((times[0] - tol) / period) * period
        means, out_t, out_n = [], [], []
        for k in range(times.size):
            t = float(times[k])
            self._sum += wind[k]
            self._count += 1
            self._last_t = t
            if t >= self._next_readout - tol:
                means.append(self._sum / self._count)
                out_t.append(t)
                out_n.append(self._count)
                self._sum, self._count = np.zeros(2), 0
                self._next_readout = (math.floor((t + tol) / period) + 1) * period
        if not means:
            return AnemometerReadings.empty()
        speed, direction = self._measure(np.array(means))
        return AnemometerReadings(np.array(out_t), speed, direction, np.array(out_n, dtype=np.int64))

    def _measure(self, mean_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The instrument's speed and direction of each window's mean wind (J, 2)."""
        p = self.params
        eps = self.rng.standard_normal((len(mean_mps), _DRAWS_PER_READING))
        speed = np.hypot(mean_mps[:, 0], mean_mps[:, 1])
        direction = np.arctan2(mean_mps[:, 1], mean_mps[:, 0])
        speed = np.maximum(0.0, speed * (1.0 + p.noise_relative * eps[:, 0]))
        direction = direction + p.direction_noise_rad * eps[:, 1]
        vx = speed * np.cos(direction) + p.noise_mps * eps[:, 2]
        vy = speed * np.sin(direction) + p.noise_mps * eps[:, 3]
        measured = np.hypot(vx, vy)
        return measured, np.where(measured >= p.threshold_mps, np.arctan2(vy, vx), np.nan)


def mean_wind(readings: AnemometerReadings, window_s: float, now_s: float | None = None) -> np.ndarray | None:
    """The mean wind vector (2,) m/s of the readings of the last ``window_s`` seconds before
    ``now_s`` (default: the last reading's time), times in (now_s − window_s, now_s]; a reading
    whose direction is unknown counts as calm (zero vector). None when no reading falls in it."""
    if len(readings) == 0:
        return None
    now = float(readings.times_s[-1]) if now_s is None else float(now_s)
    inside = (readings.times_s > now - window_s) & (readings.times_s <= now)
    if not inside.any():
        return None
    return np.nan_to_num(readings.velocity_mps[inside], nan=0.0).mean(axis=0)


class WindEstimate:
    """Running estimate of the wind from an anemometer's readings: the mean vector of the readings
    of the last ``window_s`` seconds (before the latest reading), and the upwind unit vector.

    ``threshold_mps``: a mean slower than this has no direction (``upwind`` None), as the
    instrument cannot tell the direction of air slower than its starting threshold."""

    def __init__(self, window_s: float, threshold_mps: float = AnemometerParams().threshold_mps):
        if not (math.isfinite(window_s) and window_s > 0):
            raise ValueError(f"WindEstimate.window_s: must be finite and > 0, got {window_s!r}")
        if not (math.isfinite(threshold_mps) and threshold_mps >= 0):
            raise ValueError(f"WindEstimate.threshold_mps: must be finite and >= 0, got {threshold_mps!r}")
        self.window_s = float(window_s)
        self.threshold_mps = float(threshold_mps)
        self._kept: deque[tuple[float, np.ndarray]] = deque()  # (time, velocity, zero when calm)

    def update(self, readings: AnemometerReadings) -> None:
        """Take in new readings (times after those taken before) and forget the ones out of the window."""
        vel = np.nan_to_num(readings.velocity_mps, nan=0.0)
        for t, v in zip(readings.times_s.tolist(), vel):
            self._kept.append((t, v))
        if self._kept:
            latest = self._kept[-1][0]
            while self._kept[0][0] <= latest - self.window_s:
                self._kept.popleft()

    @property
    def readings(self) -> int:
        """How many readings the estimate averages."""
        return len(self._kept)

    @property
    def mean_mps(self) -> np.ndarray | None:
        """(2,) the mean wind vector of the window, m/s; None before any reading."""
        if not self._kept:
            return None
        return np.mean([v for _, v in self._kept], axis=0)

    @property
    def upwind(self) -> np.ndarray | None:
        """(2,) the unit vector pointing into the wind (against the mean flow), "upwind now";
        None before any reading or when the mean is below the threshold."""
        mean = self.mean_mps
        if mean is None:
            return None
        speed = float(np.hypot(mean[0], mean[1]))
        if speed == 0.0 or speed < self.threshold_mps:
            return None
        return -mean / speed
