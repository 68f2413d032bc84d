"""The wire contract (docs/protocol.md): every Zenoh key, every message, and the belief codecs.

Messages are plain frozen dataclasses that the core produces and consumes; ``Wire`` turns them
into versioned msgpack bytes and back. Both runtimes go through ``Wire``: the Zenoh swarm on the
network, the batch runtime in memory, so a peer's belief is quantized the same way in both.

Decoding trusts nothing: version, message type against the key, sender against the key, every
field's type and range, array shapes and sizes, finiteness and the decompressed size are checked,
and any failure is a ``ProtocolError`` naming the key and the sender. ``docs/protocol.md`` gives
the byte-level format.

The modules, each importing only those above it:

- ``errors``, ``limits``: ProtocolError; the schema version and size limits;
- ``keys``: the key patterns and ``Keys`` (building and parsing keys under a run prefix);
- ``linkspec``, ``messages``: the link-loss specification and the message dataclasses;
- ``fields``, ``logbelief``: the checks of one field, and of a log-belief;
- ``codecs``: the belief codecs; ``delta``: delta beliefs (§4.1) on top of them;
- ``envelope``: msgpack (the only module that calls it), ``peek_fields`` for tools;
- ``spec``, ``registry``: what a message type is, and one ``MessageSpec`` per type;
- ``wire``: ``Wire``, driven by a registry of specs.
"""

from __future__ import annotations

from swarm.wire.codecs import (
    BELIEF_CODECS,
    DEFAULT_BELIEF_CODEC,
    KL_COMPAND_NATS,
    KL_LADDER,
    KL_MAX_DEPTH_NATS,
    KL_MAX_VALUE,
    KL_MEMO_SIZE,
    KL_STEP_CAP_NATS,
    KL_TARGET,
    KL_ZSTD_LEVEL,
    LOGU8_CLIP_NATS,
    ZSTD_LEVEL,
    decode_log_belief,
    encode_log_belief,
    roundtrip_log_belief,
)
from swarm.wire.delta import apply_delta, decode_delta, encode_delta, make_delta
from swarm.wire.envelope import belief_header_bytes, peek_fields
from swarm.wire.errors import ProtocolError
from swarm.wire.keys import KEY_PATTERNS, KeyPattern, Keys
from swarm.wire.limits import MAX_CELLS, MAX_PAYLOAD_BYTES, MAX_ROBOTS, MAX_SAMPLES, SCHEMA_VERSION
from swarm.wire.linkspec import LinkBurst, LinkLossSpec, Partition
from swarm.wire.logbelief import check_log_belief
from swarm.wire.messages import (
    CLOCK_MODES,
    GAS_UNITS,
    RECOVER_KINDS,
    STATUSES,
    TOOL_SENDER,
    WORLD_SENDER,
    BeliefDelta,
    BeliefMessage,
    BodyTruth,
    ClockMessage,
    CommandMessage,
    DriveCommand,
    GasAnswer,
    GasQuery,
    GasReadings,
    LinkLossMessage,
    MeasurementsMessage,
    Message,
    Odometry,
    RecoverRequest,
    RelayMessage,
    ReportMessage,
    SenseReply,
    SenseRequest,
    StateMessage,
    WindReadings,
    WorldResult,
)
from swarm.wire.registry import DEFAULT_REGISTRY, SPECS
from swarm.wire.shared import SharedDecodes
from swarm.wire.spec import KEY_ROBOT, TOOL, WORLD, Context, Field, MessageSpec, Registry, SenderRule
from swarm.wire.wire import Wire

__all__ = [
    "apply_delta",
    "decode_delta",
    "encode_delta",
    "make_delta",
    "BeliefDelta",
    "BELIEF_CODECS",
    "CLOCK_MODES",
    "GAS_UNITS",
    "RECOVER_KINDS",
    "DEFAULT_BELIEF_CODEC",
    "DEFAULT_REGISTRY",
    "KEY_PATTERNS",
    "KEY_ROBOT",
    "KL_COMPAND_NATS",
    "KL_LADDER",
    "KL_MAX_DEPTH_NATS",
    "KL_MAX_VALUE",
    "KL_MEMO_SIZE",
    "KL_STEP_CAP_NATS",
    "KL_TARGET",
    "KL_ZSTD_LEVEL",
    "LOGU8_CLIP_NATS",
    "MAX_CELLS",
    "MAX_PAYLOAD_BYTES",
    "MAX_ROBOTS",
    "MAX_SAMPLES",
    "SCHEMA_VERSION",
    "SPECS",
    "STATUSES",
    "TOOL",
    "TOOL_SENDER",
    "WORLD",
    "WORLD_SENDER",
    "ZSTD_LEVEL",
    "BeliefMessage",
    "WindReadings",
    "Odometry",
    "GasReadings",
    "GasQuery",
    "GasAnswer",
    "DriveCommand",
    "BodyTruth",
    "ClockMessage",
    "CommandMessage",
    "Context",
    "Field",
    "KeyPattern",
    "Keys",
    "LinkBurst",
    "LinkLossMessage",
    "LinkLossSpec",
    "MeasurementsMessage",
    "Message",
    "MessageSpec",
    "Partition",
    "ProtocolError",
    "Registry",
    "RecoverRequest",
    "RelayMessage",
    "ReportMessage",
    "SenderRule",
    "SenseReply",
    "SenseRequest",
    "StateMessage",
    "SharedDecodes",
    "Wire",
    "WorldResult",
    "belief_header_bytes",
    "check_log_belief",
    "decode_log_belief",
    "encode_log_belief",
    "peek_fields",
    "roundtrip_log_belief",
]
