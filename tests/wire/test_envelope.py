"""The msgpack envelope (swarm.wire.envelope): the one place that calls msgpack, and what tools
see of a payload without decoding it — under the same size limits as Wire.decode."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from wire_helpers import ROOT, make_wire, messages, pack

from swarm.wire import MAX_PAYLOAD_BYTES, belief_header_bytes, peek_fields


def test_peek_fields_gives_the_map_of_any_message():
    wire = make_wire()
    for msg in messages().values():
        payload = wire.encode(msg)
        d = peek_fields(payload)
        assert d is not None and d["seq"] == msg.seq and d["sender"] == msg.sender
        assert peek_fields(bytearray(payload)) == d and peek_fields(memoryview(payload)) == d
    assert peek_fields(pack({"seq": "not checked"})) == {"seq": "not checked"}  # not validated


@pytest.mark.parametrize(
    "payload",
    [
        b"",
        b"\xc1",
        pack([1, 2]),
        pack(1),
        pack(None),
        pack({"a": 1}) + b"\xc0",
        b"\xdf\xff\xff\xff\xff",
        pack({str(i): i for i in range(4097)}),
        pack({"s": "x" * 65537}),
        bytes(MAX_PAYLOAD_BYTES + 1),
        None,
        "text",
        np.zeros(3),
    ],
)
def test_peek_fields_refuses_what_the_decoder_refuses_to_parse(payload):
    assert peek_fields(payload) is None


def test_belief_header_bytes_is_the_message_without_its_belief_data():
    wire = make_wire("logkl-zstd")
    payload = wire.encode(messages()["belief"])
    fields = peek_fields(payload)
    data = len(fields["data"])
    prefix = 2 if data < 1 << 8 else 3 if data < 1 << 16 else 5  # msgpack bin 8 / 16 / 32
    assert belief_header_bytes(fields) - 2 + prefix + data == len(payload)
    without_bins = {k: v for k, v in fields.items() if not isinstance(v, bytes)}  # as swarm-report keeps them
    assert belief_header_bytes(without_bins) == belief_header_bytes(fields)


def test_only_the_wire_package_calls_msgpack():
    """DESIGN §4: swarm/wire/ is the contract; nothing else in swarm/, world/ or tools/ parses
    or packs payloads on its own (it would skip the decoder's limits)."""
    found = []
    for package in ("swarm", "world", "tools"):
        for path in sorted((ROOT / package).rglob("*.py")):
            if path.is_relative_to(ROOT / "swarm" / "wire"):
                continue
            if re.search(r"^\s*(import msgpack|from msgpack)", path.read_text(), re.MULTILINE):
                found.append(str(Path(path).relative_to(ROOT)))
    assert found == []
    wire_users = [p.name for p in (ROOT / "swarm" / "wire").glob("*.py") if "import msgpack" in p.read_text()]
    assert wire_users == ["envelope.py"]
