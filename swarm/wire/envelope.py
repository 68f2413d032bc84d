"""The msgpack map around every message (docs/protocol.md §2, §6): packing, unpacking under the
decoder's size limits, and a look at a payload's fields without validating them (for tools that
record or count traffic). The only module of the project that calls msgpack."""

from __future__ import annotations

import msgpack

from swarm.wire.limits import MAX_ARRAY_LEN, MAX_MAP_LEN, MAX_PAYLOAD_BYTES, MAX_STR_BYTES


def pack(fields: dict) -> bytes:
    """The msgpack bytes of a message's map (str keys as str, bytes as bin)."""
    return msgpack.packb(fields, use_bin_type=True)


def unpack(payload: bytes | bytearray | memoryview) -> object:
    """The msgpack value of a whole payload, refusing containers beyond the limits of §6 before
    allocating them; raises whatever msgpack raises on garbage (or on bytes after the value)."""
    return msgpack.unpackb(
        bytes(payload),
        raw=False,
        strict_map_key=False,
        max_bin_len=MAX_PAYLOAD_BYTES,
        max_str_len=MAX_STR_BYTES,
        max_array_len=MAX_ARRAY_LEN,
        max_map_len=MAX_MAP_LEN,
    )


def peek_fields(payload: object) -> dict | None:
    """The map of a payload, not validated (any field may be missing or of any type), or None
    when the payload is not one msgpack map within the limits ``Wire.decode`` enforces."""
    if not isinstance(payload, (bytes, bytearray, memoryview)) or len(payload) > MAX_PAYLOAD_BYTES:
        return None
    try:
        d = unpack(payload)
    except Exception:  # noqa: BLE001 - msgpack raises many types on garbage; all mean "not msgpack"
        return None
    return d if isinstance(d, dict) else None


def belief_header_bytes(fields: dict) -> int:
    """The size of a belief message besides its belief data: its map packed with an empty
    ``data`` bin (``fields`` as ``peek_fields`` gives them, with or without their bins)."""
    return len(pack({**fields, "data": b""}))
