"""The receive-side link model: rates, precedence, partitions, bursts, determinism, parsing."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.linkloss import (
    LinkBurst,
    LinkLossSpec,
    Partition,
    ReceiverLinks,
    parse_burst,
    parse_links,
    parse_partitions,
    receiver_rng,
)
from swarm.wire import LinkLossMessage, ProtocolError, Wire


def rate(links: ReceiverLinks, sender: int, n: int = 20000, t: float = 0.0) -> float:
    return float(np.mean([links.delivers(sender, t) for _ in range(n)]))


def test_default_and_per_link_rates_with_precedence():
    spec = LinkLossSpec(default=0.1, links={"0->2": 0.5, "*->2": 0.9, "1->*": 0.0})
    rx = ReceiverLinks(spec, 2, np.random.default_rng(1))
    assert rate(rx, 0) == pytest.approx(0.5, abs=0.02)  # i->j beats *->j
    assert rate(rx, 1) == pytest.approx(0.1, abs=0.02)  # *->j beats i->*
    other = ReceiverLinks(spec, 3, np.random.default_rng(1))
    assert rate(other, 1) == 1.0  # 1->* = 0 applies to receiver 3
    assert rate(other, 0) == pytest.approx(0.9, abs=0.02)
    assert other.dropped == pytest.approx(0.1 * 20000, rel=0.1)


def test_lossless_spec_draws_nothing():
    rng = np.random.default_rng(5)
    rx = ReceiverLinks(LinkLossSpec(), 0, rng)
    assert all(rx.delivers(1, 0.0) for _ in range(100))
    assert rng.random() == np.random.default_rng(5).random()  # the generator was never touched


def test_partition_cuts_both_directions_only_in_its_window():
    spec = LinkLossSpec(partitions=(Partition((1,), 60.0, 120.0),))
    into_1 = ReceiverLinks(spec, 1, np.random.default_rng(0))
    into_0 = ReceiverLinks(spec, 0, np.random.default_rng(0))
    assert into_1.delivers(0, 59.9) and not into_1.delivers(0, 60.0) and not into_1.delivers(2, 119.9)
    assert into_1.delivers(0, 120.0)
    assert not into_0.delivers(1, 90.0) and into_0.delivers(2, 90.0)  # 0 and 2 are on the same side


def test_gilbert_elliott_bursts_have_the_expected_mean_loss_and_length():
    p_enter, p_leave = 0.05, 0.25
    rx = ReceiverLinks(LinkLossSpec(burst=LinkBurst(p_enter, p_leave, 1.0)), 0, np.random.default_rng(3))
    got = np.array([rx.delivers(1, 0.0) for _ in range(60000)])
    stationary_bad = p_enter / (p_enter + p_leave)
    assert 1 - got.mean() == pytest.approx(stationary_bad, abs=0.02)
    edges = np.diff(np.concatenate([[0], (~got).astype(int), [0]]))
    lengths = np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)  # runs of lost messages
    assert lengths.mean() == pytest.approx(1 / p_leave, rel=0.15)


def test_same_seed_same_drops_and_receivers_independent():
    spec = LinkLossSpec(default=0.3)
    a = [ReceiverLinks(spec, 1, receiver_rng(7, 1)).delivers(0, 0.0) for _ in range(1)]
    r1 = ReceiverLinks(spec, 1, receiver_rng(7, 1))
    r1b = ReceiverLinks(spec, 1, receiver_rng(7, 1))
    r2 = ReceiverLinks(spec, 2, receiver_rng(7, 2))
    s1 = [r1.delivers(0, 0.0) for _ in range(200)]
    assert s1 == [r1b.delivers(0, 0.0) for _ in range(200)]
    assert s1 != [r2.delivers(0, 0.0) for _ in range(200)]
    assert a[0] == s1[0]


def test_parsers_and_their_errors():
    assert parse_links(["0->2=0.5", "*->1=1"]) == {"0->2": 0.5, "*->1": 1.0}
    assert parse_partitions("0,1@30-90; 2@100-160") == (Partition((0, 1), 30.0, 90.0), Partition((2,), 100.0, 160.0))
    assert parse_burst("0.05,0.3") == LinkBurst(0.05, 0.3, 1.0) and parse_burst("") is None
    for bad, fn in (("0-2=0.5", lambda t: parse_links([t])), ("1@60", parse_partitions), ("0.1", parse_burst)):
        with pytest.raises(ValueError, match="must look like"):
            fn(bad)
    with pytest.raises(ValueError):
        Partition((1,), 100.0, 50.0)
    with pytest.raises(ValueError):
        LinkLossSpec(default=1.5)


def test_spec_round_trips_on_the_wire_and_only_a_tool_may_send_it():
    spec = LinkLossSpec(0.2, {"0->1": 0.5}, (Partition((2,), 10.0, 70.0),), LinkBurst(0.1, 0.4, 0.8))
    wire = Wire()
    payload = wire.encode(LinkLossMessage(-2, 1, 0.0, spec))
    assert wire.decode("gsl/ctl/linkloss", payload).spec == spec
    forged = wire.encode(LinkLossMessage(1, 1, 0.0, spec))
    with pytest.raises(ProtocolError, match="may not publish"):
        wire.decode("gsl/ctl/linkloss", forged)
