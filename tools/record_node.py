"""swarm-record: every message on ``gsl/**`` into one MCAP file, plus Foxglove views.

One subscriber on ``<prefix>/gsl/**`` and a liveliness subscriber on ``gsl/alive/*``. The Zenoh
callbacks only put ``(kind, key, payload, receive time)`` on a bounded queue; the main loop
writes the file (the Zenoh idioms of docs/architecture.md: callbacks stay O(1), the session is closed with ``with``).

What the file holds (docs/traffic.md):

- one **raw channel per key** (topic = the Zenoh key, ``message_encoding = "msgpack"``,
  schemaless): the payload's exact bytes, ``log_time`` = receive time (ns, wall clock),
  ``publish_time`` = the sender's ``stamp_ns`` (receive time when the payload does not
  decode), ``sequence`` = the message's ``seq`` (mod 2³², 0 when it does not decode);
- ``/belief/<id>`` and ``/belief/fused`` as ``foxglove.Grid`` (protobuf, the schema from
  foxglove-sdk): the probabilities as float32 over the full grid, the pose at the map origin,
  frame ``map``. The fused belief is the product of experts of the latest belief of every robot
  (sum of log-beliefs, normalised), recomputed on every belief;
- ``/scene`` as ``foxglove.SceneUpdate``: each robot (arrow + label), its goal, its trajectory
  (a line strip accumulated from its states), and the true source once ``gsl/world/result``
  arrives;
- ``/log`` as ``foxglove.Log``: joins and leaves (liveliness) and malformed payloads;
- metadata ``run`` (mission config, seed, versions, start time) and ``summary`` (counts).

Sensor queries and replies (``gsl/world/sense/<id>``) go through the world's queryable and are
not seen by a subscriber: they are not in the file.
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import importlib.metadata
import json
import logging
import math
import platform
import queue
import signal
import sys
import threading
import time
from collections import Counter, defaultdict
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import zenoh
from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CylinderPrimitive,
    FrameTransform,
    Grid,
    LinePrimitive,
    LinePrimitiveLineType,
    Log,
    LogLevel,
    PackedElementField,
    PackedElementFieldNumericType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector2,
    Vector3,
)
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from swarm import fusion
from swarm.allocation import AllocationParams, allocate
from swarm.errors import GslError
from swarm.grids import BeliefGrid
from swarm.methods import method_class
from swarm.transport import add_zenoh_arguments, open_session, settings_from_args, setup_logging
from swarm.wire import (
    BeliefMessage,
    DriveCommand,
    GasReadings,
    Keys,
    LinkLossMessage,
    Odometry,
    ProtocolError,
    StateMessage,
    Wire,
    WorldResult,
    apply_delta,
    peek_fields,
)
from tools.cli import ArgumentParser, out_folder

log = logging.getLogger("gsl.record")

QUEUE_LIMIT = 65536
FRAME = "map"
WORLD_FRAME = "world"  # an imported map's simulation frame (Recorder.frame)
LIBRARY = "gsl-swarm swarm-record"
TRAIL_STEP_M = 0.05  # a trajectory point is added once a robot moved this far
MAX_TRAIL_POINTS = 20000

# colours of the robots (tab10)
_PALETTE = [
    (0.12, 0.47, 0.71),
    (1.0, 0.5, 0.05),
    (0.17, 0.63, 0.17),
    (0.84, 0.15, 0.16),
    (0.58, 0.4, 0.74),
    (0.55, 0.34, 0.29),
    (0.89, 0.47, 0.76),
    (0.5, 0.5, 0.5),
    (0.74, 0.74, 0.13),
    (0.09, 0.75, 0.81),
]


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


CANDIDATES_FORMAT = "packbits-msb-base64"
"""How ``run.belief_candidates`` writes the candidate mask (docs/traffic.md, metadata)."""


def candidate_mask_text(free: np.ndarray) -> str:
    """The (ny, nx) candidate mask as ``run.belief_candidates``: its cells in row-major order,
    8 to a byte with the first in the most significant bit (numpy ``packbits``), the last byte
    padded with 0 bits, in standard base64 with padding — ceil(ny·nx / 8) bytes, so a reader
    gets the candidates without the map or our code."""
    bits = np.packbits(np.asarray(free, dtype=bool).reshape(-1), bitorder="big")
    return base64.b64encode(bits.tobytes()).decode("ascii")


def peek_header(payload: bytes) -> dict | None:
    """The msgpack map of a payload (or None when it is not one within the decoder's size
    limits), without validating it."""
    return peek_fields(payload)


def _int_field(d: dict | None, name: str) -> int | None:
    v = None if d is None else d.get(name)
    return v if isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 2**63 else None


def belief_probabilities(full_log_b: np.ndarray) -> np.ndarray:
    """exp(l − max l) normalised over the full grid (−inf cells → 0), as float64."""
    finite = np.isfinite(full_log_b)
    p = np.zeros(full_log_b.shape, dtype=np.float64)
    p[finite] = np.exp(full_log_b[finite] - full_log_b[finite].max())
    return p / p.sum()


class Recorder:
    """Writes the raw and derived channels of one run into an open ``mcap`` Writer."""

    def __init__(
        self,
        writer: Writer,
        wire: Wire,
        shape: tuple[int, int],
        cell_m: float,
        robots: int,
        live=None,
        grid: BeliefGrid | None = None,
        allocation: AllocationParams | None = None,
        frame_origin_m: tuple[float, float] = (0.0, 0.0),
    ):
        self.w = writer
        # an imported map's own frame is "map"; the swarm's positions are in the world frame, offset
        # from it by frame_origin_m (MapSpec.frame_origin_m): they are drawn in frame "world" and a
        # FrameTransform map -> world on /tf places them (a rectangle map's one frame is "map")
        self.frame_origin_m = (float(frame_origin_m[0]), float(frame_origin_m[1]))
        self.frame = FRAME if self.frame_origin_m == (0.0, 0.0) else WORLD_FRAME
        self._tf_sent = self.frame == FRAME
        self.wire = wire
        self.keys = wire.keys
        self.shape = tuple(int(v) for v in shape)
        self.cell_m = float(cell_m)
        self.robots = robots
        self.live = live  # LiveView or None
        self.belief_grid = grid  # with ``allocation``: draw the regions of each iteration
        self.allocation = allocation
        self.latest_belief: dict[int, BeliefMessage] = {}
        self.regions_iteration = -1
        self._raw: dict[str, int] = {}
        self._derived: dict[str, int] = {}
        self._ros2: dict[str, int] = {}  # the driver messages as ROS 2 messages: topic -> channel
        self._ros2_schemas: dict[str, int] = {}
        self._schemas = {}
        for cls in (Grid, SceneUpdate, Log) + (() if self._tf_sent else (FrameTransform,)):
            s = cls.get_schema()
            self._schemas[s.name] = writer.register_schema(
                name=s.name, encoding=SchemaEncoding.Protobuf, data=bytes(s.data)
            )
        self.count: Counter = Counter()
        self.bytes: Counter = Counter()
        self.malformed: Counter = Counter()
        self.errors = 0  # samples a view failed on (a bug; logged)
        self.derived_count: Counter = Counter()
        self.latest_log_b: dict[int, np.ndarray] = {}
        self.references: dict[int, dict[int, np.ndarray]] = {}  # delta beliefs: per robot, by iteration
        self.trails: dict[int, list[tuple[float, float]]] = defaultdict(list)
        self.membership: list[dict] = []
        self.source_xy: np.ndarray | None = None
        self._last_linkloss = ""
        self.goals_shown: set[int] = set()

    # --------------------------------------------------------------------------- channels
    def _raw_channel(self, key: str) -> int:
        cid = self._raw.get(key)
        if cid is None:
            kind = self.keys.kind(key) or "unknown"
            rid = self.keys.robot_id(key)
            cid = self.w.register_channel(
                topic=key,
                message_encoding=MessageEncoding.MessagePack,
                schema_id=0,
                metadata={"zenoh_key": key, "kind": kind, "robot": "" if rid is None else str(rid)},
            )
            self._raw[key] = cid
        return cid

    def _derived_channel(self, topic: str, schema: str) -> int:
        cid = self._derived.get(topic)
        if cid is None:
            cid = self.w.register_channel(
                topic=topic, message_encoding=MessageEncoding.Protobuf, schema_id=self._schemas[schema]
            )
            self._derived[topic] = cid
        return cid

    def _emit(self, topic: str, schema: str, msg, t_ns: int, publish_ns: int | None = None) -> None:
        cid = self._derived_channel(topic, schema)
        seq = self.derived_count[topic]
        self.derived_count[topic] += 1
        self.w.add_message(
            channel_id=cid, log_time=t_ns, publish_time=publish_ns or t_ns, data=msg.encode(), sequence=seq & 0xFFFFFFFF
        )
        if self.live is not None:
            self.live.log(topic, schema, msg, t_ns)

    # ---------------------------------------------------------------------------- samples
    def sample(self, key: str, payload: bytes, recv_ns: int) -> None:
        """One Zenoh sample: its raw channel, then whatever view it feeds."""
        d = peek_header(payload)
        stamp = _int_field(d, "stamp_ns")
        seq = _int_field(d, "seq")
        self.w.add_message(
            channel_id=self._raw_channel(key),
            log_time=recv_ns,
            publish_time=stamp if stamp is not None else recv_ns,
            data=payload,
            sequence=(seq or 0) & 0xFFFFFFFF,
        )
        self.count[key] += 1
        self.bytes[key] += len(payload)
        if not self._tf_sent:  # once, at the first sample: the map frame's offset
            self._tf_sent = True
            ox, oy = self.frame_origin_m
            tf = FrameTransform(
                timestamp=_stamp(recv_ns),
                parent_frame_id=FRAME,
                child_frame_id=WORLD_FRAME,
                translation=Vector3(x=ox, y=oy, z=0.0),
                rotation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
            )
            self._emit("/tf", "foxglove.FrameTransform", tf, recv_ns)
        kind = self.keys.kind(key)
        if kind is None:
            return  # a key outside the protocol: raw only
        try:
            msg = self.wire.decode(key, payload)
        except ProtocolError as exc:
            self.malformed[key] += 1
            log.warning("malformed payload (%d bytes) on %s: %s", len(payload), key, exc.problem)
            self.log_line(recv_ns, f"malformed payload on {key}: {exc.problem}", warning=True)
            return
        stamp = stamp if stamp is not None else recv_ns
        if isinstance(msg, BeliefMessage):
            self._belief(msg, stamp, recv_ns)
        elif isinstance(msg, StateMessage):
            self._state(msg, stamp, recv_ns)
        elif isinstance(msg, WorldResult):
            self._result(msg, stamp, recv_ns)
        elif isinstance(msg, (Odometry, DriveCommand, GasReadings)):
            self._driver(kind, msg, recv_ns)
        elif isinstance(msg, LinkLossMessage):
            sp = msg.spec
            text = (
                f"link loss: default {sp.default:g}, links {sp.links or '{}'}, partitions "
                f"{[f'{list(p.robots)}@{p.start_s:g}-{p.end_s:g}' for p in sp.partitions]}, burst {sp.burst}"
            )
            if text != self._last_linkloss:  # the tool re-publishes it every few seconds
                self._last_linkloss = text
                log.info("%s", text)
                self.log_line(recv_ns, text)

    def _driver(self, kind: str, msg, recv_ns: int) -> None:
        """A driver's message again as the ROS 2 message a ROS robot would send (tools/ros2.py,
        CDR with its ros2msg schema), on ``/robot_<id>/odom``, ``/robot_<id>/cmd_vel``,
        ``/robot_<id>/gas`` (one Float32 per reading; the unit in the channel's metadata), so
        ROS 2 tools and Foxglove read them without our code. Registered at the first one: a
        recording without drivers has no such channel."""
        from tools.ros2 import record_messages, record_schema

        topic = f"/robot_{msg.sender}/{'cmd_vel' if kind == 'drive' else kind}"
        cid = self._ros2.get(topic)
        if cid is None:
            schema = record_schema(kind)
            sid = self._ros2_schemas.get(schema.name)
            if sid is None:
                sid = self.w.register_schema(name=schema.name, encoding=schema.encoding, data=schema.data)
                self._ros2_schemas[schema.name] = sid
            meta = {"robot": str(msg.sender), "from": kind}
            if isinstance(msg, GasReadings):
                meta["unit"] = msg.unit
            cid = self.w.register_channel(
                topic=topic, message_encoding=schema.message_encoding, schema_id=sid, metadata=meta
            )
            self._ros2[topic] = cid
        for _, data in record_messages(msg):
            seq = self.derived_count[topic]
            self.derived_count[topic] += 1
            self.w.add_message(channel_id=cid, log_time=recv_ns, publish_time=recv_ns, data=data, sequence=seq)

    def alive(self, key: str, present: bool, t_ns: int) -> None:
        rid = self.keys.robot_id(key)
        what = "joined" if present else "left"
        self.membership.append({"t_ns": t_ns, "key": key, "robot": rid, "event": what})
        log.info("%s %s (liveliness)", key, what)
        self.log_line(t_ns, f"robot {rid} {what} ({key})")

    def log_line(self, t_ns: int, text: str, warning: bool = False) -> None:
        self._emit(
            "/log",
            "foxglove.Log",
            Log(
                timestamp=_stamp(t_ns),
                level=LogLevel.Warning if warning else LogLevel.Info,
                message=text,
                name="swarm-record",
            ),
            t_ns,
        )

    # ------------------------------------------------------------------------------ views
    def _full(self, log_b: np.ndarray) -> np.ndarray:
        full = np.full(self.wire.free.size, -np.inf)
        full[self.wire.free.reshape(-1)] = log_b
        return full

    def grid(self, p: np.ndarray, stamp_ns: int, field: str = "belief"):
        nx = self.shape[1]
        return Grid(
            timestamp=_stamp(stamp_ns),
            frame_id=self.frame,
            pose=_pose(0.0, 0.0, 0.0),
            column_count=nx,
            cell_size=Vector2(x=self.cell_m, y=self.cell_m),
            row_stride=4 * nx,
            cell_stride=4,
            fields=[PackedElementField(name=field, offset=0, type=PackedElementFieldNumericType.Float32)],
            data=np.ascontiguousarray(p, dtype="<f4").tobytes(),
        )

    def _rebuilt(self, msg: BeliefMessage) -> BeliefMessage | None:
        """A delta belief rebuilt from the robot's reference (docs/protocol.md §4.1), as a robot
        that heard everything rebuilds it; whole beliefs and rebuilt deltas become references (the
        last 8 iterations of each robot). None: a delta whose reference was not heard."""
        refs = self.references.setdefault(msg.sender, {})
        if msg.delta is not None:
            ref = refs.get(msg.ref)
            if ref is None:
                return None
            try:
                msg = replace(msg, log_belief=apply_delta(ref, msg.delta), delta=None)
            except ValueError:
                return None
        refs.setdefault(msg.iteration, msg.log_belief)
        for old in sorted(refs)[:-8]:
            del refs[old]
        return msg

    def _belief(self, msg: BeliefMessage, stamp_ns: int, recv_ns: int) -> None:
        rebuilt = self._rebuilt(msg)
        if rebuilt is None:
            return  # the raw message is in the file; without its reference there is nothing to draw
        msg = rebuilt
        full = self._full(msg.log_belief)
        self.latest_log_b[msg.sender] = full
        self._emit(
            f"/belief/{msg.sender}", "foxglove.Grid", self.grid(belief_probabilities(full), stamp_ns), recv_ns, stamp_ns
        )
        fused = np.sum([self.latest_log_b[r] for r in sorted(self.latest_log_b)], axis=0)
        if np.isfinite(fused).any():
            self._emit(
                "/belief/fused", "foxglove.Grid", self.grid(belief_probabilities(fused), stamp_ns), recv_ns, stamp_ns
            )
        self.latest_belief[msg.sender] = msg
        self._regions(stamp_ns, recv_ns)

    def _regions(self, stamp_ns: int, recv_ns: int) -> None:
        """Once every robot's belief of iteration k is in: the allocation the robots compute from
        them (fused in robot order, poses from the beliefs), as a Grid of region = robot + 1."""
        if self.allocation is None or self.belief_grid is None or len(self.latest_belief) != self.robots:
            return
        shares = [self.latest_belief[r] for r in sorted(self.latest_belief)]
        k = shares[0].iteration
        if k <= self.regions_iteration or any(b.iteration != k for b in shares):
            return
        self.regions_iteration = k
        try:
            fused = fusion.fuse([b.log_belief for b in shares])
            alloc = allocate(
                fusion.probabilities(fused), self.belief_grid, np.array([b.pose[:2] for b in shares]), self.allocation
            )
        except ValueError as exc:
            log.warning("no regions for iteration %d: %s", k, exc)
            return
        values = np.zeros(self.wire.free.size)
        values[self.wire.free.reshape(-1)] = alloc.labels + 1
        self._emit("/regions", "foxglove.Grid", self.grid(values, stamp_ns, field="region"), recv_ns, stamp_ns)

    def _state(self, msg: StateMessage, stamp_ns: int, recv_ns: int) -> None:
        r = msg.sender
        x, y, th = (float(v) for v in msg.pose[:3])
        trail = self.trails[r]
        moved = not trail or math.hypot(x - trail[-1][0], y - trail[-1][1]) >= TRAIL_STEP_M
        if moved and len(trail) < MAX_TRAIL_POINTS:
            trail.append((x, y))
        color = _color(r)
        ts = _stamp(stamp_ns)
        label = f"robot {r} · it {msg.iteration}" + (" · declared" if msg.status == "declared" else "")
        entities = [
            _robot_entity(r, x, y, th, label, color, ts, self.frame),
            _trajectory_entity(r, trail, color, ts, self.frame),
        ]
        gx, gy = (float(v) for v in msg.goal_xy[:2])
        deletions = []
        if math.isfinite(gx) and math.isfinite(gy):
            entities.append(_goal_entity(r, gx, gy, color, ts, self.frame))
            self.goals_shown.add(r)
        elif r in self.goals_shown:  # the robot has no goal any more: take its marker away
            self.goals_shown.discard(r)
            deletions.append(SceneEntityDeletion(timestamp=ts, type=SceneEntityDeletionType.MatchingId, id=f"goal/{r}"))
        self._emit(
            "/scene", "foxglove.SceneUpdate", SceneUpdate(deletions=deletions, entities=entities), recv_ns, stamp_ns
        )

    def _result(self, msg: WorldResult, stamp_ns: int, recv_ns: int) -> None:
        first = self.source_xy is None
        self.source_xy = np.asarray(msg.source_xy, dtype=float)
        if not first:
            return  # the world re-sends its result until the robots leave
        sx, sy = (float(v) for v in self.source_xy)
        red = Color(r=0.9, g=0.1, b=0.1, a=1.0)
        ent = SceneEntity(
            timestamp=_stamp(stamp_ns),
            frame_id=self.frame,
            id="source",
            cylinders=[
                CylinderPrimitive(
                    pose=_pose(sx, sy, 0.0),
                    size=Vector3(x=0.3, y=0.3, z=0.6),
                    bottom_scale=1.0,
                    top_scale=0.0,
                    color=red,
                )
            ],
            texts=[
                TextPrimitive(
                    pose=_pose(sx, sy + 0.45, 0.0),
                    billboard=True,
                    font_size=14.0,
                    scale_invariant=True,
                    color=red,
                    text=f"true source ({sx + self.frame_origin_m[0]:.2f}, {sy + self.frame_origin_m[1]:.2f})",
                )
            ],
        )
        self._emit("/scene", "foxglove.SceneUpdate", SceneUpdate(entities=[ent]), recv_ns, stamp_ns)
        self.log_line(recv_ns, f"world result: {msg.ticks} ticks, true source at ({sx:.2f}, {sy:.2f}) m")

    def summary(self) -> dict:
        return {
            "messages": sum(self.count.values()),
            "bytes": sum(self.bytes.values()),
            "per_key": {k: self.count[k] for k in sorted(self.count)},
            "bytes_per_key": {k: self.bytes[k] for k in sorted(self.bytes)},
            "malformed": {k: self.malformed[k] for k in sorted(self.malformed)},
            "derived": {k: self.derived_count[k] for k in sorted(self.derived_count)},
            "errors": self.errors,
            "membership": self.membership,
        }


class LiveView:
    """The derived channels, served on a Foxglove WebSocket (foxglove-sdk) as they are written."""

    def __init__(self, port: int, host: str = "127.0.0.1"):
        import foxglove

        self._foxglove = foxglove
        self.ctx = foxglove.Context()
        self.server = foxglove.start_server(name="gsl-swarm", host=host, port=port, context=self.ctx)
        self.channels = {}

    @property
    def port(self) -> int:
        return self.server.port

    def log(self, topic: str, schema: str, msg, t_ns: int) -> None:
        ch = self.channels.get(topic)
        if ch is None:
            from foxglove.channels import GridChannel, LogChannel, SceneUpdateChannel

            cls = {
                "foxglove.Grid": GridChannel,
                "foxglove.SceneUpdate": SceneUpdateChannel,
                "foxglove.Log": LogChannel,
            }[schema]
            ch = self.channels[topic] = cls(topic, context=self.ctx)
        ch.log(msg, log_time=t_ns)

    def stop(self) -> None:
        self.server.stop()


def _stamp(t_ns: int):
    return Timestamp(sec=int(t_ns // 1_000_000_000), nsec=int(t_ns % 1_000_000_000))


def _frame_origin(config) -> tuple[float, float]:
    """The map frame's offset of the mission's truth map (MapSpec.frame_origin_m)."""
    from world.maps import resolve_map

    return resolve_map(config.map).frame_origin_m


def _pose(x: float, y: float, theta: float):
    return Pose(
        position=Vector3(x=x, y=y, z=0.0),
        orientation=Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2)),
    )


def _color(r: int, alpha: float = 1.0):
    red, green, blue = _PALETTE[r % len(_PALETTE)]
    return Color(r=red, g=green, b=blue, a=alpha)


def _robot_entity(r: int, x: float, y: float, th: float, label: str, color, ts, frame: str = FRAME) -> SceneEntity:
    """Robot ``r`` at pose (x, y, th): an arrow, a sphere and a label."""
    return SceneEntity(
        timestamp=ts,
        frame_id=frame,
        id=f"robot/{r}",
        arrows=[
            ArrowPrimitive(
                pose=_pose(x, y, th),
                shaft_length=0.25,
                shaft_diameter=0.08,
                head_length=0.12,
                head_diameter=0.18,
                color=color,
            )
        ],
        spheres=[SpherePrimitive(pose=_pose(x, y, 0.0), size=Vector3(x=0.25, y=0.25, z=0.25), color=color)],
        texts=[
            TextPrimitive(
                pose=_pose(x, y + 0.35, 0.0),
                billboard=True,
                font_size=14.0,
                scale_invariant=True,
                color=color,
                text=label,
            )
        ],
    )


def _trajectory_entity(r: int, trail: list[tuple[float, float]], color, ts, frame: str = FRAME) -> SceneEntity:
    """Robot ``r``'s trail as a line strip."""
    return SceneEntity(
        timestamp=ts,
        frame_id=frame,
        id=f"trajectory/{r}",
        lines=[
            LinePrimitive(
                type=LinePrimitiveLineType.LineStrip,
                pose=_pose(0.0, 0.0, 0.0),
                thickness=0.04,
                points=[Point3(x=px, y=py, z=0.0) for px, py in trail],
                color=color,
            )
        ],
    )


def _goal_entity(r: int, gx: float, gy: float, color, ts, frame: str = FRAME) -> SceneEntity:
    """Robot ``r``'s goal at (gx, gy): a translucent sphere and a label."""
    return SceneEntity(
        timestamp=ts,
        frame_id=frame,
        id=f"goal/{r}",
        spheres=[SpherePrimitive(pose=_pose(gx, gy, 0.0), size=Vector3(x=0.15, y=0.15, z=0.15), color=_color(r, 0.6))],
        texts=[
            TextPrimitive(
                pose=_pose(gx, gy + 0.25, 0.0),
                billboard=True,
                font_size=11.0,
                scale_invariant=True,
                color=color,
                text=f"goal {r}",
            )
        ],
    )


# ---------------------------------------------------------------------------------- process
def record_main(argv: list[str] | None = None) -> int:
    """swarm-record: subscribe to gsl/** and write every message, plus Foxglove views, into one MCAP file."""
    from tools.mission import mission_wire

    args = build_record_parser().parse_args(argv)
    global log
    log = setup_logging(args.log_name, args.log_level)
    try:
        config, settings, keys, grid = _mission_of(args)
    except GslError as exc:
        print(f"swarm-record: {exc}", file=sys.stderr)
        return 2
    wire = mission_wire(config, grid, keys)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    stop = _stop_on_signals()
    inbox = _Inbox()
    metadata = _run_metadata(config, grid, args.prefix, keys, settings, time.time_ns())
    live = None
    if args.live:
        try:
            live = LiveView(args.port)
        except Exception as exc:  # noqa: BLE001 - foxglove-sdk raises its own error when the port is taken
            log.error("cannot serve the live Foxglove view on 127.0.0.1:%d: %s", args.port, exc)
            return 1
        log.info("live Foxglove view on ws://127.0.0.1:%d", live.port)
    with open(out, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD, chunk_size=args.chunk_kib * 1024)
        writer.start(profile="", library=LIBRARY)
        writer.add_metadata("run", metadata)
        try:
            regions = method_class(config.method).regions  # the robots' allocation, redone here
            rec = Recorder(
                writer,
                wire,
                grid.shape,
                grid.cell_size_m,
                config.robots,
                live,
                grid=grid,
                allocation=config.robot.allocation if regions else None,
                frame_origin_m=_frame_origin(config),
            )
            failed = _record_until_stopped(rec, inbox, stop, settings, keys, config, out)
            _drain(rec, inbox)  # what the callbacks queued before the close
            summary = rec.summary()
            summary["queue_overflows"] = inbox.overflows
            summary["stop_time_ns"] = time.time_ns()
            writer.add_metadata("summary", {k: v if isinstance(v, str) else json.dumps(v) for k, v in summary.items()})
        finally:
            writer.finish()
            if live is not None:
                live.stop()
    if failed is not None:
        log.error("%s", failed)
        return 1
    if inbox.overflows:
        log.warning("%d samples lost: the recorder's queue (%d) was full", inbox.overflows, QUEUE_LIMIT)
    per_key = ", ".join(f"{k}={n}" for k, n in summary["per_key"].items())
    log.info(
        "wrote %d messages (%d payload bytes, %d malformed) to %s (%d bytes): %s",
        summary["messages"],
        summary["bytes"],
        sum(summary["malformed"].values()),
        out,
        out.stat().st_size,
        per_key or "nothing",
    )
    return 0


def build_record_parser() -> ArgumentParser:
    """The command line of swarm-record: the file, the live view, the mission and Zenoh flags."""
    from tools.mission import add_role_arguments

    parser = ArgumentParser(prog="swarm-record", description=record_main.__doc__)
    parser.add_argument(
        "--out",
        required=True,
        type=out_folder("mission.mcap"),
        metavar="DIR",
        help="folder of the MCAP file mission.mcap (a path ending in .mcap: that file)",
    )
    parser.add_argument("--live", action="store_true", help="also serve a live Foxglove view (WebSocket)")
    parser.add_argument("--port", type=int, default=8765, help="port of the live view (127.0.0.1)")
    parser.add_argument("--chunk-kib", type=int, default=1024, help="MCAP chunk size (zstd-compressed)")
    add_role_arguments(parser)
    add_zenoh_arguments(parser)
    parser.add_argument("--log-name", default="record", help=argparse.SUPPRESS)
    return parser


def _mission_of(args: argparse.Namespace):
    """(mission config, Zenoh settings, keys, belief grid) from the flags; raises GslError."""
    from knowledge.build import belief_grid
    from tools.mission import mission_from_args
    from world.maps import resolve_map

    config = mission_from_args(args)
    settings = settings_from_args(args)
    keys = Keys(args.prefix)
    spec = resolve_map(config.map)
    grid = belief_grid(spec, config.belief_cell_m)
    return config, settings, keys, grid


def _stop_on_signals() -> threading.Event:
    """An event that SIGTERM and SIGINT set."""
    stop = threading.Event()

    def on_signal(signum, frame):
        stop.set()

    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, on_signal)
    return stop


def _run_metadata(config, grid: BeliefGrid, prefix: str, keys: Keys, settings, start_ns: int) -> dict[str, str]:
    """The ``run`` metadata record: mission, versions, start time, Zenoh settings."""
    return {
        "mission": json.dumps(asdict(config), default=str),
        "map": config.map,
        "robots": str(config.robots),
        "method": config.method,
        "sensors": config.sensors,
        "seed": str(config.seed),
        "max_time_s": repr(config.max_time_s),
        "belief_codec": config.belief_codec,
        "belief_shape": json.dumps(list(grid.shape)),
        "belief_cell_m": repr(grid.cell_size_m),
        "belief_candidates": candidate_mask_text(grid.free),
        "belief_candidates_format": CANDIDATES_FORMAT,
        "belief_candidates_count": str(grid.n_candidates),
        "prefix": prefix,
        "subscribed": keys.everything,
        "start_time_ns": str(start_ns),
        "start_time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(start_ns / 1e9)),
        "gsl_swarm_version": _version("gsl-swarm"),
        "zenoh_version": _version("eclipse-zenoh"),
        "mcap_version": _version("mcap"),
        "foxglove_sdk_version": _version("foxglove-sdk"),
        "python_version": platform.python_version(),
        "host": platform.node(),
        "zenoh_mode": str(settings.mode),
        "zenoh_connect": ",".join(settings.connect),
        "zenoh_listen": ",".join(settings.listen),
    }


class _Inbox:
    """The bounded queue between the Zenoh callbacks (which only put on it) and the main loop;
    a sample that finds it full is counted in ``overflows``."""

    def __init__(self):
        self.events: queue.Queue = queue.Queue(maxsize=QUEUE_LIMIT)
        self.overflows = 0

    def put(self, item) -> None:
        try:
            self.events.put_nowait(item)
        except queue.Full:
            self.overflows += 1

    def on_sample(self, sample) -> None:
        self.put(("sample", str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))

    def on_alive(self, sample) -> None:
        self.put(("alive", str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT, time.time_ns()))


def _record_until_stopped(
    rec: Recorder, inbox: _Inbox, stop: threading.Event, settings, keys: Keys, config, out: Path
) -> ConnectionError | None:
    """Open the session, subscribe, and hand every queued event to ``rec`` until ``stop`` is set.
    Returns the error when the session could not be opened (then nothing is subscribed)."""
    failed = None
    try:
        session = open_session(settings, what="swarm-record")
    except ConnectionError as exc:
        failed = exc
        stop.set()
        session = contextlib.nullcontext()
    with session:
        subs = (
            []
            if failed
            else [
                session.declare_subscriber(keys.everything, inbox.on_sample),
                session.liveliness().declare_subscriber(keys.alive("*"), inbox.on_alive, history=True),
            ]
        )
        if not failed:
            log.info(
                "recording %s into %s (map %s, %d robots, seed %d): ready",
                keys.everything,
                out,
                config.map,
                config.robots,
                config.seed,
            )
        try:
            while not stop.is_set():
                try:
                    item = inbox.events.get(timeout=0.2)
                except queue.Empty:
                    continue
                _handle(rec, item)
        finally:
            for sub in subs:
                sub.undeclare()
    return failed


def _drain(rec: Recorder, inbox: _Inbox) -> None:
    """Hand ``rec`` whatever is still queued."""
    while True:
        try:
            _handle(rec, inbox.events.get_nowait())
        except queue.Empty:
            break


def _handle(rec: Recorder, item) -> None:
    try:
        if item[0] == "sample":
            _, key, payload, t_ns = item
            rec.sample(key, payload, t_ns)
        else:
            _, key, present, t_ns = item
            rec.alive(key, present, t_ns)
    except Exception:  # noqa: BLE001 - a bug in a view must not end the recording
        rec.errors += 1
        log.exception("could not record %s on %s", item[0], item[1])


if __name__ == "__main__":
    sys.exit(record_main())
