"""A robot's MOX gas sensor: true concentration in, a slow, noisy, monotone-but-uncalibrated voltage out
at the readout rate (or the true concentration when calibrated)."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

import configs
from swarm.errors import ConfigError, UnknownNameError

SCHEMA_VERSION = 1

# relative tolerance on the readout clock: world times are sums of 0.1 s steps and are not exact
_READOUT_TOLERANCE = 1e-9


SENSOR_FAULTS = ("none", "stuck", "reversed")


@dataclass(frozen=True)
class SensorParams:
    """One sensor's constants (docs/sensor-estimator.md gives the sources).

    Chain: C̃ = max(0, C(1 + noise_relative·ε₁) + noise_background_ppm·ε₂) → target ratio
    r* = (1 + C̃/curve_scale_ppm)^(−curve_exponent) → first-order lag r → Rs = baseline_ohm·(1 + d)·r
    with OU drift d → V = supply_v·load_ohm/(load_ohm + Rs) + noise_output_v·ε₃, read every
    readout_period_s.
    """

    name: str = "tgs2620"
    curve_scale_ppm: float = 4.57
    curve_exponent: float = 0.7155
    baseline_ohm: float = 500.0
    load_ohm: float = 1000.0
    supply_v: float = 5.0
    tau_rise_s: float = 2.96
    tau_decay_s: float = 15.71
    noise_background_ppm: float = 0.2
    noise_relative: float = 0.02
    drift_relative: float = 0.01
    drift_time_s: float = 300.0
    noise_output_v: float = 0.002
    readout_period_s: float = 1.0
    calibrated: bool = False
    # fault injection (reliability): "stuck" reads the clean-air output forever, "reversed"
    # reports the supply minus the output (or −C when calibrated)
    fault: str = "none"

    def __post_init__(self):
        if self.fault not in SENSOR_FAULTS:
            raise ConfigError(
                "<SensorParams>", "fault", f"must be one of {', '.join(SENSOR_FAULTS)}, got {self.fault!r}"
            )
        for spec in _SPECS:
            value = getattr(self, spec.field)
            problem = spec.check(value)
            if problem:
                raise ConfigError("<SensorParams>", spec.key, problem)

    def without_noise(self) -> SensorParams:
        """The same sensor with every noise and drift source switched off (lag and curve kept)."""
        return replace(self, noise_background_ppm=0.0, noise_relative=0.0, drift_relative=0.0, noise_output_v=0.0)

    def clean_air_v(self) -> float:
        """Output voltage in clean air, settled, without drift or noise."""
        return self.supply_v * self.load_ohm / (self.load_ohm + self.baseline_ohm)


@dataclass(frozen=True)
class _Spec:
    key: str  # dotted TOML key
    field: str  # SensorParams field
    kind: str  # "positive" | "nonnegative" | "bool"

    def check(self, value: Any) -> str | None:
        if self.kind == "bool":
            return None if isinstance(value, bool) else f"expected true or false, got {value!r}"
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"expected a number, got {value!r}"
        if not math.isfinite(value):
            return f"must be finite, got {value!r}"
        if self.kind == "positive" and value <= 0:
            return f"must be > 0, got {value!r}"
        if self.kind == "nonnegative" and value < 0:
            return f"must be >= 0, got {value!r}"
        return None


_SPECS = (
    _Spec("curve.scale_ppm", "curve_scale_ppm", "positive"),
    _Spec("curve.exponent", "curve_exponent", "positive"),
    _Spec("circuit.baseline_ohm", "baseline_ohm", "positive"),
    _Spec("circuit.load_ohm", "load_ohm", "positive"),
    _Spec("circuit.supply_v", "supply_v", "positive"),
    _Spec("dynamics.tau_rise_s", "tau_rise_s", "positive"),
    _Spec("dynamics.tau_decay_s", "tau_decay_s", "positive"),
    _Spec("noise.background_ppm", "noise_background_ppm", "nonnegative"),
    _Spec("noise.relative", "noise_relative", "nonnegative"),
    _Spec("noise.drift_relative", "drift_relative", "nonnegative"),
    _Spec("noise.drift_time_s", "drift_time_s", "positive"),
    _Spec("noise.output_v", "noise_output_v", "nonnegative"),
    _Spec("readout.period_s", "readout_period_s", "positive"),
    _Spec("readout.calibrated", "calibrated", "bool"),
)
_SECTIONS = ("curve", "circuit", "dynamics", "noise", "readout")
_TOP_KEYS = {"schema_version", "name", *_SECTIONS}


DEFAULT_SENSOR_TYPE = "tgs2620"


def builtin_sensor_names() -> list[str]:
    """The sensor types shipped with the package (package data ``configs/sensors/*.toml``)."""
    return sorted(p.stem for p in configs.builtin_dir("sensors").glob("*.toml"))


def builtin_sensor_file(name: str = DEFAULT_SENSOR_TYPE) -> Path:
    """The file of the shipped sensor type ``name`` (default the TGS2620-like MOX sensor); an
    UnknownNameError for a name that is not shipped. A user's own sensor file is passed by path."""
    path = configs.builtin_dir("sensors") / f"{name}.toml"
    if not path.is_file():
        raise UnknownNameError("built-in sensor type", name, builtin_sensor_names())
    return path


def load_sensor_params(path: str | Path, baseline_ohm: float | None = None) -> SensorParams:
    """Read one sensor-type file (:func:`builtin_sensor_file`, or a user's own TOML file);
    ``baseline_ohm`` overrides the file's R0 (each robot's sensor has its own). Every key is
    required; unknown keys are errors."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ConfigError(path, "<file>", f"cannot read: {exc.strerror or exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, "<toml>", f"not valid TOML: {exc}") from exc

    for key in data:
        if key not in _TOP_KEYS:
            raise ConfigError(path, key, f"unknown key (allowed: {', '.join(sorted(_TOP_KEYS))})")
    version = data.get("schema_version")
    if version != SCHEMA_VERSION:
        raise ConfigError(path, "schema_version", f"expected {SCHEMA_VERSION}, got {version!r}")
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise ConfigError(path, "name", f"expected a non-empty string, got {name!r}")

    values: dict[str, Any] = {"name": name}
    for section in _SECTIONS:
        table = data.get(section)
        if not isinstance(table, dict):
            raise ConfigError(
                path, section, "missing table" if table is None else f"expected a table, got {type(table).__name__}"
            )
        allowed = {spec.key.split(".", 1)[1] for spec in _SPECS if spec.key.startswith(section + ".")}
        for key in table:
            if key not in allowed:
                raise ConfigError(path, f"{section}.{key}", f"unknown key (allowed: {', '.join(sorted(allowed))})")
    for spec in _SPECS:
        section, key = spec.key.split(".", 1)
        if key not in data[section]:
            raise ConfigError(path, spec.key, "missing")
        value = data[section][key]
        if spec.key == "circuit.baseline_ohm" and baseline_ohm is not None:
            value = baseline_ohm
        problem = spec.check(value)
        if problem:
            raise ConfigError(path, spec.key, problem)
        values[spec.field] = value if spec.kind == "bool" else float(value)
    return SensorParams(**values)


@dataclass(frozen=True)
class SensorState:
    """What the sensor carries from one world step to the next.

    ratio: filtered Rs/R0 (1 in settled clean air); drift: relative OU drift d of Rs;
    time_s: time of the last sample integrated (NaN before the first); next_readout_s: the next
    readout instant (NaN before the first sample).
    """

    ratio: float
    drift: float
    time_s: float
    next_readout_s: float


@dataclass(frozen=True)
class SensorReadings:
    """Readings emitted by one ``sensor_update``: times_s (R,), values (R,) in ``unit``,
    sample_index (R,) int — the index into that call's samples each reading was taken at."""

    times_s: np.ndarray
    values: np.ndarray
    sample_index: np.ndarray
    unit: str

    def __len__(self) -> int:
        return int(self.times_s.shape[0])


def sensor_init(params: SensorParams, rng: np.random.Generator) -> SensorState:
    """A sensor settled in clean air; its drift starts from the drift's stationary distribution."""
    drift = float(params.drift_relative * rng.standard_normal())
    return SensorState(ratio=1.0, drift=drift, time_s=math.nan, next_readout_s=math.nan)


def target_ratio(concentration_ppm: np.ndarray | float, params: SensorParams) -> np.ndarray | float:
    """Static curve Rs/R0 = (1 + C/C_s)^(−β): strictly decreasing, 1 in clean air."""
    return (1.0 + np.asarray(concentration_ppm) / params.curve_scale_ppm) ** (-params.curve_exponent)


def output_v(ratio: np.ndarray | float, drift: np.ndarray | float, params: SensorParams) -> np.ndarray | float:
    """Noise-free voltage across the load resistor for a filtered ratio and a drift."""
    rs_ohm = params.baseline_ohm * (1.0 + np.asarray(drift)) * np.asarray(ratio)
    return params.supply_v * params.load_ohm / (params.load_ohm + rs_ohm)


def sensor_update(
    state: SensorState,
    sample_t_s: np.ndarray,
    concentration_ppm: np.ndarray,
    params: SensorParams,
    rng: np.random.Generator,
) -> tuple[SensorState, SensorReadings]:
    """Advance the sensor over K world samples and emit the readings that fall due.

    sample_t_s: (K,) strictly increasing times in s; concentration_ppm: (K,) true concentration at
    those times. Sample k's concentration is held over (t_{k−1}, t_k] (the first sample ever only
    starts the clock). A reading is taken at the first sample at or after each multiple of
    readout_period_s; its time is that sample's time.

    Randomness: 4 standard normals per sample (input ×2, drift, output) whether used or not, so the
    readings do not depend on how the samples are split into calls.
    """
    times = np.asarray(sample_t_s, dtype=float).reshape(-1)
    conc = np.asarray(concentration_ppm, dtype=float).reshape(-1)
    if times.shape != conc.shape:
        raise ValueError(f"sample_t_s {times.shape} and concentration_ppm {conc.shape} differ in shape")
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(conc))):
        raise ValueError("sample times and concentrations must be finite")
    if np.any(conc < 0):
        raise ValueError("concentration_ppm must be >= 0")
    if times.size and (np.any(np.diff(times) <= 0) or times[0] <= state.time_s):
        raise ValueError("sample times must be strictly increasing (also across calls)")

    period = params.readout_period_s
    tol = _READOUT_TOLERANCE * period
    eps = None if params.calibrated else rng.standard_normal((times.size, 4))

    ratio, drift, last_t, next_readout = state.ratio, state.drift, state.time_s, state.next_readout_s
    if math.isnan(next_readout) and times.size:
        next_readout = math.ceil((times[0] - tol) / period) * period

    out_t: list[float] = []
    out_v: list[float] = []
    out_k: list[int] = []
    for k in range(times.size):
        t, c = float(times[k]), float(conc[k])
        dt = 0.0 if math.isnan(last_t) else t - last_t
        if not params.calibrated and dt > 0.0:
            assert eps is not None  # drawn whenever the sensor is not calibrated
            noisy = max(0.0, c * (1.0 + params.noise_relative * eps[k, 0]) + params.noise_background_ppm * eps[k, 1])
            target = (1.0 + noisy / params.curve_scale_ppm) ** (-params.curve_exponent)
            # exact solution of the first-order lag for a target held over the interval
            tau_s = params.tau_rise_s if target < ratio else params.tau_decay_s
            ratio = target + (ratio - target) * math.exp(-dt / tau_s)
            keep = math.exp(-dt / params.drift_time_s)
            drift = drift * keep + params.drift_relative * math.sqrt(max(0.0, 1.0 - keep * keep)) * eps[k, 2]
        last_t = t
        if t >= next_readout - tol:
            if params.calibrated:
                value = c
            else:
                assert eps is not None
                rs_ohm = params.baseline_ohm * (1.0 + drift) * ratio
                value = (
                    params.supply_v * params.load_ohm / (params.load_ohm + rs_ohm) + params.noise_output_v * eps[k, 3]
                )
            if params.fault == "stuck":
                value = params.supply_v * params.load_ohm / (params.load_ohm + params.baseline_ohm)
            elif params.fault == "reversed":
                value = -value if params.calibrated else params.supply_v - value
            out_t.append(t)
            out_v.append(value)
            out_k.append(k)
            next_readout = (math.floor((t + tol) / period) + 1) * period

    new_state = SensorState(ratio=ratio, drift=drift, time_s=last_t, next_readout_s=next_readout)
    readings = SensorReadings(
        times_s=np.array(out_t, dtype=float),
        values=np.array(out_v, dtype=float),
        sample_index=np.array(out_k, dtype=np.int64),
        unit="ppm" if params.calibrated else "V",
    )
    return new_state, readings


class MoxSensor:
    """Convenience holder of one sensor's params, state and generator around ``sensor_update``."""

    def __init__(self, params: SensorParams, rng: np.random.Generator):
        self.params = params
        self.rng = rng
        self.state = sensor_init(params, rng)

    def feed(self, sample_t_s: np.ndarray, concentration_ppm: np.ndarray) -> SensorReadings:
        self.state, readings = sensor_update(self.state, sample_t_s, concentration_ppm, self.params, self.rng)
        return readings
