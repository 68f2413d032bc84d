"""A mission's configuration: the frozen ``MissionConfig``, its ``--set`` dotted-key overrides, and
the one set of mission flags every command-line tool shares (``gsl-run``, ``gsl-bench``'s base,
``swarm-up`` and each swarm role), so a mission means the same thing wherever it is started."""

from __future__ import annotations

import argparse
import json
import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields, is_dataclass, replace
from pathlib import Path

from knowledge.build import WindPrior
from knowledge.plume_models import DEFAULT_PLUME_MODEL, PLUME_MODELS
from swarm.errors import ConfigError
from swarm.linkloss import link_robot_ids, parse_burst, parse_links, parse_partitions
from swarm.methods import method_names
from swarm.params import RobotParams
from swarm.sensor import builtin_sensor_file
from swarm.wire import BELIEF_CODECS, DEFAULT_BELIEF_CODEC, LinkLossSpec
from world.maps import builtin_map_names

SENSOR_SETTINGS = ("uncalibrated", "calibrated")
FAULT_KINDS = ("stuck", "reversed", "poison")
MISSION_SCHEMA_VERSION = 1
DEFAULT_SENSOR_FILE = builtin_sensor_file()


@dataclass(frozen=True)
class TruthParams:
    """How the simulated truth departs from its map file, for model-mismatch studies (the robots'
    model is built from ``model_map`` and never sees these). The defaults are the map as written.

    eddy_viscosity_m2ps: the LBM's eddy viscosity for the truth's wind (world.wind.WindParams; the
        robots' model keeps the solver's default): the truth's wind from a differently set solver.
    inflow_speed_amplitude, inflow_speed_period_s: the inflow speed varies as
        1 + A·sin(2πt/period) (world.physics.InflowVariation); 0 = steady.
    inflow_swing_deg, inflow_swing_period_s: the wind's direction swings by ±swing·sin(2πt/period).
    """

    eddy_viscosity_m2ps: float = 0.03
    inflow_speed_amplitude: float = 0.0
    inflow_speed_period_s: float = 240.0
    inflow_swing_deg: float = 0.0
    inflow_swing_period_s: float = 600.0

    def __post_init__(self):
        if not (math.isfinite(self.eddy_viscosity_m2ps) and self.eddy_viscosity_m2ps > 0):
            raise ValueError(f"eddy_viscosity_m2ps must be positive, got {self.eddy_viscosity_m2ps}")
        if not 0.0 <= self.inflow_speed_amplitude < 1.0:
            raise ValueError(f"inflow_speed_amplitude must be in [0, 1), got {self.inflow_speed_amplitude}")
        if not abs(self.inflow_swing_deg) <= 90.0:
            raise ValueError(f"inflow_swing_deg must be in [-90, 90], got {self.inflow_swing_deg}")
        for name in ("inflow_speed_period_s", "inflow_swing_period_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive, got {value}")

    @property
    def as_written(self) -> bool:
        """True when the truth is its map file's (no departure)."""
        return self == TruthParams()


DRIVER_GAS_UNITS = ("V", "ohm")  # what a simulated driver reports (ppm comes only from a calibrated sensor)


@dataclass(frozen=True)
class DriverParams:
    """The simulated driver's body and link (``swarm-driver --sim``, tools/sim_driver.py): how its
    clock, odometry, gas readings and safety watchdog behave. No other runtime reads these; the
    defaults change nothing for the batch and lockstep swarm runs.

    Where each default comes from (a Khepera IV / TurtleBot-class robot; "assumption" marks a value
    we chose, not one read off a data sheet):

    realtime_factor: simulated seconds per wall second (1.0 = real time). The sim driver follows
        the world's clock anyway; this only carries its time between two clocks.
    odom_period_s: how often the body is integrated and odometry published, s (assumption: 10 Hz,
        a usual rate of a mobile base's odometry topic, and the world's 0.1 s gas step).
    sample_period_s: how often the driver asks the world for the gas at its body, s; the MOX model
        integrates these samples as it integrates the world's 0.1 s gas steps in simulation.
    gas_unit: what the driver reports of an uncalibrated sensor: "V" (the voltage across the load
        resistor, what an ADC on the sensor board reads) or "ohm" (the sensing resistance Rs).
    latency_s, jitter_s: mean and standard deviation of the delay from a reading's time to its
        publication, s (ADC, driver loop and Wi-Fi; assumption: 50 ± 20 ms). Never negative, and
        never reordering: a reading goes out no earlier than the one before it.
    drop_probability: the chance that a reading is lost by the driver (assumption: 2 %).
    odom_scale_sigma: relative error of the wheel odometry's distance, drawn once per robot (wheel
        radius and tyre wear; assumption: 1 %, a differential drive whose wheels were calibrated).
    odom_heading_drift_radpm: the heading's random walk, rad per √m driven (wheel-base error and
        slip; assumption: 0.01 rad/√m, about 0.6° after a metre).
    odom_noise_m: the position noise of each odometry step in which the body moved, m (encoder
        quantisation; assumption: 2 mm).
    cmd_timeout_s: the safety watchdog, wall s: the body stops when no ``drive`` came for this long
        (assumption: 1 s, five of the robot's 0.2 s control periods; ROS base drivers' velocity
        timeouts are of this order).
    """

    realtime_factor: float = 1.0
    odom_period_s: float = 0.1
    sample_period_s: float = 0.1
    gas_unit: str = "V"
    latency_s: float = 0.05
    jitter_s: float = 0.02
    drop_probability: float = 0.02
    odom_scale_sigma: float = 0.01
    odom_heading_drift_radpm: float = 0.01
    odom_noise_m: float = 0.002
    cmd_timeout_s: float = 1.0

    def __post_init__(self):
        # the key alone: the mission's overrides (apply_overrides) prefix it with "driver."
        if self.gas_unit not in DRIVER_GAS_UNITS:
            raise ConfigError(
                "<mission>", "gas_unit", f"must be one of {', '.join(DRIVER_GAS_UNITS)}, got {self.gas_unit!r}"
            )
        for key in ("realtime_factor", "odom_period_s", "sample_period_s", "cmd_timeout_s"):
            _check_number(key, getattr(self, key), lambda v: v > 0, "a positive, finite number")
        for key in ("latency_s", "jitter_s", "odom_scale_sigma", "odom_heading_drift_radpm", "odom_noise_m"):
            _check_number(key, getattr(self, key), lambda v: v >= 0, "a finite number >= 0")
        _check_number("drop_probability", self.drop_probability, lambda v: 0 <= v < 1, "a probability in [0, 1)")


def _check_number(key: str, value: object, ok: Callable[[float], bool], what: str) -> None:
    """A ConfigError naming ``key`` unless ``value`` is a finite real number (not a bool) that ``ok`` accepts."""
    if (
        isinstance(value, bool)
        or not isinstance(value, numbers.Real)
        or not math.isfinite(value)
        or not ok(float(value))
    ):
        raise ConfigError("<mission>", key, f"must be {what}, got {value!r}")


@dataclass(frozen=True)
class MissionConfig:
    """One mission: map, team, method, sensors, seed and the runtime's settings."""

    map: str = "wind_tunnel"
    robots: int = 3
    method: str = "belief-sharing"
    sensors: str = "uncalibrated"
    seed: int = 0
    control_period_s: float = 0.2
    max_time_s: float = 900.0
    belief_cell_m: float = 0.2
    plume: str = DEFAULT_PLUME_MODEL  # the estimator's plume model (knowledge.plume_models registry)
    # the map the robots believe (obstacles, openings, inlet speeds, an imported wind): a built-in
    # name or a .toml path; "" = the truth's ``map`` (the robots' model then matches the world's)
    model_map: str = ""
    link_loss: float = 0.0
    link_links: str = ""  # per-link losses, "0->2=0.5,*->1=0.2"
    link_partition: str = ""  # robots cut off for a while, "1@60-120" (simulated seconds)
    link_burst: str = ""  # Gilbert–Elliott bursts, "p_enter,p_leave[,loss_bad]"
    link_range_m: float = 0.0  # a radio of this range (swarm.radio); 0 = every robot hears every other
    link_wall_factor: float = 1.0  # the range is multiplied by this for every wall between two robots
    belief_codec: str = DEFAULT_BELIEF_CODEC
    faults: str = ""  # faulty robots, "1:stuck", "0:reversed,3:poison" (reliability)
    sensor_file: str = str(DEFAULT_SENSOR_FILE)
    robot: RobotParams = field(default_factory=RobotParams)
    # what the robots' model is unsure of about the airflow: an ensemble of plume models over the
    # map's boundary conditions (knowledge.build.WindPrior; empty = the map's single model)
    model: WindPrior = field(default_factory=lambda: WindPrior())
    # how the truth departs from what a map file says (model-mismatch studies); the robots never see it
    truth: TruthParams = field(default_factory=lambda: TruthParams())
    # the simulated driver's body and link (swarm-driver --sim); no other runtime reads it
    driver: DriverParams = field(default_factory=lambda: DriverParams())

    def __post_init__(self):
        def bad(key, problem):
            return ConfigError("<mission>", key, problem)

        for f in fields(self):  # frozen dataclasses do not check their annotations; --set and files do (_coerce)
            value, expected = getattr(self, f.name), _FIELD_TYPES.get(f.type)
            if expected is not None and (isinstance(value, bool) or not isinstance(value, expected[0])):
                raise bad(f.name, f"expects {expected[1]}, got {value!r}")
        for key, allowed in (
            ("method", method_names()),
            ("sensors", SENSOR_SETTINGS),
            ("plume", PLUME_MODELS),
            ("belief_codec", BELIEF_CODECS),
        ):
            if getattr(self, key) not in allowed:
                raise bad(key, f"must be one of {', '.join(allowed)}, got {getattr(self, key)!r}")
        if self.robots < 1:
            raise bad("robots", f"must be >= 1, got {self.robots}")
        if self.seed < 0:
            raise bad("seed", f"must be >= 0 (a numpy SeedSequence seed), got {self.seed}")
        for key in ("control_period_s", "max_time_s", "belief_cell_m"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise bad(key, f"must be a positive, finite number, got {value}")
        if not 0.0 <= self.link_loss <= 1.0:
            raise bad("link_loss", f"must be a probability in [0, 1], got {self.link_loss}")
        if not (math.isfinite(self.link_range_m) and self.link_range_m >= 0):
            raise bad("link_range_m", f"must be a radio range in m (0: unlimited), got {self.link_range_m}")
        if not 0.0 <= self.link_wall_factor <= 1.0:
            raise bad("link_wall_factor", f"must be in [0, 1] (1: walls do not matter), got {self.link_wall_factor}")
        if self.link_range_m > 0 and self.robot.belief_delta:
            raise bad(
                "link_range_m",
                "a radio of limited range relays beliefs verbatim, and a relayed delta's reference is the "
                "origin's, which the relay's receivers may lack: turn robot.belief_delta off",
            )
        parsed = {}
        for key, parse in (
            ("link_links", parse_links),
            ("link_partition", parse_partitions),
            ("link_burst", parse_burst),
            ("faults", parse_faults),
        ):
            try:
                parsed[key] = parse(getattr(self, key))
            except ValueError as exc:
                raise bad(key, str(exc)) from None
        # every robot id a specification names must be one of the team (the * wildcard stays allowed)
        team = f"the team's ids are 0..{self.robots - 1}"
        for link in parsed["link_links"]:
            outside = sorted(r for r in link_robot_ids(link) if r >= self.robots)
            if outside:
                raise bad("link_links", f"link {link!r} names robot {outside[0]}; {team}")
        for part in parsed["link_partition"]:
            outside = sorted(r for r in part.robots if r >= self.robots)
            if outside:
                raise bad("link_partition", f"partition {part.robots} names robot {outside[0]}; {team}")
        if any(not 0 <= r < self.robots for r in parsed["faults"]):
            raise bad("faults", f"robot ids must be in [0, {self.robots - 1}], got {sorted(parsed['faults'])}")
        # the specifications stay strings in the config (the record, the mission file); they are
        # parsed once, here, and every user takes the typed values: fault_map() and link_spec()
        object.__setattr__(self, "_faults", parsed["faults"])
        try:
            link_spec = LinkLossSpec(
                self.link_loss,
                parsed["link_links"],
                parsed["link_partition"],
                parsed["link_burst"],
                range_m=self.link_range_m or None,
                wall_factor=self.link_wall_factor,
            )
        except ValueError as exc:
            raise bad("link_links", str(exc)) from None
        object.__setattr__(self, "_link_spec", link_spec)

    @property
    def believed_map(self) -> str:
        """The map the robots' model is built from: ``model_map``, or the truth's ``map``."""
        return self.model_map or self.map

    def fault_map(self) -> dict[int, str]:
        """{robot id: fault} from ``faults``; faults are stuck, reversed (sensor) and poison (belief)."""
        return dict(self._faults)

    def link_spec(self) -> LinkLossSpec:
        """The loss every receiver applies (swarm.linkloss)."""
        return self._link_spec

    def to_dict(self) -> dict:
        """The whole mission as plain JSON values, with the schema version (``from_dict`` inverts it)."""
        return {"schema_version": MISSION_SCHEMA_VERSION, **asdict(self)}

    @classmethod
    def from_dict(cls, data: dict, source: str = "<mission>") -> MissionConfig:
        """The mission ``to_dict`` wrote; unknown keys and another schema version are errors."""
        data = dict(data)
        version = data.pop("schema_version", None)
        if version != MISSION_SCHEMA_VERSION:
            raise ConfigError(source, "schema_version", f"is {version!r}; this build reads {MISSION_SCHEMA_VERSION}")
        flat = _flatten(data)
        for key in OWNED_ELSEWHERE.keys() & flat.keys():
            # an older file: nothing to apply at the value it was written with; any other is an error below
            if flat[key] == _OWNED_AS_WRITTEN[key]:
                del flat[key]
        hints = {f.name: f"the mission's {f.name}" for f in fields(cls)}
        return apply_overrides(MissionConfig(), flat, source=source, axes_allowed=True, flags=hints)


# the annotation (a string: this module has ``from __future__ import annotations``) → (types, words)
_FIELD_TYPES = {
    "int": (numbers.Integral, "an integer"),
    "float": (numbers.Real, "a number"),
    "str": (str, "a string"),
}


def parse_faults(text: str) -> dict[int, str]:
    """``"1:stuck,0:poison"`` → ``{1: "stuck", 0: "poison"}``; stuck and reversed are sensor faults,
    poison a belief fault (docs/reliability.md)."""
    out = {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        rid, _, kind = item.partition(":")
        if not rid.isdigit() or kind not in FAULT_KINDS:
            raise ValueError(f"fault {item!r} must look like 1:stuck (kinds: {', '.join(FAULT_KINDS)})")
        if int(rid) in out:
            raise ValueError(f"robot {int(rid)} is given two faults ({out[int(rid)]}, {kind})")
        out[int(rid)] = kind
    return out


# --------------------------------------------------------------------------------------- presets
# named bundles of overrides, applied before --set. "paper" pins every setting of the paper's
# algorithm (seed paper §3; the values it leaves open are the ones docs/robot-core.md tuned for it):
# raw readings ranked with the plain EDF, every reading independent, the product of experts, the
# allocation of §3.3, and the entropy-or-iteration-count stop — whatever the defaults become
_ENSEMBLE_WALLS: dict[str, object] = {
    "model.inlet_shifts_m": [-1.0, -0.5, 0.5, 1.0],
    "model.inlet_speed_factors": [0.6, 1.5],
    "model.inlet_wall_fractions": [0.2, 0.5, 0.8],
    "model.nominal_weight": 0.5,
    "robot.wind.on": True,
}
_ENSEMBLE_REGION: dict[str, object] = {**_ENSEMBLE_WALLS, "robot.wind.region_m": 0.3, "robot.wind.region_net": True}
PRESETS: dict[str, dict[str, object]] = {
    "default": {},
    "paper": {
        "robot.response.mode": "none",
        "robot.estimator.rank_ties": "max",
        "robot.estimator.rank_tolerance": 0.0,
        "robot.estimator.sigma_m2": 0.25,
        "robot.estimator.sigma_e2": 0.25,
        "robot.estimator.lag_aware": False,
        "robot.estimator.temper": "none",
        "robot.fusion.mode": "poe",
        "robot.allocation.epsilon": 0.1,
        "robot.allocation.alpha": 1.5,
        "robot.stop_rule": "entropy",
        "robot.entropy_threshold_nats": 1.0,
        "robot.min_iterations": 5,
        "robot.max_iterations": 30,
        "robot.min_leg_m": 0.0,
        "robot.recovery": False,  # a lost belief costs share_timeout_s
    },
    # the robots unsure of the airflow (docs/mismatch.md): an ensemble of 7 plume models over the
    # inlets' place (±0.5, ±1 m along the wall) and speed (×0.6, ×1.5), chosen on the dev kinds
    "ensemble": {
        "model.inlet_shifts_m": [-1.0, -0.5, 0.5, 1.0],
        "model.inlet_speed_factors": [0.6, 1.5],
        "model.nominal_weight": 0.5,
    },
    # the ensemble, and an anemometer on every robot that weighs its models by the wind they
    # predict (swarm/wind_weighting.py, docs/mismatch.md §6)
    "ensemble-wind": {
        "model.inlet_shifts_m": [-1.0, -0.5, 0.5, 1.0],
        "model.inlet_speed_factors": [0.6, 1.5],
        "model.nominal_weight": 0.5,
        "robot.wind.on": True,
    },
    # ensemble-wind, and each inlet put on every other wall at 0.2, 0.5 and 0.8 of its length (the
    # model unsure which wall a supply is on; docs/mismatch.md §7)
    "ensemble-walls": _ENSEMBLE_WALLS,
    # ensemble-walls, and the credible region drawn from the belief spread by σ = 0.3 m × the
    # robot's relative wind error less the instrument's noise (swarm.wind_weighting.region_sigma_m;
    # chosen on the dev kinds and seeds by benchmarks/sweep_region.py, docs/mismatch.md §8): the same
    # missions, an honester region
    "ensemble-region": _ENSEMBLE_REGION,
    # ensemble-region, and the upwind probe: a team whose belief converges on a cell first sends a
    # robot 1 m upwind of it (RobotParams.probe_upwind_m; measured on the dev kinds and seeds,
    # docs/mismatch.md §10)
    "ensemble-probe": {**_ENSEMBLE_REGION, "robot.probe_upwind_m": 1.0},
}


def preset_overrides(name: str) -> dict[str, object]:
    """The overrides of preset ``name`` (a ConfigError names the known ones)."""
    if name not in PRESETS:
        raise ConfigError("--preset", name, f"unknown preset; known: {', '.join(PRESETS)}")
    return dict(PRESETS[name])


# ------------------------------------------------------------------------------------- overrides
# the design's axes: a trial's identity (a bench row's key, a record's header), so each tool sets
# them with its own flag, never with --set, or rows and records would lie about what they are
AXIS_KEYS = ("map", "seed", "method", "sensors", "robots", "plume")

# mission key → the flag that sets it in the tools of add_mission_arguments (gsl-run, swarm-up,
# the swarm roles); the hint a refused --set key gives. gsl-bench passes its own (tools/bench.py).
MISSION_FLAGS: dict[str, str] = {
    "map": "--map",
    "robots": "--robots",
    "method": "--method",
    "sensors": "--sensors",
    "seed": "--seed",
    "plume": "--plume",
    "max_time_s": "--max-time-s",
    "belief_codec": "--codec",
    "link_loss": "--link-loss",
    "link_links": "--links",
    "link_partition": "--partition",
    "link_burst": "--burst",
    "link_range_m": "--radio-range-m",
    "link_wall_factor": "--radio-wall-factor",
    "faults": "--faults",
    "sensor_file": "--sensor-file",
    "model_map": "--model-map",
}

# keys of the robot's parameters that the build sets from elsewhere (tools/mission/build.py
# build_robot replaces them): a --set of one would be accepted, written into the record and then
# overridden. key → (the mission key that owns it, or None for a fixed value; where it comes from).
# Checked by name before the dataclass walk, so the message stays right once a field is removed.
OWNED_ELSEWHERE: dict[str, tuple[str | None, str]] = {
    "robot.method": ("method", "the mission's method"),
    "robot.belief_codec": ("belief_codec", "the mission's belief codec"),
    "robot.radius_m": (None, "the robot body of the world physics (world/physics.py world_params)"),
    "robot.poison_xy": ("faults", "the trial's true source for a robot given the poison fault"),
    "robot.poison_radius_m": (None, "the poison fault (swarm/robot.py BeliefPoison.radius_m)"),
}
# what mission files written while these were fields of RobotParams hold for them: the defaults,
# which the build replaced (or, for the poison radius, never varied)
_OWNED_AS_WRITTEN = {
    "robot.method": "belief-sharing",
    "robot.belief_codec": DEFAULT_BELIEF_CODEC,
    "robot.radius_m": 0.07,
    "robot.poison_xy": None,
    "robot.poison_radius_m": 0.5,
}


def _owner_hint(owner: str | None, flags: Mapping[str, str]) -> str:
    if owner is None:
        return "it is fixed (docs/settings.md)"
    return f"use {flags[owner]}" if owner in flags else f"use --set {owner}"


def parse_value(text: str) -> object:
    """JSON where it parses (``true``, ``2.0``, ``null``, ``[1, 2]``), else the text itself."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_set(items: list[str]) -> dict[str, object]:
    """``["robot.allocation.alpha=2.0", ...]`` → ``{"robot.allocation.alpha": 2.0, ...}``."""
    overrides: dict[str, object] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError("--set", item, "expected key=value")
        overrides[key] = parse_value(text.strip())
    return overrides


def _coerce(value: object, current: object, key: str, source: str) -> object:
    """Check a value against the type of the default it replaces (frozen dataclasses do not)."""
    if current is None or value is None:
        return value
    if isinstance(current, bool):
        if not isinstance(value, bool):
            raise ConfigError(source, key, f"expects true or false, got {value!r}")
        return value
    if isinstance(current, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, key, f"expects an integer, got {value!r}")
        return value
    if isinstance(current, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(source, key, f"expects a number, got {value!r}")
        return float(value)
    if isinstance(current, str):
        if isinstance(value, (dict, list)):
            raise ConfigError(source, key, f"expects a string, got {value!r}")
        return value if isinstance(value, str) else json.dumps(value)
    if isinstance(current, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(source, key, f"expects a list, got {value!r}")
        return tuple(value)
    return value


@dataclass(frozen=True)
class _Leaf:
    value: object


def _apply(obj, tree: dict, prefix: str, source: str):
    known = {f.name for f in fields(obj)}
    changes = {}
    for name, sub in tree.items():
        key = f"{prefix}{name}"
        if name not in known:
            raise ConfigError(source, key, f"unknown key; known here: {', '.join(sorted(known))}")
        current = getattr(obj, name)
        if isinstance(sub, dict):
            if not is_dataclass(current):
                raise ConfigError(source, key, "is a value, not a group of parameters")
            changes[name] = _apply(current, sub, f"{key}.", source)
        elif is_dataclass(current):
            raise ConfigError(source, key, f"is a group of parameters; set one of {key}.<field>")
        else:
            changes[name] = _coerce(sub.value, current, key, source)
    try:
        return replace(obj, **changes)
    except ConfigError as exc:
        raise ConfigError(source, f"{prefix}{exc.key}", exc.problem) from None
    except (ValueError, TypeError) as exc:
        keys = ", ".join(f"{prefix}{name}" for name in tree if not isinstance(tree[name], dict))
        raise ConfigError(source, keys or prefix.rstrip("."), str(exc)) from None


def _flatten(tree: dict, prefix: str = "") -> dict[str, object]:
    out: dict[str, object] = {}
    for name, value in tree.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{name}."))
        else:
            out[f"{prefix}{name}"] = value
    return out


def apply_overrides(
    config: MissionConfig,
    overrides: dict[str, object] | tuple,
    source: str = "--set",
    axes_allowed: bool = False,
    flags: Mapping[str, str] = MISSION_FLAGS,
) -> MissionConfig:
    """Apply dotted-key overrides (``robot.estimator.lag_aware``) to a config; every change at one
    level is made in one ``replace`` so validators that relate two fields see both new values.
    A design axis (unless ``axes_allowed``, as a mission file is) and a key the build sets from
    elsewhere are errors whose hint names the owner's flag in ``flags``, the calling tool's table."""
    tree: dict = {}
    for key, value in dict(overrides).items():
        if key in AXIS_KEYS and not axes_allowed:
            raise ConfigError(source, key, f"is a design axis; {_owner_hint(key, flags)}")
        if key in OWNED_ELSEWHERE:
            owner, origin = OWNED_ELSEWHERE[key]
            raise ConfigError(source, key, f"is set by the build from {origin}; {_owner_hint(owner, flags)}")
        parts = key.split(".")
        if any(not p for p in parts):
            raise ConfigError(source, key, "empty path component")
        node = tree
        for i, part in enumerate(parts[:-1]):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(source, ".".join(parts[: i + 1]), "set both as a value and as a group")
            node = child
        if isinstance(node.get(parts[-1]), dict):
            raise ConfigError(source, key, "set both as a value and as a group")
        node[parts[-1]] = _Leaf(value)
    return _apply(config, tree, "", source)


# ----------------------------------------------------------------------------------- mission flags
def add_mission_arguments(parser: argparse.ArgumentParser) -> None:
    """The mission flags every tool takes (each process of a swarm run must get the same values)."""
    d = MissionConfig()
    g = parser.add_argument_group("mission (every process of a run must get the same values)")
    g.add_argument("--map", default=d.map, help=f"built-in map ({', '.join(builtin_map_names())}) or a .toml path")
    g.add_argument(
        "--model-map",
        default=d.model_map,
        help="the map the robots believe (built-in name or .toml path; default: the truth's --map)",
    )
    g.add_argument("--robots", type=int, default=d.robots, help="team size M")
    g.add_argument(
        "--method", choices=method_names(), default=d.method, help="the robots' search method (swarm/methods)"
    )
    g.add_argument(
        "--sensors",
        choices=SENSOR_SETTINGS,
        default=d.sensors,
        help="calibrated: the sensor returns the true concentration",
    )
    g.add_argument("--seed", type=int, default=d.seed, help="the trial's seed (numpy SeedSequence, >= 0)")
    g.add_argument("--plume", default=d.plume, help=f"the estimator's plume model: {' or '.join(PLUME_MODELS)}")
    g.add_argument("--max-time-s", type=float, default=d.max_time_s, help="mission time limit (simulated s)")
    g.add_argument("--codec", choices=BELIEF_CODECS, default=d.belief_codec, help="belief encoding on the wire")
    g.add_argument("--link-loss", type=float, default=d.link_loss, help="loss probability of every directed link")
    g.add_argument("--links", default=d.link_links, help="per-link loss, e.g. '0->2=0.5,*->1=0.2'")
    g.add_argument(
        "--partition", default=d.link_partition, help="robots cut off for a while, e.g. '1@60-120' (simulated s)"
    )
    g.add_argument("--burst", default=d.link_burst, help="Gilbert–Elliott bursts: 'p_enter,p_leave[,loss_bad]'")
    g.add_argument(
        "--radio-range-m",
        type=float,
        default=d.link_range_m,
        help="robots hear each other only this close (m; 0: everywhere); shares go on by relays (swarm.radio)",
    )
    g.add_argument(
        "--radio-wall-factor",
        type=float,
        default=d.link_wall_factor,
        help="the radio range is multiplied by this for every wall between two robots (0..1)",
    )
    g.add_argument(
        "--faults", default=d.faults, help="faulty robots for reliability runs, e.g. '1:stuck' or '0:poison'"
    )
    g.add_argument("--sensor-file", default=d.sensor_file, help="sensor type (TOML; built-in: configs/sensors/)")
    g.add_argument(
        "--preset",
        choices=tuple(PRESETS),
        default="default",
        help="a named set of overrides applied before --set: 'paper' is the paper's algorithm exactly",
    )
    g.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override any mission key, e.g. robot.entropy_threshold_nats=0.5 (repeatable)",
    )
    g.add_argument(
        "--mission",
        default=None,
        metavar="FILE",
        help="the whole mission from a JSON file (swarm-up writes one for its children); "
        "no other mission flag may be given with it",
    )
    g.add_argument(
        "--cache-dir", default=None, help="wind/plume cache (default $GSL_SWARM_CACHE or ~/.cache/gsl-swarm)"
    )


def add_role_arguments(parser: argparse.ArgumentParser) -> None:
    """The mission flags plus what every process of a swarm run shares besides (swarm roles, recorder)."""
    add_mission_arguments(parser)
    g = parser.add_argument_group("run")
    g.add_argument("--prefix", default="", help="run prefix of every key (<prefix>/gsl/...)")
    g.add_argument("--log-level", default="INFO", help="log level on stderr (DEBUG, INFO, WARNING, ERROR)")


# argparse destination → mission key, for every flag of MISSION_FLAGS
_FLAG_KEYS = {flag.removeprefix("--").replace("-", "_"): key for key, flag in MISSION_FLAGS.items()}


def mission_from_args(args: argparse.Namespace) -> MissionConfig:
    """The mission the flags (or ``--mission FILE``) describe; a bad value raises ConfigError
    naming the flag and the mission key."""
    defaults = MissionConfig()
    if args.mission:
        given = (
            [
                f"--{flag.replace('_', '-')}"
                for flag, key in _FLAG_KEYS.items()
                if getattr(args, flag) != getattr(defaults, key)
            ]
            + (["--set"] if args.set else [])
            + (["--preset"] if args.preset != "default" else [])
        )
        if given:
            raise ConfigError(args.mission, "--mission", f"comes with {', '.join(given)}; give one or the other")
        return read_mission(args.mission)
    try:
        config = MissionConfig(**{key: getattr(args, flag) for flag, key in _FLAG_KEYS.items()})
    except ConfigError as exc:
        raise ConfigError(MISSION_FLAGS.get(exc.key, exc.path), exc.key, exc.problem) from None
    overrides = {**preset_overrides(args.preset), **parse_set(args.set)}
    for key in overrides.keys() & (MISSION_FLAGS.keys() - set(AXIS_KEYS)):
        if getattr(config, key) != getattr(defaults, key):  # the flag was given: one of the two would be lost
            raise ConfigError("--set", key, f"is given with {MISSION_FLAGS[key]} too; give one or the other")
    return apply_overrides(config, overrides) if overrides else config


def read_mission(path: str | Path) -> MissionConfig:
    """The mission of a JSON file that ``write_mission`` wrote (or a user, in the same form)."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(path, "<file>", f"cannot read a mission ({exc})") from None
    if not isinstance(data, dict):
        raise ConfigError(path, "<file>", "a mission file holds one JSON object")
    return MissionConfig.from_dict(data, source=str(path))


def write_mission(config: MissionConfig, path: str | Path) -> Path:
    """Write the mission as JSON for the processes of a run to read (``--mission FILE``)."""
    path = Path(path)
    path.write_text(json.dumps(config.to_dict(), indent=2) + "\n")
    return path
