"""The schema version and the size limits every decoder enforces (docs/protocol.md §6)."""

from __future__ import annotations

SCHEMA_VERSION = 1
MAX_PAYLOAD_BYTES = 16 << 20
MAX_CELLS = 1 << 20  # belief grid cells (up to ~24k in practice)
MAX_SAMPLES = 1 << 20  # readings or world samples in one message
MAX_ROBOTS = 4096
MAX_SEQS = 4096  # sequence numbers (or robot ids) in one list
MAX_PARTITIONS = 1024  # partitions in one link-loss specification
# msgpack containers: the unpacker refuses anything larger before allocating it
MAX_STR_BYTES = 1 << 16
MAX_ARRAY_LEN = 1 << 16
MAX_MAP_LEN = 1 << 12
