"""The world machine's silence timer (world/node/machine.py, ``WorldTimeouts.command_s``): the
team is left behind only after command_s without any new command, so a command that arrives late
in a tick, but in time, starts the count again for the robots still awaited. Driven with a fake
clock and a stand-in world (the machine reads only the world's clock, poses and sensings)."""

from __future__ import annotations

import logging

import numpy as np

from swarm.wire import CommandMessage, Wire
from world.node import CommandIn, PublishClock, Start, TokenChanged, WorldMachine, WorldTimeouts
from world.simulation import Sensing

TEAM = (0, 1, 2)
PERIOD_S = 0.2
COMMAND_S = 10.0


class StandInWorld:
    """What the machine asks of a world, with no gas and no physics: time advances by the step."""

    def __init__(self, robots: int):
        self.t_s = 0.0
        self.poses = np.zeros((robots, 3))
        self.source_xy = np.array([1.0, 1.0])
        self.path_length_m = np.zeros(robots)
        self.collisions = np.zeros(robots, dtype=np.int64)

    def sense(self, robot_id: int) -> Sensing:
        empty = np.zeros(0)
        return Sensing(
            robot_id, self.t_s, self.poses[robot_id].copy(), empty, np.zeros((0, 2)), empty, np.zeros((0, 2))
        )

    def prepare_step(self, dt_s: float) -> None:
        pass

    def step(self, commands: np.ndarray, dt_s: float) -> None:
        self.t_s += dt_s


class Driver:
    """Carries the machine's actions out and keeps the ticks of the clocks it published, and when
    each first went out."""

    def __init__(self):
        self.now_s = 1000.0
        self.wire = Wire(None)
        self.machine = WorldMachine(
            StandInWorld(len(TEAM)),
            self.wire,
            len(TEAM),
            PERIOD_S,
            100,
            timeouts=WorldTimeouts(command_s=COMMAND_S),
            clock=lambda: self.now_s,
            log=logging.getLogger("test.world.silence"),
        )
        self.ticks: list[int] = []
        self.first_at: dict[int, float] = {}
        self.seq = 0
        self.send(Start())
        self.send(*(TokenChanged(self.wire.keys.alive(r), True) for r in TEAM), *(self.command(r, -1) for r in TEAM))
        assert self.ticks == [0]

    def carry_out(self, actions) -> None:
        for a in actions:
            if isinstance(a, PublishClock):
                tick = self.wire.decode(self.wire.keys.clock, a.payload).tick
                self.ticks.append(tick)
                self.first_at.setdefault(tick, self.now_s)

    def settle(self) -> None:
        """``handle()`` while the machine has work to do at once (it just handed out a clock)."""
        m = self.machine
        while m.outcome is None and m.wake_at is not None and m.wake_at <= self.now_s:
            self.carry_out(m.handle())

    def command(self, r: int, tick: int) -> CommandIn:
        self.seq += 1
        msg = CommandMessage(r, self.seq, 0.0, tick, np.zeros(2), "searching", (self.seq,))
        return CommandIn(self.wire.keys.cmd(r), self.wire.encode(msg))

    def send(self, *events) -> None:
        """Events that arrived together, then the machine goes on."""
        self.carry_out(self.machine.handle(*events))
        self.settle()

    def wait_until(self, t_s: float) -> None:
        """No event comes until ``t_s`` (from the start, 1000 s on the clock): time passes in the
        machine's own waits."""
        end = 1000.0 + t_s
        while self.now_s < end - 1e-9 and self.machine.outcome is None:
            self.now_s = min(max(self.machine.wake_at, self.now_s), end)
            self.carry_out(self.machine.handle())
            self.settle()

    def first_clock_s(self, tick: int) -> float:
        """When the clock of ``tick`` first went out, in s from the start."""
        return self.first_at[tick] - 1000.0


def test_a_late_command_restarts_the_silence_count_for_the_robots_still_awaited():
    d = Driver()
    d.send(d.command(0, 0))
    d.wait_until(0.8 * COMMAND_S)
    d.send(d.command(1, 0))  # late, but in time: the count starts again from here
    d.wait_until(1.5 * COMMAND_S)  # past command_s from the clock, not from robot 1's command
    assert d.ticks[-1] == 0, "robot 2 was left behind although a command came in under command_s ago"
    d.send(d.command(2, 0))
    assert d.ticks[-1] == 1 and d.first_clock_s(1) == 1.5 * COMMAND_S
    assert d.machine._left_behind == set()
    # the count runs from the last command in: robot 2 silent command_s after it is left behind
    d.wait_until(1.5 * COMMAND_S + 0.3 * COMMAND_S)
    d.send(d.command(0, 1), d.command(1, 1))
    d.wait_until(1.8 * COMMAND_S + COMMAND_S + 1.0)
    assert d.ticks[-1] == 2 and d.machine._left_behind == {2}
    assert abs(d.first_clock_s(2) - 2.8 * COMMAND_S) <= WorldTimeouts.republish_s + 1e-9


def test_without_any_command_the_team_is_left_behind_command_s_after_the_clock():
    d = Driver()
    d.wait_until(COMMAND_S - 0.1)
    assert d.ticks[-1] == 0
    d.wait_until(COMMAND_S + 1.0)
    assert d.machine._left_behind == set(TEAM)
    assert abs(d.first_clock_s(1) - COMMAND_S) <= WorldTimeouts.republish_s + 1e-9
