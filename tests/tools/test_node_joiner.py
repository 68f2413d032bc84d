"""A robot that appears during a lockstep tick gets its reading with a repeat of the clock, and
a joiner handed a clock whose tick the world leaves without it goes on with the later tick (the
intermittent CI failure of the restarted-robot test). The nodes are driven directly, without a
Zenoh session."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.protocol import WORLD_SENDER, ClockMessage, Keys, Wire
from swarm.robot_node import RobotNode, TickPassed
from tools.batch import MissionConfig, build_knowledge, build_robot, build_world, mission_wire
from world.world_node import WorldNode

CONFIG = MissionConfig(map="office", robots=3, seed=2)


def _world_node(cache_dir) -> WorldNode:
    _, world = build_world(CONFIG, cache_dir)
    node = WorldNode(world, Wire(None, keys=Keys()), None, CONFIG.robots, CONFIG.control_period_s, 100)
    node.live = {0, 2}
    node.tick = 7
    return node


def test_the_world_reads_a_robot_that_appears_during_a_tick_and_resends_the_clock(wind_cache_dir):
    node = _world_node(wind_cache_dir)
    node._take_readings()
    node._in_tick = True
    before = dict(node._readings)
    assert sorted(before) == [0, 2]
    node._handle(("alive", 1, True))
    assert 1 in node.live and node._republish
    reading = node._readings[1]
    assert reading.robot_id == 1 and reading.tick == 7 and reading.seq == 0
    assert np.array_equal(reading.pose, node.world.poses[1])
    assert all(node._readings[r] is before[r] for r in (0, 2))     # the others' readings are kept
    # a second token event for the same robot does not read it again (that would drop samples)
    node._republish = False
    node._handle(("alive", 1, True))
    assert node._readings[1] is reading and not node._republish


def test_no_reading_outside_a_tick(wind_cache_dir):
    node = _world_node(wind_cache_dir)          # hello phase, or between ticks: no tick running
    node._handle(("alive", 1, True))
    assert 1 in node.live and 1 not in node._readings and not node._republish


def test_the_robot_takes_its_reading_from_a_repeated_clock_of_its_tick(wind_cache_dir):
    knowledge = build_knowledge(CONFIG, wind_cache_dir)
    wire = mission_wire(CONFIG, knowledge.grid)
    node = RobotNode(build_robot(CONFIG, 1, knowledge), wire, None)
    world = _world_node(wind_cache_dir)
    world.live = {0, 1, 2}
    world._take_readings()

    def clock(tick, readings, done=False):
        return wire.encode(ClockMessage(WORLD_SENDER, 3, 1.4, tick, "lockstep", {}, done, (0, 1, 2), readings))

    assert node._reading_in_repeated_clock(7) is None               # no clock came
    node._clock_raw = clock(7, {r: world._readings[r] for r in (0, 2)})
    assert node._reading_in_repeated_clock(7) is None               # a repeat without this robot's reading
    assert node._clock_raw is not None
    node._clock_raw = clock(6, world._readings)
    assert node._reading_in_repeated_clock(7) is None               # an older repeat: not this tick's
    node._clock_raw = clock(8, world._readings)
    with pytest.raises(TickPassed, match="tick 7 passed; the world is at tick 8"):
        node._reading_in_repeated_clock(7)
    assert node._clock_raw is not None                              # the later clock stays for _next_clock
    node._clock_raw = clock(7, world._readings, done=True)
    assert node._reading_in_repeated_clock(7) is None
    node._clock_raw = clock(7, world._readings)
    reading = node._reading_in_repeated_clock(7)
    assert reading is not None and reading.robot_id == 1 and reading.tick == 7
    assert np.array_equal(reading.concentration_ppm, world._readings[1].concentration_ppm)
    assert node._clock_raw is None                                  # consumed: it held nothing else


def test_a_joiner_whose_tick_has_passed_goes_on_with_the_later_clock(wind_cache_dir):
    """The CI failure: the restarted robot got a repeat of clock k just before the world, not
    waiting for it (not live when k started), went on to k+1; its query for k got the reading of
    k+1 and it asked again for 30 s. Now it leaves tick k untouched and handles k+1."""
    knowledge = build_knowledge(CONFIG, wind_cache_dir)
    wire = mission_wire(CONFIG, knowledge.grid)
    node = RobotNode(build_robot(CONFIG, 1, knowledge), wire, None)
    world = _world_node(wind_cache_dir)
    world._take_readings()                      # robots 0 and 2: robot 1 is not live at tick 7
    stale = ClockMessage(WORLD_SENDER, 3, 1.4, 7, "lockstep", {0: (1,), 2: (1,)}, False, (0, 2), world._readings)
    world.tick = 8
    world.live = {0, 1, 2}
    world._take_readings()
    node._clock_raw = wire.encode(ClockMessage(WORLD_SENDER, 4, 1.6, 8, "lockstep", {}, False, (0, 1, 2),
                                               world._readings))
    node._tick(stale)                           # no session, no publishers: stepping would fail here
    assert node.tick == -1 and node.robot.iteration == 0 and node._sent_cmds == {}
    assert node._clock_raw is not None
