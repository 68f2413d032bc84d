"""The belief codecs (swarm.wire.codecs, docs/protocol.md §4): each codec's error bound, the
encoder's refusals, the loss on realistic beliefs, logkl's KL bound (the documented one) and its
extremes, and the per-thread step-search memo."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest
import zstandard
from hypothesis import given
from hypothesis import strategies as st
from wire_helpers import (
    CELL_M,
    DOCUMENTED_LOGKL_KL,
    FREE,
    FUZZ,
    N_CAND,
    assert_same,
    kl,
    make_wire,
    messages,
    smooth_log_belief,
    unpack,
)

import swarm.wire.codecs as codecs
from swarm.wire import (
    BELIEF_CODECS,
    KL_MAX_DEPTH_NATS,
    KL_STEP_CAP_NATS,
    LOGU8_CLIP_NATS,
    BeliefMessage,
    ProtocolError,
    Wire,
    decode_log_belief,
    encode_log_belief,
    roundtrip_log_belief,
)


@pytest.mark.parametrize("codec", BELIEF_CODECS)
def test_belief_round_trips_within_the_codec_bound(codec):
    wire = make_wire(codec)
    msg = messages()["belief"]
    back = wire.decode(wire.keys.belief(2), wire.encode(msg))
    assert_same(BeliefMessage(msg.sender, msg.seq, msg.t_sim, msg.iteration, msg.pose, back.log_belief), back)
    a, b = msg.log_belief, back.log_belief
    finite = np.isfinite(a)
    assert np.array_equal(np.isfinite(b), finite)  # -inf stays -inf, nothing else becomes it
    lmax, lmin = a[finite].max(), a[finite].min()
    if codec == "raw-f32":
        assert np.array_equal(b[finite], a[finite].astype(np.float32).astype(float))
    elif codec == "logu16-zstd":
        assert np.abs(b[finite] - a[finite]).max() <= (lmax - lmin) / 65534 / 2 * (1 + 1e-9)
    elif codec == "logkl-zstd":
        assert kl(a, b) <= DOCUMENTED_LOGKL_KL
        assert np.abs(b[finite] - a[finite]).max() <= KL_STEP_CAP_NATS / 2 * (1 + 1e-9)
    else:
        lo = lmax - LOGU8_CLIP_NATS
        kept = finite & (a >= lo)
        assert np.abs(b[kept] - a[kept]).max() <= LOGU8_CLIP_NATS / 254 / 2 * (1 + 1e-9)
        assert np.all(b[finite & (a < lo)] == pytest.approx(lo))


@pytest.mark.parametrize("codec", BELIEF_CODECS)
def test_belief_encoding_sends_the_full_grid_with_minus_inf_off_the_candidates(codec):
    wire = make_wire(codec)
    d = unpack(wire.encode(messages()["belief"]))
    assert d["shape"] == [6, 10] and d["cell_m"] == CELL_M and d["enc"] == codec
    full = decode_log_belief(d, FREE.size)
    assert np.isneginf(full[~FREE.reshape(-1)]).all()


def test_belief_constant_over_the_candidates_round_trips():
    wire = make_wire()
    msg = BeliefMessage(0, 1, 0.0, 0, np.zeros(3), np.full(N_CAND, -math.log(N_CAND)))
    back = wire.decode(wire.keys.belief(0), wire.encode(msg))
    assert np.array_equal(back.log_belief, msg.log_belief)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_encoder_refuses_nan_or_plus_inf_beliefs(bad):
    log_b = np.zeros(N_CAND)
    log_b[3] = bad
    with pytest.raises(ValueError):
        make_wire().encode(BeliefMessage(0, 1, 0.0, 0, np.zeros(3), log_b))
    with pytest.raises(ValueError):
        make_wire().encode(BeliefMessage(0, 1, 0.0, 0, np.zeros(3), np.full(N_CAND, -np.inf)))


def test_encoder_handles_a_subnormal_log_range_without_nan_levels():
    with np.errstate(all="raise"):
        for log_b in ([0.0, 5e-324], [0.0, 1e-320, -np.inf]):
            out = decode_log_belief(encode_log_belief(np.array(log_b)), len(log_b))
            assert np.array_equal(np.isfinite(out), np.isfinite(log_b))
            assert np.allclose(out[np.isfinite(out)], 0.0)


def test_logu16_kl_is_below_1e6_on_realistic_beliefs():
    rng = np.random.default_rng(7)
    free = np.ones((20, 50), dtype=bool)
    free[5:8, 10:30] = False
    free[12:20, 40:42] = False
    worst = 0.0
    for span in np.linspace(20.0, 50.0, 16):
        for _ in range(3):
            log_b = smooth_log_belief(rng, free.shape, span, free)
            wire = Wire(free, CELL_M, "logu16-zstd")
            back = wire.decode("gsl/belief/0", wire.encode(BeliefMessage(0, 1, 0.0, 0, np.zeros(3), log_b)))
            worst = max(worst, kl(log_b, back.log_belief))
    assert worst < 1e-6
    assert worst > 0.0  # it is lossy, just not by much


@FUZZ
@given(
    values_=st.lists(st.floats(-1e6, 1e6) | st.just(-np.inf), min_size=1, max_size=300),
    scale=st.sampled_from([1e-3, 1.0, 30.0, 1e4]),
)
def test_logu8_clip_never_vetoes_a_cell(values_, scale):
    """No decoded probability is zero where the sender's was not: clipping at lmax − 14 nats
    keeps every cell at least e^-14 of the peak."""
    log_b = np.array(values_) * scale
    if not np.isfinite(log_b).any():
        return
    out = decode_log_belief(encode_log_belief(log_b, "logu8-clip"), log_b.size)
    finite = np.isfinite(log_b)
    assert np.array_equal(np.isfinite(out), finite)
    p = np.exp(out[finite] - out[finite].max())
    assert np.all(p > 0) and np.all(p >= math.exp(-LOGU8_CLIP_NATS) * (1 - 1e-4))


@FUZZ
@given(
    values_=st.lists(st.floats(-1e6, 1e6) | st.just(-np.inf), min_size=1, max_size=300),
    codec=st.sampled_from(BELIEF_CODECS),
)
def test_codecs_keep_exactly_the_zero_cells(values_, codec):
    log_b = np.array(values_)
    if not np.isfinite(log_b).any():
        return
    out = decode_log_belief(encode_log_belief(log_b, codec), log_b.size)
    assert np.array_equal(np.isneginf(out), np.isneginf(log_b))
    assert np.isfinite(out[np.isfinite(log_b)]).all()


@FUZZ
@given(
    values_=st.lists(st.floats(-1e4, 1e4) | st.just(-np.inf), min_size=1, max_size=300),
    scale=st.sampled_from([1e-3, 1.0, 30.0, 1e3]),
)
def test_logkl_meets_its_kl_target_and_error_bound_whatever_the_belief(values_, scale):
    """logkl-zstd picks its step per message: KL below 8e-7 (so below the issue's 1e-6) and at
    most half a cap (0.5 nats) of error on any cell, so a product of experts keeps its vetoes."""
    log_b = np.array(values_) * scale
    finite = np.isfinite(log_b)
    if not finite.any():
        return
    out = decode_log_belief(encode_log_belief(log_b, "logkl-zstd"), log_b.size)
    assert np.array_equal(np.isfinite(out), finite)
    assert kl(log_b, out) <= DOCUMENTED_LOGKL_KL
    near = finite & (log_b >= log_b[finite].max() - KL_MAX_DEPTH_NATS)
    assert np.abs(out[near] - log_b[near]).max() <= KL_STEP_CAP_NATS / 2 * (1 + 1e-9)


@FUZZ
@given(seed=st.integers(0, 2**32 - 1), span=st.floats(1.0, 200.0), zeros=st.integers(0, 5))
def test_logkl_roundtrip_of_the_candidates_equals_the_wire(seed, span, zeros):
    """A robot fuses roundtrip_log_belief(its candidates); peers decode the full grid from the
    wire: the numbers must be identical, bit for bit (batch ≡ swarm rests on it)."""
    rng = np.random.default_rng(seed)
    log_b = smooth_log_belief(rng, FREE.shape, span, FREE)
    log_b[rng.choice(log_b.size, size=zeros, replace=False)] = -np.inf
    if not np.isfinite(log_b).any():
        return
    wire = make_wire("logkl-zstd")
    back = wire.decode(wire.keys.belief(2), wire.encode(BeliefMessage(2, 1, 0.0, 0, np.zeros(3), log_b)))
    assert np.array_equal(back.log_belief, roundtrip_log_belief(log_b, "logkl-zstd"))


def test_logkl_rejects_bad_step_width_and_sizes():
    wire = make_wire("logkl-zstd")
    good = unpack(wire.encode(messages()["belief"]))
    bad = {
        "step0 zero": {"step0": 0.0},
        "step0 above the cap": {"step0": 2.0},
        "step0 nan": {"step0": math.nan},
        "width 3": {"width": 3},
        "width str": {"width": "2"},
        "no step0": {"step0": None},
        "short data": {"data": zstandard.ZstdCompressor().compress(b"\x00" * (2 * FREE.size - 2))},
        "negative level": {
            "data": zstandard.ZstdCompressor().compress(
                np.array([1] + [0] * (FREE.size - 1), dtype="<u2").view(np.uint8).reshape(-1, 2).T.tobytes()
            )
        },
    }
    for what, change in bad.items():
        d = {**good, **change}
        if change.get("step0", 0) is None:
            del d["step0"]
        with pytest.raises(ProtocolError):
            wire.decode(wire.keys.belief(2), msgpack.packb(d, use_bin_type=True))
            pytest.fail(f"{what}: accepted")


def test_logkl_is_smaller_than_logu16_on_realistic_beliefs():
    rng = np.random.default_rng(11)
    free = np.ones((20, 50), dtype=bool)
    free[5:8, 10:30] = False
    sizes = {"logkl-zstd": 0, "logu16-zstd": 0}
    for span in np.linspace(20.0, 50.0, 8):
        log_b = smooth_log_belief(rng, free.shape, span, free)
        for codec in sizes:
            sizes[codec] += len(Wire(free, CELL_M, codec).encode(BeliefMessage(0, 1, 0.0, 0, np.zeros(3), log_b)))
    assert sizes["logkl-zstd"] < 0.75 * sizes["logu16-zstd"]


def test_logkl_step_search_runs_once_per_belief_and_gives_what_a_fresh_search_gives(monkeypatch):
    """The robot's roundtrip and the wire's encode of the same belief share one step search
    (a per-thread memo keyed by the finite values); a belief that differs anywhere is searched
    anew, and what comes out of the memo is what a search gives, read-only."""
    rng = np.random.default_rng(5)
    log_b = np.log(rng.dirichlet(np.full(600, 0.3)))
    log_b[::7] = -np.inf
    finite = np.isfinite(log_b)
    lmax = float(log_b[finite].max())
    searched = []
    real = codecs._kl_search

    def counting(exact, top):
        searched.append(exact.size)
        return real(exact, top)

    monkeypatch.setattr(codecs, "_kl_search", counting)
    monkeypatch.setattr(codecs._KL_MEMO, "results", {}, raising=False)
    first = codecs._kl_quantize(log_b, finite, lmax)
    again = roundtrip_log_belief(log_b)
    assert len(searched) == 1
    assert np.array_equal(again[finite], first[2]) and np.all(np.isneginf(again[~finite]))
    fresh = real(log_b[finite], lmax)
    assert first[0] == fresh[0] and np.array_equal(first[1], fresh[1]) and np.array_equal(first[2], fresh[2])
    assert not first[1].flags.writeable and not first[2].flags.writeable
    other = log_b.copy()
    other[3] -= 1e-9  # one cell, a nano-nat: searched again
    codecs._kl_quantize(other, finite, float(other[finite].max()))
    assert len(searched) == 2
    for k in range(codecs.KL_MEMO_SIZE + 1):  # the memo stays bounded
        shifted = log_b - 0.01 * (k + 1)
        codecs._kl_quantize(shifted, finite, float(shifted[finite].max()))
    assert len(codecs._KL_MEMO.results) == codecs.KL_MEMO_SIZE


# ------------------------------------------------------------------ what the encoder may emit
@FUZZ
@given(
    values_=st.lists(st.floats(allow_nan=False, allow_infinity=False) | st.just(-np.inf), min_size=1, max_size=200),
    shift=st.sampled_from([0.0, 1e15, -1e15, 1e22, -1e22, 1e300, -1e300]),
    codec=st.sampled_from(BELIEF_CODECS),
)
def test_whatever_the_encoder_emits_its_decoder_accepts(values_, shift, codec):
    """Any log-belief (any finite float64s, zeros): the encoder refuses it with a ValueError, or
    what it emits decodes — never a message its own decoder rejects (docs/protocol.md §4)."""
    log_b = np.array(values_) + shift
    if not np.isfinite(log_b).any():
        return
    try:
        fields = encode_log_belief(log_b, codec)
    except ValueError:
        return
    out = decode_log_belief(fields, log_b.size)
    assert np.array_equal(
        np.isneginf(out), np.isneginf(log_b) | (np.isneginf(log_b.astype(np.float32)) if codec == "raw-f32" else False)
    )
    if codec == "logkl-zstd":
        assert np.array_equal(out, roundtrip_log_belief(log_b, codec))


def deep_belief(rng: np.random.Generator, n_near: int, lmax: float = 0.0) -> np.ndarray:
    """Many cells within 40 nats of the peak, some as deep as logkl sends (2^20 nats) and deeper,
    and zeros: the widest dynamic range a log-belief can have."""
    near = lmax - rng.uniform(0.0, 40.0, n_near)
    near[0] = lmax
    deep = lmax - np.array([1e3, 2.0**20 - 1, 2.0**20, 2.0**20 + 1, 1e7, 1e300])
    return np.r_[near, deep, np.full(3, -np.inf)]


def levels_of(fields: dict, n: int) -> np.ndarray:
    """The grid values v = level + 1 of a one-row logkl message, as its decoder reads them."""
    raw = zstandard.ZstdDecompressor().decompress(fields["data"])
    z = np.frombuffer(raw, np.uint8).reshape(fields["width"], n).T.copy().view(f"<u{fields['width']}").reshape(-1)
    return codecs._planar_values(z, (1, n))


def test_logkl_sends_a_huge_dynamic_range_over_many_cells():
    """65 536 cells near the peak (the KL budget needs a fine step) and cells 2^20 nats down and
    beyond: the step search ends far from the steps whose levels the decoder refuses."""
    log_b = deep_belief(np.random.default_rng(3), 1 << 16)
    fields = encode_log_belief(log_b, "logkl-zstd")
    out = decode_log_belief(fields, log_b.size)
    assert kl(log_b, out) <= DOCUMENTED_LOGKL_KL
    assert np.array_equal(out, roundtrip_log_belief(log_b))
    assert levels_of(fields, log_b.size).max() <= codecs.KL_MAX_VALUE
    assert fields["step0"] > 2.0 ** (-164 / 8)  # j ≤ 164: even 2^20 nats down fits in 2^22 levels


def test_logkl_at_its_finest_step_still_sends_what_its_decoder_accepts(monkeypatch):
    """A search that no step satisfies ends on the finest step (j = 240 in KL_LADDER, 2^-30 nats):
    there a cell 2^20 nats down is level ~2^31, beyond the decoder's 2^22 (and beyond the uint32
    planes). The encoder then takes the finest step whose levels fit instead."""
    monkeypatch.setattr(codecs, "KL_TARGET", -1.0)  # no step meets it
    monkeypatch.setattr(codecs._KL_MEMO, "results", {}, raising=False)
    for log_b in (
        deep_belief(np.random.default_rng(4), 500),
        np.array([0.0, -1e-3, -np.inf]),
        np.array([5.0, 5.0 - 2.0**21]),
    ):
        fields = encode_log_belief(log_b, "logkl-zstd")
        out = decode_log_belief(fields, log_b.size)
        assert np.array_equal(np.isneginf(out), np.isneginf(log_b))
        assert np.array_equal(out, roundtrip_log_belief(log_b))
        v = levels_of(fields, log_b.size)
        assert v.max() <= codecs.KL_MAX_VALUE
        step0, deepest = fields["step0"], min(float(np.max(5.0 - log_b[np.isfinite(log_b)])), 2.0**20)
        finer = step0 * 2.0 ** (-1 / 8)
        assert step0 == 2.0 ** (-240 / 8) or codecs._kl_levels(np.array([deepest]), finer)[0] >= codecs.KL_MAX_VALUE
    # a belief shallow enough keeps the finest step itself
    fields = encode_log_belief(np.array([0.0, -1e-4]), "logkl-zstd")
    assert fields["step0"] == 2.0 ** (-240 / 8)


@pytest.mark.parametrize("shift", [1e15, -1e15, 1e22, -1e22, 3e25])
def test_logkl_sends_log_values_too_large_for_float64_steps(shift):
    """Log values so large that float64 rounds away the steps (lmax ± 1e22): the KL search then
    fails everywhere and used to emit levels beyond 2^22; the message must still decode, to what
    the sender fuses."""
    log_b = deep_belief(np.random.default_rng(5), 300, lmax=shift)
    fields = encode_log_belief(log_b, "logkl-zstd")
    out = decode_log_belief(fields, log_b.size)
    assert np.array_equal(out, roundtrip_log_belief(log_b))
    assert levels_of(fields, log_b.size).max() <= codecs.KL_MAX_VALUE


@pytest.mark.parametrize("codec", BELIEF_CODECS)
def test_a_range_beyond_float64_is_refused_or_clipped(codec):
    """lmax − lmin overflows float64: no decoder accepts such a range, so the encoder refuses it
    (logu8-clip sends the 14 nats below the peak, which always fit)."""
    log_b = np.array([1e308, -1e308, -np.inf])
    if codec == "logu8-clip":
        out = decode_log_belief(encode_log_belief(log_b, codec), 3)
        assert out[0] == 1e308 and np.isfinite(out[1]) and np.isneginf(out[2])
        return
    with pytest.raises(ValueError, match="range"):
        encode_log_belief(log_b, codec)
    if codec == "logkl-zstd":
        with pytest.raises(ValueError, match="range"):
            roundtrip_log_belief(log_b, codec)


@pytest.mark.parametrize("log_b", [[0.0, 1e39], [-1e39, -np.inf], [3.5e38]])
def test_raw_f32_refuses_what_float32_cannot_hold(log_b):
    """+inf (a value beyond float32) or no finite cell left after the cast: rejected by every
    decoder, so refused by the encoder. (Below −3.4e38 a cell becomes −inf: zero probability.)"""
    with pytest.raises(ValueError, match="float32"):
        encode_log_belief(np.array(log_b), "raw-f32")
    out = decode_log_belief(encode_log_belief(np.array([0.0, -1e39]), "raw-f32"), 2)
    assert out[0] == 0.0 and np.isneginf(out[1])
