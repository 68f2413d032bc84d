"""docs/protocol.md against the code: its example decoder (§7) is run on our beliefs, its byte
dump (§3.1) is what we send, and the numbers it promises are the ones tested."""

from __future__ import annotations

import re

import numpy as np
import pytest
from wire_helpers import CELL_M, DOCUMENTED_LOGKL_KL, ROOT, smooth_log_belief

import swarm.wire.codecs as codecs
from swarm.wire import BELIEF_CODECS, KL_LADDER, BeliefMessage, Keys, SenseRequest, Wire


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


def protocol_text() -> str:
    return (ROOT / "docs" / "protocol.md").read_text()


def test_the_documented_kl_bound_is_the_tested_one():
    """§4 promises KL ≤ 8·10⁻⁷ per logkl message (in its steps and its guarantees): the number
    the codec tests assert, and no looser than the implementation's target."""
    text = protocol_text()
    assert text.count("KL(b ‖ b̂) ≤ 8·10⁻⁷") == 2 and "KL 8·10⁻⁷" in text
    assert DOCUMENTED_LOGKL_KL == 8e-7 and codecs.KL_TARGET <= DOCUMENTED_LOGKL_KL


def test_the_documented_logkl_formulas_are_the_code():
    """§4 writes d(q) with log1p (bit-exact) and says the literal ln(1 − x) is not; §7's
    ``logkl_depths`` is bit-identical to the decoder on every step of the ladder, levels up to
    2^22; d_s with numpy's log equals the decoder's (math.log) on every step."""
    text = protocol_text()
    assert "`d(q) = −K·log1p(−min(q, u_s)·s0/K)`" in text and "`u(d) = (K/s0)·(−expm1(−d/K))`" in text
    assert "log1p form is the normative one" in text
    depths = documented_decoder()["logkl_depths"]
    q = np.unique(np.r_[np.arange(0, 5000), np.geomspace(1, 1 << 22, 4000).round()]).astype(np.float64)
    literal_differs = False
    for j in range(KL_LADDER[0], KL_LADDER[1] + 1):
        s0 = 2.0 ** (-j / 8)
        assert np.array_equal(depths(q, s0), codecs._kl_depths(q, s0)), j
        _, u_s = codecs._kl_breaks(s0)
        x = np.minimum(q, u_s) * s0 / 2.0
        literal_differs |= not np.array_equal(
            np.where(q <= u_s, -2.0 * np.log(1 - x), 0.0), np.where(q <= u_s, codecs._kl_depths(q, s0), 0.0)
        )
    assert literal_differs
