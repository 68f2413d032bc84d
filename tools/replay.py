"""gsl-replay: re-run the robots' estimators offline, from a table of logged readings or from an
MCAP recording of a swarm mission (docs/replay.md).

``--readings FILE.csv``: a table with the columns ``t_s, robot, x_m, y_m, value`` (and optionally
``wind_u_mps, wind_v_mps``). Each robot's readings go, in time order, into its own rank-based
estimator — the classes the robots use (swarm/estimator.py, the response inversion of
swarm/response.py, the plume table of the mission's knowledge, tools/mission/build.py) — and the
local beliefs are fused as the robots fuse them (swarm/fusion.py; Measurement Aggregation pools
the readings instead). Ranks only: no calibration.

``--mcap FILE.mcap``: a recording of ``swarm-record``. Every robot's node machine and core
(swarm/node/machine.py, swarm/robot.py and its method) runs again on the inputs it had in the
mission — the world's clocks with their readings, its peers' messages delivered per tick by the
lockstep rules, the recovery replies served from the peers' recorded publications — and each
belief it publishes is compared with the recorded one, bit for bit.

Both write, in ``--out``: ``beliefs.npz`` (the beliefs over time), ``replay.json`` (the summary:
the declared source, its credible region) and ``replay.png`` (the mission figure).
"""

from __future__ import annotations

import csv
import json
import math
import sys
from collections import defaultdict
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from knowledge.build import Knowledge
from swarm import fusion, lockstep
from swarm.errors import GslError
from swarm.estimator import EnsembleEstimator, RankEstimator
from swarm.grids import BeliefGrid, PredictionTable
from swarm.linkloss import ReceiverLinks, receiver_rng
from swarm.methods.base import CREDIBLE_MASS
from swarm.node.machine import (
    AliveChange,
    ClockSample,
    LinkLossSample,
    NodeTimeouts,
    PeerSample,
    Publish,
    PublishCommand,
    Query,
    Recover,
    Recovered,
    ResultSeen,
    RobotMachine,
    Start,
)
from swarm.params import RobotParams
from swarm.recovery import History
from swarm.response import ResponseInverter, ResponseParams, SensorType
from swarm.sensor import SensorParams, load_sensor_params
from swarm.wind_weighting import WindWeighting
from swarm.wire import BeliefMessage, Keys, ProtocolError, Wire, peek_fields
from tools.cli import ArgumentParser, show_progress_logs
from tools.mission import (
    MissionConfig,
    add_mission_arguments,
    build_robot,
    mission_from_args,
    mission_knowledge,
    mission_walls,
    mission_wire,
)
from tools.mission.config import MISSION_SCHEMA_VERSION
from world.maps import MapSpec

READING_COLUMNS = ("t_s", "robot", "x_m", "y_m", "value")
WIND_COLUMNS = ("wind_u_mps", "wind_v_mps")
# what the table's value is: the sensor board's output voltage (rises with gas), the MOX
# resistance (falls with gas, the sensor type's curve), or any other quantity that rises or falls
VALUE_KINDS = ("voltage", "resistance", "rising", "falling")
TABLE_METHODS = ("belief-sharing", "measurement-aggregation")
MCAP_MAGIC = b"\x89MCAP0\r\n"
FILES = ("beliefs.npz", "replay.json", "replay.png")


class ReplayError(GslError, ValueError):
    """A replay input that cannot be used: names the file, where in it (a column, a line, a key)
    and what is wrong."""

    def __init__(self, path: str | Path, where: str, problem: str):
        self.path, self.where, self.problem = str(path), where, problem
        super().__init__(f"{self.path}: {where}: {problem}")


# ------------------------------------------------------------------------------- the outcome
@dataclass
class Outcome:
    """What a replay found, in the world frame (the simulation's: the map's lower-left corner at
    (0, 0)); the summary converts to the map's own frame."""

    kind: str  # "table" or "mcap"
    source_file: Path
    config: MissionConfig
    spec: MapSpec
    grid: BeliefGrid
    robot_ids: list[int]
    readings: dict[int, np.ndarray]  # per robot (n, 4): t_s, x_m, y_m, value
    local: dict[int, np.ndarray]  # per robot its last local log belief (N_e,)
    fused: np.ndarray  # the final fused log belief (N_e,)
    times_s: np.ndarray  # (S,) the snapshots' times
    local_over_time: np.ndarray  # (S, M, N_e)
    fused_over_time: np.ndarray  # (S, N_e)
    estimate_xy: np.ndarray  # (2,) world frame
    declared: bool
    true_source_xy: np.ndarray | None = None  # world frame
    extra: dict = field(default_factory=dict)

    def credible(self) -> np.ndarray:
        return fusion.credible_region(self.fused, CREDIBLE_MASS)

    def summary(self, files: dict[str, str]) -> dict:
        spec, grid = self.spec, self.grid
        cells = self.credible()
        out: dict = {
            "replay": self.kind,
            "input": str(self.source_file),
            "map": self.config.map,
            "method": self.config.method,
            "robots": self.robot_ids,
            "readings": {str(r): int(len(self.readings[r])) for r in self.robot_ids},
            "snapshots": int(len(self.times_s)),
            "declared_xy_m": [round(float(v), 4) for v in spec.to_map_frame(self.estimate_xy)],
            "declared": self.declared,
            "final_entropy": round(fusion.entropy_nats(self.fused), 6),
            "credible_mass": CREDIBLE_MASS,
            "credible_cells": int(cells.size),
            "credible_area_m2": round(float(cells.size * grid.cell_size_m**2), 4),
            "frame_origin_m": list(spec.frame_origin_m),
        }
        if self.true_source_xy is not None:
            from tools.mission.record import SUCCESS_RADIUS_M, source_cell

            error = float(np.hypot(*(self.estimate_xy - self.true_source_xy)))
            out["true_source_xy_m"] = [round(float(v), 4) for v in spec.to_map_frame(self.true_source_xy)]
            out["error_m"] = round(error, 4)
            out["success"] = error <= SUCCESS_RADIUS_M
            out["credible_contains_source"] = bool(source_cell(grid, self.true_source_xy) in set(cells.tolist()))
        out.update(self.extra)
        out["files"] = files
        return out


# ------------------------------------------------------------------------------ the table
@dataclass(frozen=True)
class Table:
    t_s: np.ndarray
    robot: np.ndarray
    xy: np.ndarray  # (N, 2) world frame
    value: np.ndarray
    wind: np.ndarray | None  # (N, 2), NaN where a row has none


def read_table(path: str | Path, spec: MapSpec, team: int) -> Table:
    """The readings of a CSV file; every problem raises ReplayError naming the file, the column
    or the line. Positions are in the map's own frame (docs/maps.md, "Frame")."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise ReplayError(path, "<file>", f"cannot read the readings table ({exc})") from None
    reader = csv.reader(text.splitlines())
    header = next(reader, None)
    if header is None:
        raise ReplayError(path, "line 1", "empty file: expected the header " + ", ".join(READING_COLUMNS))
    header = [h.strip() for h in header]
    for name in READING_COLUMNS:
        if name not in header:
            raise ReplayError(path, f"column {name!r}", f"missing (the header has {', '.join(header)})")
    has_wind = [name in header for name in WIND_COLUMNS]
    if any(has_wind) and not all(has_wind):
        missing = WIND_COLUMNS[has_wind.index(False)]
        raise ReplayError(path, f"column {missing!r}", "missing: the wind takes both wind_u_mps and wind_v_mps")
    col = {name: header.index(name) for name in (*READING_COLUMNS, *(WIND_COLUMNS if all(has_wind) else ()))}
    rows: list[tuple[float, int, float, float, float, float, float]] = []
    ox, oy = spec.frame_origin_m
    for line, row in enumerate(reader, start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) < len(header):
            raise ReplayError(path, f"line {line}", f"{len(row)} cells, the header has {len(header)}")
        values: dict[str, float] = {}
        for name, k in col.items():
            cell = row[k].strip()
            if name in WIND_COLUMNS and cell == "":
                values[name] = math.nan  # no wind reading on this row
                continue
            try:
                values[name] = float(cell)
            except ValueError:
                raise ReplayError(path, f"line {line}", f"column {name!r}: {cell!r} is not a number") from None
            if not math.isfinite(values[name]):
                raise ReplayError(path, f"line {line}", f"column {name!r}: {cell!r} is not finite")
        rid = values["robot"]
        if rid != int(rid) or rid < 0:
            raise ReplayError(
                path, f"line {line}", f"column 'robot': {row[col['robot']]!r} is not a robot id (0, 1, …)"
            )
        if int(rid) >= team:
            raise ReplayError(
                path,
                f"line {line}",
                f"unknown robot {int(rid)}: the mission has {team} robots (ids 0-{team - 1}; --robots)",
            )
        x, y = values["x_m"] - ox, values["y_m"] - oy
        if not (0.0 <= x <= spec.width_m and 0.0 <= y <= spec.height_m):
            raise ReplayError(
                path,
                f"line {line}",
                f"position ({values['x_m']:g}, {values['y_m']:g}) m is outside the map {spec.name}",
            )
        rows.append(
            (
                values["t_s"],
                int(rid),
                x,
                y,
                values["value"],
                values.get("wind_u_mps", math.nan),
                values.get("wind_v_mps", math.nan),
            )
        )
    if not rows:
        raise ReplayError(path, "<file>", "no readings (only a header)")
    a = np.array([r[:1] + r[2:] for r in rows], dtype=np.float64)
    robot = np.array([r[1] for r in rows], dtype=np.int64)
    order = np.lexsort((np.arange(len(rows)), a[:, 0]))  # by time, rows of one time in file order
    a, robot = a[order], robot[order]
    wind = a[:, 4:6] if all(has_wind) else None
    return Table(a[:, 0], robot, a[:, 1:3], a[:, 3], wind)


class Features:
    """One robot's readings → the rank features its estimator takes, as the robots make them
    (swarm/methods/rank.py: the response inversion over the sensor type and board, never a
    unit's R0) for a voltage or a resistance; a value that rises or falls with gas is ranked as
    it is (so any strictly increasing transform of it gives the same ranks)."""

    def __init__(self, kind: str, response: ResponseParams, sensor: SensorParams):
        self.kind = kind
        self.board = SensorType(sensor.tau_rise_s, sensor.tau_decay_s, sensor.load_ohm, sensor.supply_v)
        self.inverter = ResponseInverter(response, self.board) if kind in ("voltage", "resistance") else None

    def __call__(self, t_s: float, value: float) -> float:
        if self.kind == "rising":
            return value
        if self.kind == "falling":
            return -value
        assert self.inverter is not None
        if self.kind == "voltage":
            return self.inverter.feature(t_s, value)
        if self.inverter.params.mode == "none":
            return -value
        b = self.board  # a resistance: the voltage the board would read, then the robots' inversion
        return self.inverter.feature(t_s, b.supply_v * b.load_ohm / (b.load_ohm + max(value, 0.0)))


def _estimator(n_candidates: int, table: PredictionTable, params: RobotParams) -> RankEstimator:
    if table.n_models == 1:
        return RankEstimator(n_candidates, params.estimator)
    return EnsembleEstimator(n_candidates, np.array(table.model_log_prior), params.estimator)


def snapshot_times(t_s: np.ndarray, every_s: float) -> np.ndarray:
    """Every ``every_s`` from the first reading on, and the last reading's time."""
    t0, t1 = float(t_s.min()), float(t_s.max())
    n = int(math.floor((t1 - t0) / every_s + 1e-9))
    times = t0 + every_s * np.arange(n + 1)
    return np.unique(np.append(times[times < t1], t1))


class TableEstimators:
    """The table's robots, each with its own estimator (the robots' classes and settings); with
    Measurement Aggregation also the pool of everyone's readings, which is the team's belief."""

    def __init__(self, config: MissionConfig, value_kind: str, ptable: PredictionTable, n: int, table: Table):
        params = config.robot
        self.params, self.ptable, self.table = params, ptable, table
        self.ids = sorted(int(r) for r in np.unique(table.robot))
        sensor = load_sensor_params(config.sensor_file)
        response = params.response if config.sensors != "calibrated" else ResponseParams(mode="none")
        features = {r: Features(value_kind, response, sensor) for r in self.ids}
        self.features = np.array(
            [features[int(r)](float(t), float(v)) for t, r, v in zip(table.t_s, table.robot, table.value)]
        )
        self.estimators = {r: _estimator(n, ptable, params) for r in self.ids}
        self.pooled = _estimator(n, ptable, params) if config.method == "measurement-aggregation" else None
        self.weighting: dict[int, WindWeighting] = {}
        if table.wind is not None and ptable.model_wind_mps is not None:
            # a logged wind is a reading already: the anemometer the robots carry, without its noise
            wind = replace(params.wind, on=True, anemometer=params.wind.anemometer.without_noise())
            self.weighting = {r: WindWeighting(ptable, wind, np.random.default_rng(0)) for r in self.ids}
        self._reputation = fusion.Reputation(params.fusion)

    def take(self, idx: np.ndarray) -> None:
        """The rows ``idx`` (in time order), each into its robot's estimator (and the pool)."""
        t = self.table
        for r in self.ids:
            mine = idx[t.robot[idx] == r]
            if mine.size == 0:
                continue
            predictions = self.ptable.predict(t.xy[mine])
            est = self.estimators[r]
            est.add_many(self.features[mine], predictions, stream=r)
            if self.pooled is not None:  # the pool takes each robot's readings as a stream of its own
                self.pooled.add_many(self.features[mine], predictions, stream=r)
            w = self.weighting.get(r)
            if w is not None and t.wind is not None and w.update(t.t_s[mine], t.wind[mine], t.xy[mine]):
                if isinstance(est, EnsembleEstimator):
                    est.set_model_evidence(w.log_likelihood)
                est.set_evidence_weight(w.evidence_weight())

    def beliefs(self) -> tuple[list[np.ndarray], np.ndarray]:
        """(every robot's local log belief, the team's): fused as the robots fuse (robust fusion's
        sticky rejections kept), or the pool's."""
        local = [self.estimators[r].log_belief() for r in self.ids]
        if self.pooled is not None:
            return local, fusion.normalize_log(self.pooled.log_belief())
        fused, _ = self._reputation.fuse(self.ids, local)
        return local, fused

    def extra(self) -> dict:
        fits = {str(r): self.estimators[r].model_fit() for r in self.ids}
        out: dict = {"model_fit": {k: None if v is None else round(v, 4) for k, v in fits.items()}}
        if self.weighting:
            out["wind_fit"] = {str(r): self.weighting[r].fit() for r in self.ids}
        return out


def would_declare(fused: np.ndarray, grid: BeliefGrid, params: RobotParams) -> bool:
    """Whether the fused belief meets the robots' stop rule (``robot.stop_rule``; the table has no
    iterations, so ``min_iterations`` does not apply)."""
    from swarm.methods.rank import mass_within

    if params.stop_rule == "entropy":
        return fusion.entropy_nats(fused) < params.entropy_threshold_nats
    return mass_within(fused, grid, params.stop_radius_m) >= params.stop_mass


def replay_table(
    path: str | Path, config: MissionConfig, value_kind: str, every_s: float, cache_dir=None, source_xy=None
) -> Outcome:
    """Run each robot's readings through its own estimator (Measurement Aggregation: one pooled
    estimator), fuse, and keep the beliefs every ``every_s`` of the table's time."""
    if config.method not in TABLE_METHODS:
        raise ReplayError("--method", "method", f"a table replays the rank-based methods ({', '.join(TABLE_METHODS)})")
    knowledge = mission_knowledge(config, cache_dir)
    spec, grid = knowledge.spec, knowledge.grid
    table = read_table(path, spec, config.robots)
    team = TableEstimators(config, value_kind, knowledge.table, grid.n_candidates, table)
    times = snapshot_times(table.t_s, every_s)
    done = np.zeros(len(table.t_s), dtype=bool)
    local_t, fused_t = [], []
    for t in times:
        new = (~done) & (table.t_s <= t + 1e-9)
        done |= new
        team.take(np.flatnonzero(new))
        local, fused = team.beliefs()
        local_t.append(np.stack(local))
        fused_t.append(fused)
    ids = team.ids
    readings = {r: np.column_stack([table.t_s, table.xy, table.value])[table.robot == r] for r in ids}  # world frame
    extra = {"value": value_kind, "every_s": every_s, "wind": table.wind is not None, **team.extra()}
    return Outcome(
        "table",
        Path(path),
        config,
        spec,
        grid,
        ids,
        readings,
        {r: local_t[-1][k] for k, r in enumerate(ids)},
        fused_t[-1],
        times,
        np.stack(local_t),
        np.stack(fused_t),
        grid.centers_m()[fusion.map_index(fused_t[-1])],
        would_declare(fused_t[-1], grid, config.robot),
        None if source_xy is None else spec.to_world_frame(source_xy),
        extra,
    )


# ------------------------------------------------------------------------------ the MCAP
@dataclass(frozen=True)
class Recorded:
    """One raw message of a recording: receive time (ns), key, payload."""

    t_ns: int
    key: str
    payload: bytes


def read_recording(path: str | Path) -> tuple[dict[str, dict[str, str]], list[Recorded]]:
    """(metadata records by name, raw msgpack messages in receive order) of an MCAP file."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise ReplayError(path, "<file>", f"cannot read the recording ({exc})") from None
    if head != MCAP_MAGIC:
        raise ReplayError(path, "<file>", "not an MCAP file (it does not start with the MCAP magic bytes)")
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            raw = [
                Recorded(int(m.log_time), c.topic, bytes(m.data))
                for _, c, m in reader.iter_messages(log_time_order=True)
                if c.message_encoding == "msgpack"
            ]
    except Exception as exc:  # noqa: BLE001 - the mcap reader raises its own errors on a damaged file
        raise ReplayError(path, "<file>", f"not a readable MCAP recording ({type(exc).__name__}: {exc})") from None
    return meta, raw


def recorded_mission(path: Path, meta: dict[str, dict[str, str]]) -> tuple[MissionConfig, Keys]:
    """The mission and the run's keys from the recording's ``run`` metadata (swarm-record's)."""
    run = meta.get("run")
    if run is None or "mission" not in run:
        raise ReplayError(path, "metadata 'run'", "missing: not a recording of swarm-record")
    try:
        data = json.loads(run["mission"])
    except json.JSONDecodeError as exc:
        raise ReplayError(path, "metadata run.mission", f"not JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ReplayError(path, "metadata run.mission", "not a JSON object")
    data.setdefault("schema_version", MISSION_SCHEMA_VERSION)
    config = MissionConfig.from_dict(data, source=f"{path} (metadata run.mission)")
    return config, Keys(run.get("prefix", ""))


def _plain(payload: bytes, skip: tuple[str, ...]) -> dict:
    """A payload's msgpack map less the fields ``skip`` (what a replay cannot reproduce)."""
    d = dict(peek_fields(payload) or {})
    for name in skip:
        d.pop(name, None)
    return d


def first_difference(recorded: bytes, replayed: bytes, skip: tuple[str, ...] = ("stamp_ns",)) -> str | None:
    """None when the two payloads are the same message (every field but those of ``skip``, by
    default the sender's wall-clock stamp; a belief's encoded ``data`` byte for byte), else the
    first field that differs."""
    a, b = _plain(recorded, skip), _plain(replayed, skip)
    for name in list(a) + [k for k in b if k not in a]:
        if a.get(name) != b.get(name):
            return name
    return None


@dataclass
class RobotCheck:
    robot: int
    recorded: int = 0
    replayed: int = 0
    identical: int = 0
    first: str | None = None  # the first difference, in words
    commands: int = 0
    commands_differ: int = 0
    recoveries: int = 0  # recovery queries answered from the peers' recorded publications
    stopped: str | None = None  # why the replay of this robot could not go on

    @property
    def ok(self) -> bool:
        return (
            self.first is None
            and self.stopped is None
            and self.recorded == self.replayed == self.identical
            and not self.commands_differ
        )

    def text(self) -> str:
        if self.ok:
            return f"{self.identical} beliefs, all identical"
        if self.commands_differ and self.first is None and self.stopped is None:
            return f"{self.identical} beliefs identical, but {self.commands_differ} of {self.commands} commands differ"
        if self.stopped:
            return f"stopped: {self.stopped} ({self.identical} of {self.recorded} beliefs identical before)"
        if self.first:
            return f"first difference: {self.first}"
        return f"{self.recorded} beliefs recorded, {self.replayed} replayed ({self.identical} identical)"


class _FakeClock:
    """The node machine's monotonic clock, moved by the replay alone."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


@dataclass
class Recording:
    """A swarm-record file, read for a replay: the mission, the keys, the robots' knowledge and
    wire, the raw messages in receive order and by key, every robot's published beliefs and
    batches by seq (what its recovery queryable served), the true source, the joins and leaves."""

    path: Path
    config: MissionConfig
    keys: Keys
    knowledge: Knowledge
    wire: Wire
    raw: list[Recorded]
    by_key: dict[str, list[Recorded]]
    shares: dict[int, list[tuple[int, Any, bytes]]]
    source_xy: np.ndarray | None
    membership: list[dict]

    @classmethod
    def load(cls, path: str | Path, cache_dir=None) -> Recording:
        path = Path(path)
        meta, raw = read_recording(path)
        config, keys = recorded_mission(path, meta)
        knowledge = mission_knowledge(config, cache_dir)
        wire = mission_wire(config, knowledge.grid, keys)
        by_key: dict[str, list[Recorded]] = defaultdict(list)
        for r in raw:
            kind, rid = keys.kind(r.key), keys.robot_id(r.key)
            if kind is None:
                continue
            if rid is not None and not 0 <= rid < config.robots:
                raise ReplayError(path, f"channel {r.key!r}", f"unknown robot {rid}: the mission has {config.robots}")
            by_key[r.key].append(r)
        shares: dict[int, list[tuple[int, Any, bytes]]] = {}
        for rid in range(config.robots):
            kept: dict[int, tuple[int, Any, bytes]] = {}
            for key in (keys.belief(rid), keys.meas(rid)):
                for r in by_key.get(key, []):
                    msg = _decode(wire, path, r)
                    kept.setdefault(msg.seq, (msg.seq, msg, r.payload))
            shares[rid] = sorted(kept.values(), key=lambda share: share[0])
        results = by_key.get(keys.world_result, [])
        source = np.asarray(_decode(wire, path, results[0]).source_xy, dtype=float) if results else None
        try:
            membership = json.loads(meta.get("summary", {}).get("membership", "[]"))
        except json.JSONDecodeError:
            raise ReplayError(path, "metadata summary.membership", "not JSON") from None
        membership = [m for m in membership if isinstance(m, dict) and isinstance(m.get("robot"), int)]
        return cls(path, config, keys, knowledge, wire, raw, by_key, shares, source, membership)

    def beliefs_of(self, rid: int) -> dict[int, bytes]:
        """Robot ``rid``'s recorded belief payloads by seq."""
        return {seq: p for seq, msg, p in self.shares[rid] if isinstance(msg, BeliefMessage)}

    def commands_of(self, rid: int) -> dict[int, bytes]:
        """Robot ``rid``'s recorded commands by tick (the first of each; the hello left out)."""
        out: dict[int, bytes] = {}
        for r in self.by_key.get(self.keys.cmd(rid), []):
            tick = (peek_fields(r.payload) or {}).get("tick")
            if isinstance(tick, int) and tick >= 0:
                out.setdefault(tick, r.payload)
        return out

    def served(self, key: str, payload: bytes) -> bytes | None:
        """The reply a peer gave a recovery query: from its History as it was once it had stepped
        the request's tick — its recorded publications up to then (swarm.lockstep.serve)."""
        req = self.wire.decode(key, payload)
        history = History()
        for _, msg, share in self.shares.get(req.peer, []):
            if msg.t_sim <= req.t_sim:
                lockstep.record_share(history, msg, share)
        return lockstep.serve(history, self.wire, req.peer, req)


class RobotReplay:
    """One robot's node machine and core (the build's, from the recorded mission) on its recorded
    inputs, with a clock of its own that only the replay moves; what it publishes is compared."""

    def __init__(self, rec: Recording, rid: int):
        self.rec, self.id = rec, rid
        config = rec.config
        self.robot = build_robot(config, rid, rec.knowledge)
        spec = config.link_spec()
        links = None if spec.lossless else ReceiverLinks(spec, rid, receiver_rng(config.seed, rid))
        self.clock = _FakeClock()
        self.machine = RobotMachine(
            self.robot, rec.wire, NodeTimeouts(), links, seed=config.seed, now=self.clock, walls=mission_walls(config)
        )
        self.check = RobotCheck(rid)
        self.beliefs = rec.beliefs_of(rid)
        self.check.recorded = len(self.beliefs)
        self.commands = rec.commands_of(rid)
        self.clocks: list = []

    def act(self, actions: list) -> None:
        """Carry out the machine's actions: compare its beliefs and commands, answer its recovery
        queries from the recording; a sensor query (its reading not in the clock) ends the replay."""
        check = self.check
        for a in actions:
            if isinstance(a, Publish) and a.kind == "belief":
                self._belief(a.payload)
            elif isinstance(a, PublishCommand) and a.message.tick >= 0:
                check.commands += 1
                recorded = self.commands.get(a.message.tick)
                # a command's seq counts the hellos before it, repeated on the wall clock until the first clock
                if recorded is None or first_difference(recorded, a.payload, ("stamp_ns", "seq")) is not None:
                    check.commands_differ += 1
            elif isinstance(a, Recover):
                check.recoveries += 1
                self.act(self.machine.handle(Recovered(a.query, self.rec.served(a.key, a.payload))))
            elif isinstance(a, Query):
                clock = self.machine._clock  # the tick being handled
                tick = self.machine.tick + 1 if clock is None else clock.tick
                check.stopped = check.stopped or (
                    f"tick {tick}: its reading was not in the clock (a sensor query, not recorded)"
                )

    def _belief(self, payload: bytes) -> None:
        check = self.check
        check.replayed += 1
        seq = (peek_fields(payload) or {}).get("seq")
        recorded = self.beliefs.get(seq)
        if recorded is None:
            check.first = check.first or f"belief seq {seq} replayed, none recorded"
            return
        diff = first_difference(recorded, payload)
        if diff is None:
            check.identical += 1
        elif check.first is None:
            m = self.rec.wire.decode(self.rec.keys.belief(self.id), recorded)
            check.first = f"belief seq {seq} (iteration {m.iteration}, t_sim {m.t_sim:.1f} s): {diff}"

    def run(self) -> None:
        """Every recorded input in receive order: the peers' messages, the clocks (each handed over
        once the machine waits for one), the result, the link-loss tool, the peers' leaves."""
        rec, keys, machine = self.rec, self.rec.keys, self.machine
        own = {keys.belief(self.id), keys.meas(self.id), keys.state(self.id), keys.relay(self.id)}
        peers = [p for p in range(rec.config.robots) if p != self.id]
        self.act(machine.handle(Start(), *[AliveChange(keys.alive(p), True) for p in peers]))
        events = [(r.t_ns, 0, r) for r in rec.raw] + [
            (int(m["t_ns"]), 1, m) for m in rec.membership if m["robot"] != self.id and m.get("event") == "left"
        ]
        for _, _, item in sorted(events, key=lambda e: (e[0], e[1])):
            if self.check.stopped or machine.phase == "done":
                return
            if isinstance(item, dict):  # a peer left
                self.act(machine.handle(AliveChange(keys.alive(item["robot"]), False)))
                continue
            kind = keys.kind(item.key)
            if kind in ("belief", "meas", "state", "relay") and item.key not in own:
                self.act(machine.handle(PeerSample(item.key, item.payload, item.t_ns)))
            elif kind == "clock":
                self.clocks.append(ClockSample(item.payload))
            elif kind == "result":
                self.act(machine.handle(ResultSeen()))
            elif kind == "linkloss":
                self.act(machine.handle(LinkLossSample(item.payload)))
            self._feed_clocks()
        for _ in range(100_000):  # the end of the file: what is left, then the machine's own waits
            if self.check.stopped or machine.phase == "done":
                return
            if self.clocks and machine.phase in ("hello", "clock"):
                self._feed_clocks()
                continue
            wake = machine.wake_at
            if wake is None:
                return
            self.clock.now = max(self.clock.now, wake) + 1e-6
            self.act(machine.handle())

    def _feed_clocks(self) -> None:
        """Hand the machine the clocks it is ready for; a barrier that the recording can no longer
        satisfy (the world is two ticks on: a message the recorder never got) times out."""
        machine = self.machine
        while self.clocks:
            if machine.phase in ("hello", "clock"):
                self.act(machine.handle(self.clocks.pop(0)))
                continue
            if machine.phase == "barrier":
                tick = self.rec.wire.decode(self.rec.keys.clock, self.clocks[-1].payload).tick
                if tick >= machine.tick + 2:
                    self.clock.now += machine.timeouts.barrier_s + 1.0
                    self.act(machine.handle())
                    continue
            return


def replay_mcap(path: str | Path, cache_dir=None) -> Outcome:
    """Re-run every robot of a recorded mission on its recorded inputs and compare its beliefs."""
    rec = Recording.load(path, cache_dir)
    replays = []
    for rid in range(rec.config.robots):
        one = RobotReplay(rec, rid)
        one.run()
        replays.append(one)
    shared = {
        rid: {msg.iteration: msg.log_belief for _, msg, _ in rec.shares[rid] if isinstance(msg, BeliefMessage)}
        for rid in range(rec.config.robots)
    }
    robots = [r.robot for r in replays]
    return _mcap_outcome(rec.path, rec.config, rec.knowledge, robots, [r.check for r in replays], shared, rec.source_xy)


def _decode(wire: Wire, path: Path, r: Recorded):
    try:
        return wire.decode(r.key, r.payload)
    except ProtocolError as exc:
        raise ReplayError(path, f"message on {r.key} at {r.t_ns} ns", f"does not decode: {exc}") from None


def _mcap_outcome(path, config, knowledge, robots, checks: list[RobotCheck], shared, source_xy) -> Outcome:
    """The replay's outcome: the lead's (the lowest-id robot that declared, else robot 0) fused
    belief of every iteration, with each robot's belief shared for it (the latest one up to it)."""
    grid = knowledge.grid
    declared = [r for r in robots if r.estimate()[1]]
    lead = declared[0] if declared else robots[0]
    xy, was_declared = lead.estimate()
    local_t, fused_t, times = [], [], []
    for h in lead.history:
        row = []
        for r in robots:
            mine = {i: b for i, b in shared.get(r.id, {}).items() if i <= h.iteration}
            row.append(mine[max(mine)] if mine else r.method.local_belief())
        local_t.append(np.stack(row))
        fused_t.append(h.fused_log_belief)
        times.append(h.t_s)
    if not times:
        local_t, fused_t, times = [np.stack([r.local_belief() for r in robots])], [lead.final_belief()], [0.0]
    extra = {
        "lead": lead.id,
        "iterations": max(r.iteration for r in robots),
        "seed": config.seed,
        "beliefs_check": {
            str(c.robot): {
                "recorded": c.recorded,
                "replayed": c.replayed,
                "identical": c.identical,
                "first_difference": c.first,
                "stopped": c.stopped,
                "commands": c.commands,
                "commands_differ": c.commands_differ,
                "recoveries": c.recoveries,
                "text": c.text(),
            }
            for c in checks
        },
        "all_identical": all(c.ok for c in checks),
    }
    return Outcome(
        "mcap",
        path,
        config,
        knowledge.spec,
        grid,
        [r.id for r in robots],
        {r.id: np.array(r.readings, dtype=float).reshape(-1, 4) for r in robots},
        {r.id: r.local_belief() for r in robots},
        lead.final_belief(),
        np.array(times, dtype=float),
        np.stack(local_t),
        np.stack(fused_t),
        np.asarray(xy, dtype=float),
        bool(was_declared),
        source_xy,
        extra,
    )


# ------------------------------------------------------------------------------ the files
def write_outputs(outcome: Outcome, out: Path, figure: bool = True) -> dict[str, str]:
    """beliefs.npz, replay.png (and the paths for replay.json) in the folder ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    grid = outcome.grid
    files = {"beliefs": str(out / "beliefs.npz"), "summary": str(out / "replay.json")}
    np.savez_compressed(
        out / "beliefs.npz",
        t_s=outcome.times_s,
        robots=np.array(outcome.robot_ids, dtype=np.int64),
        local_log_belief=outcome.local_over_time,
        fused_log_belief=outcome.fused_over_time,
        candidates_xy_m=grid.centers_m() + np.asarray(outcome.spec.frame_origin_m),
        free=grid.free,
        cell_m=np.float64(grid.cell_size_m),
        credible=outcome.credible(),
    )
    if figure:
        files["figure"] = str(replay_figure(outcome, out / "replay.png"))
    return files


def replay_figure(outcome: Outcome, path: Path) -> Path:
    """Each robot's readings (positions coloured by value) over its local belief, then the fused
    belief with the declared source and its credible region (tools/figures.py's helpers)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tools.figures import _belief_image, _draw_map, mission_axes

    spec, grid = outcome.spec, outcome.grid
    n = len(outcome.robot_ids)
    fig, axes = mission_axes(spec.width_m / spec.height_m, n + 1)

    def marks(ax) -> None:
        if outcome.true_source_xy is not None:
            ax.plot(*outcome.true_source_xy, marker="*", ms=13, color="gold", mec="k", zorder=8, label="true source")
        label = "declared" if outcome.declared or outcome.kind == "table" else "estimate (not declared)"
        ax.plot(*outcome.estimate_xy, marker="X", ms=10, color="red", mec="k", zorder=8, label=label)

    for k, r in enumerate(outcome.robot_ids):
        ax = axes[k]
        _draw_map(ax, spec)
        _belief_image(ax, grid, spec, outcome.local[r])
        rd = outcome.readings[r]
        if len(rd):
            sc = ax.scatter(rd[:, 1], rd[:, 2], c=rd[:, 3], s=6, cmap="inferno", zorder=5)
            fig.colorbar(sc, ax=ax, shrink=0.7, label=f"value ({outcome.extra.get('value', 'V')})")
        marks(ax)
        ax.set_title(f"robot {r}: local belief\n{len(rd)} readings", fontsize=8)
    ax = axes[n]
    _draw_map(ax, spec)
    _belief_image(ax, grid, spec, outcome.fused, cmap="Greens")
    region = np.zeros(grid.n_candidates)
    region[outcome.credible()] = 1.0
    image = np.nan_to_num(grid.to_image(region), nan=0.0)
    ax.contour(
        image, levels=[0.5], colors="crimson", linewidths=1.0, origin="lower",
        extent=(0, spec.width_m, 0, spec.height_m), zorder=6,
    )  # fmt: skip
    for r in outcome.robot_ids:
        rd = outcome.readings[r]
        if len(rd):
            ax.plot(rd[:, 1], rd[:, 2], lw=0.8, label=f"robot {r}")
    marks(ax)
    area = outcome.credible().size * grid.cell_size_m**2
    ax.set_title(
        f"fused belief (H = {fusion.entropy_nats(outcome.fused):.2f} nats)\n"
        f"{CREDIBLE_MASS:.0%} credible region {area:.2f} m² (red)",
        fontsize=8,
    )
    ax.legend(fontsize=6, loc="upper left", framealpha=0.6)
    fig.suptitle(f"gsl-replay · {spec.name} · {outcome.config.method} · {outcome.source_file.name}", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------ the command
def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="gsl-replay", description=__doc__.split("\n\n")[0])
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--readings",
        metavar="CSV",
        default=None,
        help="a table of logged readings: " + ", ".join(READING_COLUMNS + WIND_COLUMNS),
    )
    src.add_argument(
        "--mcap", metavar="FILE", default=None, help="an MCAP recording of swarm-record (swarm-up --record)"
    )
    parser.add_argument(
        "--value",
        choices=VALUE_KINDS,
        default="voltage",
        help="what the table's value is: the sensor board's output voltage (rises with gas) or the MOX "
        "resistance (falls with gas), both through the robots' response inversion (the sensor type's "
        "board and time constants, --sensor-file); rising/falling: any other quantity, ranked as it is",
    )
    parser.add_argument("--every-s", type=float, default=10.0, help="the table's beliefs are kept every this many s")
    parser.add_argument(
        "--source", default=None, metavar="X,Y", help="the true source in the map's frame (m), to score the estimate"
    )
    parser.add_argument(
        "--out", default="out/replay", metavar="DIR", help="folder for " + ", ".join(FILES) + " (created if missing)"
    )
    parser.add_argument("--no-figure", action="store_true", help="skip replay.png")
    parser.add_argument(
        "--json", action="store_true", help="print the summary as one JSON document, the only thing on stdout"
    )
    logs = parser.add_mutually_exclusive_group()
    logs.add_argument("-q", "--quiet", action="store_true", help="no progress lines (first wind solve, plume table)")
    logs.add_argument("-v", "--verbose", action="store_true", help="every module's INFO log lines on stderr")
    add_mission_arguments(parser)
    return parser


def _parse_xy(text: str) -> np.ndarray:
    try:
        xy = np.array([float(v) for v in text.split(",")])
    except ValueError:
        xy = np.zeros(0)
    if xy.shape != (2,) or not np.all(np.isfinite(xy)):
        raise ReplayError("--source", "source", f"expected X,Y in m, got {text!r}")
    return xy


def summary_text(summary: dict) -> list[str]:
    lines = [
        f"replayed           {summary['input']} ({summary['replay']}, {summary['method']}, robots {summary['robots']})",
        f"{'declared source' if summary['declared'] else 'estimate':<18} "
        f"({summary['declared_xy_m'][0]:.2f}, {summary['declared_xy_m'][1]:.2f}) m"
        + ("" if summary["declared"] else " (not declared)"),
        f"credible region    {summary['credible_area_m2']:.2f} m² ({summary['credible_cells']} cells, "
        f"{summary['credible_mass']:.0%})",
        f"fused entropy      {summary['final_entropy']:.2f} nats",
    ]
    if "error_m" in summary:
        lines.append(
            f"error              {summary['error_m']:.2f} m from the true source {summary['true_source_xy_m']}"
        )
    for rid, c in summary.get("beliefs_check", {}).items():
        lines.append(f"robot {rid:<12} {c['text']}")
    for name, path in summary["files"].items():
        lines.append(f"{name:<18} {path}")
    return lines


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    show_progress_logs(verbose=args.verbose, quiet=args.quiet)
    try:
        if not (args.every_s > 0 and math.isfinite(args.every_s)):
            raise ReplayError("--every-s", "every_s", f"must be > 0, got {args.every_s}")
        source = None if args.source is None else _parse_xy(args.source)
        if args.mcap:
            if mission_from_args(args) != MissionConfig():
                raise ReplayError(args.mcap, "mission flags", "the mission is the recording's: give no mission flag")
            outcome = replay_mcap(args.mcap, cache_dir=args.cache_dir)
            if source is not None:
                outcome.true_source_xy = outcome.spec.to_world_frame(source)
        else:
            config = mission_from_args(args)
            outcome = replay_table(args.readings, config, args.value, args.every_s, args.cache_dir, source)
    except GslError as exc:
        print(f"gsl-replay: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    files = write_outputs(outcome, out, figure=not args.no_figure)
    summary = outcome.summary(files)
    (out / "replay.json").write_text(json.dumps(summary, indent=2) + "\n")
    if args.json:
        print(json.dumps(summary))
    else:
        print("\n".join(summary_text(summary)))
    if outcome.kind == "mcap" and not summary["all_identical"]:
        print("gsl-replay: the replayed beliefs differ from the recorded ones", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
