"""A radio of limited range (swarm/radio.py, docs/radio.md): who hears whom through walls, that a
message from beyond the range draws nothing from the link generator and is never asked for again,
and — in whole missions of the batch runtime — that relays carry shares over several hops while no
robot ever takes the same share twice."""

from __future__ import annotations

import collections
import math

import numpy as np
import pytest

from swarm import lockstep
from swarm.linkloss import ReceiverLinks
from swarm.node import machine as node_machine
from swarm.radio import IN_TOUCH_S, Radio, RelayBook, Walls
from swarm.recovery import RecoveryLinks, RecoveryRequest
from swarm.robot import Robot
from swarm.wire import LinkLossSpec, StateMessage
from tools.batch import run_mission
from tools.mission import MissionConfig, mission_walls
from world.maps import resolve_map

CELL = 0.1


def two_walls() -> Walls:
    """A 4 m x 1 m strip with walls one cell thick at x = 1 m and x = 3 m."""
    solid = np.zeros((10, 40), dtype=bool)
    solid[:, 10] = solid[:, 30] = True
    return Walls(solid, CELL)


def test_walls_are_counted_where_the_line_crosses_them():
    walls = two_walls()
    y = 0.55
    assert walls.crossed(np.array([0.2, y]), np.array([0.8, y])) == 0
    assert walls.crossed(np.array([0.2, y]), np.array([2.0, y])) == 1
    assert walls.crossed(np.array([0.2, y]), np.array([3.8, y])) == 2
    assert walls.crossed(np.array([3.8, y]), np.array([0.2, y])) == 2  # either way
    assert walls.crossed(np.array([1.05, y]), np.array([2.0, y])) == 1  # from inside a wall: that one
    # the warehouse's shelves: across one, and along the free aisle beside it
    spec = resolve_map("warehouse")
    shelf = spec.obstacles[0]
    cy, below = (shelf.y_min_m + shelf.y_max_m) / 2, shelf.y_min_m - 0.1
    truth = mission_walls(MissionConfig(map="warehouse"))
    assert truth.crossed(np.array([shelf.x_min_m - 0.3, cy]), np.array([shelf.x_max_m + 0.3, cy])) == 1
    assert truth.crossed(np.array([shelf.x_min_m - 0.3, below]), np.array([shelf.x_max_m + 0.3, below])) == 0


@pytest.mark.parametrize(
    ("factor", "b_x", "heard"),
    [
        (1.0, 2.9, True),  # walls do not matter: 2.7 m apart, within 3 m
        (1.0, 3.5, False),  # beyond 3 m
        (0.5, 1.5, True),  # one wall: 1.5 m of range, 1.3 m apart
        (0.5, 2.0, False),  # one wall: 1.8 m apart, beyond 1.5 m
        (0.5, 3.5, False),  # two walls: 0.75 m of range
        (0.0, 0.9, True),  # no wall between them
        (0.0, 1.3, False),  # nothing goes through a wall
    ],
)
def test_a_receiver_hears_a_sender_within_the_range_shortened_by_every_wall(factor, b_x, heard):
    radio = Radio(3.0, factor, two_walls())
    radio.set_positions({0: np.array([0.2, 0.55, 0.0]), 1: np.array([b_x, 0.55, 1.0])})
    assert radio.hears(0, 1) is heard and radio.hears(1, 0) is heard  # symmetric


def test_a_robot_whose_place_is_unknown_is_heard_and_positions_move_on():
    radio = Radio(1.0, 1.0, None)
    radio.set_positions({0: np.zeros(2)})
    assert radio.hears(0, 1)  # robot 1's place unknown (a real robot): the real radio decides
    radio.set_positions({1: np.array([5.0, 0.0])})
    assert not radio.hears(0, 1)
    radio.set_positions({1: np.array([0.5, 0.0])})  # it came closer: the last answer is not kept
    assert radio.hears(0, 1)
    assert Radio.from_spec(LinkLossSpec(), None) is None
    assert Radio.from_spec(LinkLossSpec(range_m=2.0, wall_factor=0.25), None) == Radio(2.0, 0.25, None)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"range_m": 0.0}, "positive"),
        ({"range_m": -1.0}, "positive"),
        ({"range_m": math.inf}, "positive"),
        ({"range_m": 2.0, "wall_factor": 1.5}, r"\[0, 1\]"),
        ({"wall_factor": -0.1}, r"\[0, 1\]"),
    ],
)
def test_a_bad_radio_specification_is_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LinkLossSpec(**kwargs)


def test_a_specification_with_a_range_is_not_lossless():
    assert LinkLossSpec().lossless and not LinkLossSpec(range_m=5.0).lossless


def state(sender: int, seq: int) -> StateMessage:
    return StateMessage(sender, seq, 1.0, 0, np.zeros(3), np.full(2, np.nan), "searching")


def test_an_unheard_message_draws_nothing_and_is_not_dropped():
    """The link generator's draws are those of the heard messages only, so turning a range on never
    shifts the loss drawn for the messages that are heard."""
    spec = LinkLossSpec(default=0.5)
    msgs = [state(s, q) for s in (1, 2, 3) for q in (1, 2, 3)]
    far = {2}
    with_range = ReceiverLinks(spec, 0, np.random.default_rng(4))
    delivered, dropped, unheard = lockstep.deliver(msgs, with_range, hears=lambda s: s not in far)
    alone = ReceiverLinks(spec, 0, np.random.default_rng(4))
    d2, x2, u2 = lockstep.deliver([m for m in msgs if m.sender not in far], alone)
    assert [m.sender for m in unheard] == [2, 2, 2] and u2 == []
    assert [(m.sender, m.seq) for m in delivered] == [(m.sender, m.seq) for m in d2]
    assert [(m.sender, m.seq) for m in dropped] == [(m.sender, m.seq) for m in x2]
    assert with_range.dropped == alone.dropped == len(dropped)


def test_a_recovery_request_to_a_peer_out_of_range_reaches_nobody_and_keeps_the_draws_aligned():
    reqs = [RecoveryRequest(1, "belief", 3), RecoveryRequest(2, "belief", 3), RecoveryRequest(1, "belief", 4)]
    plain = lockstep.recovery_plan(reqs, RecoveryLinks(LinkLossSpec(), 0, np.random.default_rng(1)), 5.0)
    ranged = lockstep.recovery_plan(
        reqs, RecoveryLinks(LinkLossSpec(), 0, np.random.default_rng(1)), 5.0, hears=lambda p: p != 2
    )
    assert [(a, b) for _, a, b in plain] == [(True, True)] * 3
    assert [(a, b) for _, a, b in ranged] == [(True, True), (False, False), (True, True)]


def test_the_relay_book_takes_the_first_copy_of_a_share_only():
    book = RelayBook(0)
    a, b = state(1, 5), state(1, 6)
    assert book.first(a) and not book.first(state(1, 5)) and book.first(b)
    assert book.duplicates == 1
    # a robot that restarted numbers from 1 again, later: not a copy of its earlier share
    assert book.first(StateMessage(1, 5, 9.0, 0, np.zeros(3), np.full(2, np.nan), "searching"))
    book.touch(2, 4.0)
    book.touch(2, 3.0)  # an old share relayed late does not move "last heard" back
    assert book.heard_at == {2: 4.0}


# ------------------------------------------------------------------------------- whole missions
@pytest.fixture
def spied(monkeypatch):
    """Every robot's inbox (origin, seq, t_sim) as the core took it, and the hops of every relay."""
    inboxes: dict[int, list[tuple[int, int, float]]] = collections.defaultdict(list)
    hops: collections.Counter = collections.Counter()
    step, relay = Robot.step, node_machine.RobotMachine._relay

    def spy_step(self, obs, inbox, alive=None, lost=()):
        inboxes[self.id] += [(m.sender, m.seq, m.t_sim) for m in inbox if type(m) in lockstep.SHARED_KINDS]
        return step(self, obs, inbox, alive, lost)

    def spy_relay(self, t_sim):
        hops.update(h for *_, h in self._to_relay if self.radio is not None)
        return relay(self, t_sim)

    monkeypatch.setattr(Robot, "step", spy_step)
    monkeypatch.setattr(node_machine.RobotMachine, "_relay", spy_relay)
    return inboxes, hops


def test_shares_go_over_several_hops_and_no_robot_takes_one_twice(spied, wind_cache_dir):
    inboxes, hops = spied
    config = MissionConfig(map="warehouse", robots=5, seed=1, max_time_s=200.0, link_range_m=2.0, link_wall_factor=0.5)
    record, _ = run_mission(config, cache_dir=wind_cache_dir)
    radio = record["radio"]
    assert radio["unheard"] > 0 and radio["relays"] > 0 and radio["duplicates"] > 0
    assert max(hops) >= 3, hops  # a share crossed at least two relays before this one
    for rid, taken in inboxes.items():
        assert len(taken) == len(set(taken)), f"robot {rid} took a share twice"
        assert rid not in {origin for origin, _, _ in taken}
    assert record["link_range_m"] == 2.0 and record["link_wall_factor"] == 0.5


def test_a_radio_that_reaches_everywhere_changes_only_the_traffic(wind_cache_dir):
    """Every relay is then a copy of a share each robot heard directly: dropped, so the mission is
    the mission without a range; the relays show in the traffic only."""
    base = MissionConfig(map="lab", seed=3, max_time_s=150.0)
    plain, _ = run_mission(base, cache_dir=wind_cache_dir)
    wide, _ = run_mission(
        MissionConfig(map="lab", seed=3, max_time_s=150.0, link_range_m=50.0), cache_dir=wind_cache_dir
    )
    for key in ("declared_xy_m", "error_m", "iterations", "t_sim_s", "team_path_m", "final_entropy", "recovery"):
        assert wide[key] == plain[key], key
    radio = wide["radio"]
    assert radio["unheard"] == 0 and radio["relays"] > 0
    # each relay reaches every robot but its origin and its relayer as a copy (those of the last
    # tick, after the mission ended, reach nobody)
    assert 0 < radio["duplicates"] <= radio["relays"] * (base.robots - 2)
    assert wide["bytes_sent"]["total"] > plain["bytes_sent"]["total"]


def test_a_robot_waits_only_for_the_peers_it_is_in_touch_with(wind_cache_dir):
    """With a short range the team splits: a robot out of touch for IN_TOUCH_S is not waited for,
    so no iteration waits out the share timeout."""
    config = MissionConfig(map="office", seed=2, max_time_s=400.0, link_range_m=1.5, link_wall_factor=0.5)
    record, _ = run_mission(config, cache_dir=wind_cache_dir)
    assert record["radio"]["unheard"] > 0
    assert record["share_timeouts"] == 0
    assert config.robot.share_timeout_s > IN_TOUCH_S


def test_the_link_loss_tool_sets_a_radio():
    from swarm.errors import ConfigError
    from tools.linkloss_node import build_linkloss_parser, spec_from_args

    parse = build_linkloss_parser().parse_args
    assert spec_from_args(parse(["--range-m", "3", "--wall-factor", "0.5"])) == LinkLossSpec(
        range_m=3.0, wall_factor=0.5
    )
    assert spec_from_args(parse([])).range_m is None
    with pytest.raises(ConfigError, match="wall factor"):
        spec_from_args(parse(["--range-m", "3", "--wall-factor", "2"]))
