"""docs/protocol.md against the code: its example decoder (§7) is run on our beliefs, its byte
dump (§3.1) is what we send, and the numbers it promises are the ones tested."""

from __future__ import annotations

import re

import numpy as np
import pytest

from swarm.wire import BELIEF_CODECS, BeliefMessage, Keys, SenseRequest, Wire
from wire_helpers import CELL_M, ROOT, smooth_log_belief


def documented_decoder() -> dict:
    """Run the Python example of docs/protocol.md (the block after the decode-example marker)
    in a fresh namespace, so the spec and the code cannot drift apart."""
    text = (ROOT / "docs" / "protocol.md").read_text()
    found = re.search(r"<!-- decode-example -->\s*```python\n(.*?)```", text, re.DOTALL)
    assert found, "docs/protocol.md lost its decode example"
    source = found.group(1)
    assert "swarm" not in source
    assert re.findall(r"^import (\w+)", source, re.MULTILINE) == ["msgpack", "numpy", "zstandard"]
    namespace: dict = {}
    exec(compile(source, "docs/protocol.md", "exec"), namespace)
    return namespace


@pytest.mark.parametrize("codec", BELIEF_CODECS)
def test_documented_decoder_reads_our_beliefs(codec):
    decode_belief = documented_decoder()["decode_belief"]
    free = np.ones((20, 50), dtype=bool)
    free[5:8, 10:30] = False
    wire = Wire(free, CELL_M, codec, keys=Keys("lab/run7"))
    rng = np.random.default_rng(3)
    for span in (0.0, 3.0, 25.0, 48.0, 400.0):
        log_b = smooth_log_belief(rng, free.shape, span, free)
        log_b[rng.integers(0, log_b.size, 20)] = -np.inf
        msg = BeliefMessage(4, 9, 31.5, 6, np.array([2.5, 1.5, 0.5]), log_b)
        payload = wire.encode(msg)
        doc = decode_belief(payload)
        ours = wire.decode(wire.keys.belief(4), payload)
        full = np.full(free.size, -np.inf)
        full[free.reshape(-1)] = ours.log_belief
        assert doc["log_belief"].shape == (20, 50)
        assert np.array_equal(doc["log_belief"], full.reshape(20, 50))
        assert (doc["sender"], doc["seq"], doc["iteration"], doc["t_sim"], doc["cell_m"]) == (4, 9, 6, 31.5, CELL_M)
        assert doc["pose"] == [2.5, 1.5, 0.5]
        p = doc["probability"]
        assert p.shape == (20, 50) and abs(p.sum() - 1.0) < 1e-12 and np.all(p[~free] == 0)


def test_documented_byte_dump_is_what_we_send():
    text = (ROOT / "docs" / "protocol.md").read_text()
    found = re.search(r"<!-- bytes-example -->\s*```\n(.*?)```", text, re.DOTALL)
    assert found, "docs/protocol.md lost its byte dump"
    hex_bytes = []
    for line in found.group(1).splitlines():
        for token in line.split():
            if not re.fullmatch(r"[0-9a-f]{2}", token):
                break
            hex_bytes.append(token)
    documented = bytes.fromhex("".join(hex_bytes))
    assert documented == Wire().encode(SenseRequest(2, 16, 13.4, 67), stamp_ns=1_700_000_000_123_456_789)
    assert len(documented) == 71

