"""The world's state machine (world/node/machine.py) driven through its public interface: scripted
events in, actions out, time from a fake clock. No Zenoh, no session, no sleeping: a fake
transport carries out the actions the way the adapter does and decodes what was published."""

from __future__ import annotations

import copy
import logging

import numpy as np
import pytest

from swarm.wire import ClockMessage, CommandMessage, ReportMessage, SenseReply, SenseRequest, Wire, WorldResult
from tools.mission import MissionConfig, build_world
from world.node import (
    CommandIn,
    PublishClock,
    PublishResult,
    Refuse,
    Reply,
    ReportIn,
    SenseQuery,
    Start,
    TokenChanged,
    WorldMachine,
    WorldTimeouts,
    checkpoint_mission,
    read_checkpoint,
)

CONFIG = MissionConfig(map="office", robots=3, seed=2)
TEAM = (0, 1, 2)
PERIOD = CONFIG.control_period_s


@pytest.fixture(scope="module")
def pristine(wind_cache_dir):
    spec, world = build_world(CONFIG, wind_cache_dir)
    return spec, world


@pytest.fixture
def world(pristine):
    return copy.deepcopy(pristine[1])


class FakeClock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


class FakeTransport:
    """Does what the adapter does with the machine's actions, and keeps them decoded: every clock
    and result published, every reply and refusal by the query's ticket."""

    def __init__(self, machine: WorldMachine, clock: FakeClock, wire: Wire):
        self.m, self.clock, self.wire, self.keys = machine, clock, wire, wire.keys
        self.clocks: list[ClockMessage] = []
        self.results: list[WorldResult] = []
        self.published: list[str] = []  # "clock" / "result", in order
        self.answers: dict[object, SenseReply | bytes] = {}
        self._seq = {r: 100 for r in TEAM}

    def carry_out(self, actions) -> None:
        for a in actions:
            if isinstance(a, PublishClock):
                self.clocks.append(self.wire.decode(self.keys.clock, a.payload))
                self.published.append("clock")
            elif isinstance(a, PublishResult):
                self.results.append(self.wire.decode(self.keys.world_result, a.payload))
                self.published.append("result")
            elif isinstance(a, Reply):
                self.answers[a.ticket] = self.wire.decode(a.key, a.payload)
            elif isinstance(a, Refuse):
                self.answers[a.ticket] = a.reason

    @property
    def wait_s(self) -> float:
        """How long the machine waits for an event before it wants a ``handle()`` (0: at once)."""
        assert self.m.wake_at is not None
        return self.m.wake_at - self.clock.t

    def settle(self) -> None:
        """``handle()`` while the machine has work to do at once (it just handed out a clock)."""
        while self.m.outcome is None and self.m.wake_at is not None and self.m.wake_at <= self.clock.t:
            self.carry_out(self.m.handle())

    def start(self) -> None:
        self.carry_out(self.m.handle(Start()))
        self.settle()

    def send(self, *events, idle: bool = True) -> None:
        """Events that arrived together: handled in order, then the machine goes on; ``idle``: no
        event comes after them (the adapter then calls ``handle()`` at once if the machine is due),
        else more are queued and go first."""
        self.carry_out(self.m.handle(*events))
        if idle:
            self.settle()

    def wait(self, seconds: float | None = None) -> None:
        """The machine's wait runs out (or ``seconds`` pass) with no event."""
        self.clock.t += self.wait_s if seconds is None else seconds
        self.carry_out(self.m.handle())
        self.settle()

    # ------------------------------------------------------------------ what robots send
    def _next(self, r: int) -> int:
        self._seq[r] += 1
        return self._seq[r]

    def token(self, r: int, present: bool = True) -> TokenChanged:
        return TokenChanged(self.keys.alive(r), present)

    def hello(self, r: int) -> CommandIn:
        return self.command(r, -1)

    def command(self, r: int, tick: int, sent=(), status="searching", cmd=(0.0, 0.0)) -> CommandIn:
        msg = CommandMessage(r, self._next(r), 0.0, tick, np.array(cmd, dtype=float), status, tuple(sent))
        return CommandIn(self.keys.cmd(r), self.wire.encode(msg))

    def query(self, r: int, tick: int, ticket: object) -> SenseQuery:
        msg = SenseRequest(r, self._next(r), 0.0, tick)
        return SenseQuery(self.keys.sense(r), self.wire.encode(msg), ticket)

    def report(self, r: int) -> ReportIn:
        msg = ReportMessage(r, self._next(r), 0.0, 3, False, np.zeros(2), 1.0, 3, 0, 0, 0)
        return ReportIn(self.keys.report(r), self.wire.encode(msg))


def machine_for(world, max_steps=100, tokens=TEAM, **kwargs) -> FakeTransport:
    """A machine for the team of three, started, robots ``tokens`` alive, every robot's hello in:
    tick 0's clock is out."""
    clock, wire = FakeClock(), Wire(None)
    machine = WorldMachine(
        world, wire, len(TEAM), PERIOD, max_steps, clock=clock, log=logging.getLogger("test.world"), **kwargs
    )
    t = FakeTransport(machine, clock, wire)
    t.start()
    t.send(*(t.token(r) for r in tokens), *(t.hello(r) for r in TEAM))
    return t


def commands_for(t: FakeTransport, tick: int, robots=TEAM, **kwargs) -> list[CommandIn]:
    return [t.command(r, tick, sent=(10 * tick + r,), **kwargs) for r in robots]


def same_reading(a: SenseReply, b: SenseReply) -> bool:
    return (
        a.robot_id == b.robot_id
        and a.tick == b.tick
        and np.array_equal(a.pose, b.pose)
        and np.array_equal(a.sample_t_s, b.sample_t_s)
        and np.array_equal(a.positions_m, b.positions_m)
        and np.array_equal(a.concentration_ppm, b.concentration_ppm)
    )


# --------------------------------------------------------------------------------- the start
def test_the_hello_phase_then_tick_0s_clock_with_every_live_robots_reading(world):
    clock, wire = FakeClock(), Wire(None)
    t = FakeTransport(WorldMachine(world, wire, 3, PERIOD, 100, clock=clock), clock, wire)
    t.start()
    assert 0 < t.wait_s <= 1.0 and t.clocks == []
    t.send(*(t.token(r) for r in TEAM), t.hello(0), t.hello(1), t.hello(1))
    t.wait()
    assert t.clocks == []  # robot 2 has not said hello
    poses = world.poses
    t.send(t.hello(2))
    assert len(t.clocks) == 1
    c = t.clocks[0]
    assert (c.tick, c.mode, c.done, c.expect, c.alive) == (0, "lockstep", False, {}, TEAM)
    assert sorted(c.readings) == list(TEAM)
    for r, reading in c.readings.items():
        assert reading.robot_id == r and reading.tick == 0 and reading.seq == c.seq  # the clock's number
        assert np.array_equal(reading.pose, poses[r])
    assert 0 < t.wait_s <= WorldTimeouts.republish_s


def test_a_team_that_does_not_say_hello_in_time_is_an_error(world):
    clock, wire = FakeClock(), Wire(None)
    t = FakeTransport(
        WorldMachine(world, wire, 3, PERIOD, 100, timeouts=WorldTimeouts(start_s=5.0), clock=clock), clock, wire
    )
    t.start()
    t.send(t.hello(0), t.hello(2))
    for _ in range(4):
        t.wait()
    with pytest.raises(TimeoutError, match=r"robots \[1\] did not say hello within 5 s"):
        t.wait()


# ------------------------------------------------------------------------------- lockstep
def test_a_command_from_every_live_robot_advances_the_tick_and_the_next_clock_expects_their_sent(world):
    t = machine_for(world)
    t_sim = world.t_s
    t.send(*commands_for(t, 0, robots=(0, 1)), t.command(2, 5), t.command(2, -1))  # a later tick, a hello
    assert len(t.clocks) == 1  # robot 2's command for tick 0 is not in
    t.send(t.command(2, 0, sent=(7, 8)))
    assert [c.tick for c in t.clocks] == [0, 1]
    assert t.clocks[1].expect == {0: (0,), 1: (1,), 2: (7, 8)}
    assert t.clocks[1].t_sim == pytest.approx(t_sim + PERIOD)
    t.send(*commands_for(t, 1))
    assert [c.tick for c in t.clocks] == [0, 1, 2] and t.clocks[2].expect == {0: (10,), 1: (11,), 2: (12,)}


def test_the_clock_is_resent_every_republish_s_while_the_world_waits(world):
    t = machine_for(world)
    waited = 0.0
    while len(t.clocks) < 3:
        waited += t.wait_s
        t.wait()
    assert waited == pytest.approx(2 * WorldTimeouts.republish_s)
    assert [c.tick for c in t.clocks] == [0, 0, 0] and len({c.seq for c in t.clocks}) == 3
    assert all(sorted(c.readings) == list(TEAM) for c in t.clocks)


def test_a_robot_silent_past_command_s_is_left_behind(world):
    t = machine_for(world, max_steps=3, timeouts=WorldTimeouts(command_s=2.0))
    t.send(*commands_for(t, 0, robots=(0, 1)))
    t.wait(1.9)
    assert {c.tick for c in t.clocks} == {0}
    while t.clocks[-1].tick == 0:
        t.wait()
    assert t.clock.t - 1000.0 == pytest.approx(2.0, abs=WorldTimeouts.republish_s)
    assert t.clocks[-1].tick == 1 and t.clocks[-1].alive == TEAM  # still alive, no longer waited for
    t.send(*commands_for(t, 1, robots=(0, 1)))
    assert t.clocks[-1].tick == 2
    t.send(*commands_for(t, 2, robots=(0, 1)))  # the last tick: the mission is over
    assert t.clocks[-1].done
    t.send(*(t.report(r) for r in TEAM), *(t.token(r, False) for r in TEAM))
    assert t.m.outcome.left_behind == [2] and t.m.outcome.ticks == 2


def test_a_robot_that_goes_away_is_not_waited_for_and_its_wheels_stop(world):
    t = machine_for(world)
    t.send(t.token(1, False), *commands_for(t, 0, robots=(0, 2)))
    assert t.clocks[-1].tick == 1 and t.clocks[-1].alive == (0, 2) and sorted(t.clocks[-1].readings) == [0, 2]


def test_a_robot_appearing_mid_tick_gets_its_reading_and_the_clock_goes_out_again_at_once(world):
    t = machine_for(world, tokens=(0, 2))
    first = t.clocks[0]
    assert first.alive == (0, 2) and sorted(first.readings) == [0, 2]
    pose = world.poses[1]
    t.send(t.token(1))  # no time passes: the clock is re-sent with its reading
    assert len(t.clocks) == 2
    again = t.clocks[1]
    assert again.tick == 0 and again.alive == TEAM and sorted(again.readings) == list(TEAM)
    assert again.readings[1].tick == 0 and np.array_equal(again.readings[1].pose, pose)
    assert all(same_reading(again.readings[r], first.readings[r]) for r in (0, 2))  # the others' are kept
    t.send(t.token(1))  # a second token event: not read again (that would drop samples)
    assert len(t.clocks) == 2
    t.send(*commands_for(t, 0, robots=(0, 2)))
    assert len(t.clocks) == 2  # the joiner is live: its command is awaited
    t.send(t.command(1, 0))
    assert t.clocks[-1].tick == 1 and sorted(t.clocks[-1].readings) == list(TEAM)


def test_no_reading_for_a_robot_that_appears_outside_a_tick(world):
    clock, wire = FakeClock(), Wire(None)
    t = FakeTransport(WorldMachine(world, wire, 3, PERIOD, 100, clock=clock), clock, wire)
    t.start()
    t.send(t.token(0), t.token(1), t.hello(0), t.hello(1))
    t.send(t.token(2))  # the hello phase: no tick runs, nothing is sent
    assert t.clocks == []
    t.send(t.token(2, False), t.hello(2))
    assert len(t.clocks) == 1 and sorted(t.clocks[0].readings) == [0, 1]
    t.send(*commands_for(t, 0, robots=(0, 1), status="declared"))  # the mission is over
    t.send(t.token(2))
    assert t.clocks[-1].alive == TEAM and all(c.done and c.readings == {} for c in t.clocks[1:])


def test_a_sensor_query_in_a_tick_returns_the_reading_of_the_clock(world):
    t = machine_for(world)
    pushed = t.clocks[0].readings[1]
    t.send(t.query(1, 0, "q1"), t.query(1, 0, "q2"))
    first, second = t.answers["q1"], t.answers["q2"]
    assert isinstance(first, SenseReply) and same_reading(first, pushed) and same_reading(second, pushed)
    assert first.seq > t.clocks[0].seq and second.seq > first.seq  # a reply is a message of its own
    assert t.m.queries == 2
    t.send(*commands_for(t, 0))
    t.send(t.query(1, 1, "q3"))
    assert same_reading(t.answers["q3"], t.clocks[-1].readings[1])


def test_malformed_payloads_are_counted_and_dropped(world):
    t = machine_for(world)
    before = len(t.clocks)
    wire, keys = t.wire, t.keys
    stranger = CommandMessage(7, 1, 0.0, 0, np.zeros(2), "searching", ())
    t.send(
        CommandIn(keys.cmd(0), b"\x00\xff garbage"),
        ReportIn(keys.report(1), b""),
        CommandIn(keys.cmd(7), wire.encode(stranger)),  # not of this team
        CommandIn(keys.cmd(1), wire.encode(CommandMessage(2, 1, 0.0, 0, np.zeros(2), "searching"))),  # not its key
        SenseQuery(keys.sense(0), b"\x92" * 10, "bad"),
        SenseQuery(keys.sense(9), None, "stranger"),
        TokenChanged("gsl/alive/x", True),
    )
    assert t.m.malformed == 6
    assert isinstance(t.answers["bad"], bytes) and isinstance(t.answers["stranger"], bytes)
    assert len(t.clocks) == before and t.clocks[-1].tick == 0 and t.m.live == set(TEAM)
    t.send(*commands_for(t, 0))
    assert t.clocks[-1].tick == 1  # nothing else changed


def test_the_gas_is_advanced_once_a_tick_and_only_while_no_event_is_queued(world):
    calls = []
    prepare = world.prepare_step
    world.prepare_step = lambda dt_s: (calls.append(dt_s), prepare(dt_s))
    clock, wire = FakeClock(), Wire(None)
    t = FakeTransport(WorldMachine(world, wire, 3, PERIOD, 100, clock=clock), clock, wire)
    t.start()
    t.send(*(t.token(r) for r in TEAM), *(t.hello(r) for r in TEAM), idle=False)
    assert len(t.clocks) == 1 and calls == []  # events are queued: they go first
    t.send(t.query(0, 0, "q"), idle=False)
    assert calls == []
    t.wait()
    assert calls == [PERIOD]
    t.wait()
    t.send(*commands_for(t, 0))
    assert calls == [PERIOD, PERIOD] and t.clocks[-1].tick == 1  # tick 1's, at once


# -------------------------------------------------------------------------------- the end
def test_all_declared_ends_the_mission_and_the_result_goes_out_after_the_reports(world):
    t = machine_for(world)
    t.send(*commands_for(t, 0), *commands_for(t, 1))  # tick 1's commands are for a tick not begun
    t.send(*commands_for(t, 1, status="declared"))
    assert t.clocks[-1].done and t.clocks[-1].tick == 1 and t.clocks[-1].readings == {} and t.results == []
    t.wait()
    t.send(t.report(0), t.report(1))
    assert t.results == [] and t.clocks[-1].done
    t.send(t.report(2))
    assert t.published[-1] == "result" and t.m.outcome is None  # until the robots have left
    result = t.results[0]
    assert result.ticks == 1 and result.trajectories.shape == (2, 3, 3)
    assert np.array_equal(result.source_xy, world.source_xy)
    t.wait()
    assert len(t.results) == 2
    t.send(*(t.token(r, False) for r in TEAM))
    assert t.m.outcome is not None and sorted(t.m.outcome.reports) == list(TEAM)
    assert t.m.outcome.ticks == 1 and t.m.outcome.left_behind == []
    assert "clock" not in t.published[t.published.index("result") :]


def test_the_result_goes_out_without_the_reports_that_do_not_come(world):
    t = machine_for(world, timeouts=WorldTimeouts(report_s=3.0))
    t.send(*commands_for(t, 0, status="declared"))
    t.send(t.report(0))
    while not t.results:
        t.wait()
    assert t.clock.t - 1000.0 == pytest.approx(3.0, abs=WorldTimeouts.republish_s)
    while t.m.outcome is None:  # the robots never leave: report_s more
        t.wait()
    assert sorted(t.m.outcome.reports) == [0]


def test_real_time_applies_each_robots_latest_command(world):
    reference = copy.deepcopy(world)
    t = machine_for(world, realtime_factor=2.0)
    c = t.clocks[0]
    assert (c.tick, c.mode, c.expect, c.readings) == (0, "realtime", {}, {})
    assert t.wait_s == pytest.approx(PERIOD / 2.0)
    t.send(t.command(0, 0, cmd=(0.3, 0.0)), t.command(0, 0, cmd=(0.2, 0.1)), t.command(1, 1, cmd=(0.3, 0.0)))
    assert len(t.clocks) == 1  # the wall clock, not the commands, sets the pace
    t.wait()
    assert t.clocks[-1].tick == 1
    reference.step(np.array([[0.2, 0.1], [0.0, 0.0], [0.0, 0.0]]), PERIOD)  # robot 1's was for a later tick
    assert np.array_equal(world.poses, reference.poses)
    t.send(
        t.command(1, 1, cmd=(0.3, 0.0)), t.command(0, 1, cmd=(0.1, 0.0)), t.command(0, 0, cmd=(0.0, 0.0))
    )  # a command for an older tick changes nothing
    t.wait()
    reference.step(np.array([[0.1, 0.0], [0.3, 0.0], [0.0, 0.0]]), PERIOD)
    assert np.array_equal(world.poses, reference.poses)
    t.send(t.query(2, 2, "q"), t.query(2, 2, "again"))
    assert len(t.answers["q"].sample_t_s) > 0 and len(t.answers["again"].sample_t_s) == 0  # no per-tick memory
    t.send(*commands_for(t, 2, status="declared"))
    t.wait()
    assert t.clocks[-1].done and t.clocks[-1].tick == 2


def test_real_time_and_checkpoints_do_not_mix(world, tmp_path):
    with pytest.raises(ValueError, match="lockstep runs only"):
        WorldMachine(world, Wire(None), 3, PERIOD, 10, realtime_factor=1.0, checkpoint=tmp_path / "c")
    with pytest.raises(ValueError, match="must be > 0"):
        WorldMachine(world, Wire(None), 3, PERIOD, 10, realtime_factor=0.0)


# ------------------------------------------------------------------------------ checkpoints
def _mission(spec, max_steps):
    return checkpoint_mission(spec.name, spec.content_hash(), CONFIG.seed, CONFIG.robots, PERIOD, max_steps)


def test_resume_from_a_checkpoint_continues_at_its_tick(world, pristine, tmp_path):
    spec = pristine[0]
    path = tmp_path / "world.ckpt"
    a = machine_for(world, checkpoint=path, mission=_mission(spec, 100))
    for tick in (0, 1):
        a.send(*commands_for(a, tick, cmd=(0.2, 0.1)))
    a.m.close()  # the file holds tick 2, written as its clock went out
    other = copy.deepcopy(pristine[1])
    state = read_checkpoint(path, _mission(spec, 100), other)
    assert state["tick"] == 2 and state["live"] == list(TEAM)
    at_2 = a.clocks[-1]
    a.send(*commands_for(a, 2, cmd=(0.2, 0.1)))  # the world that was not restarted goes on
    at_3 = a.clocks[-1]
    a.m.close()

    clock, wire = FakeClock(), Wire(None)
    b = FakeTransport(WorldMachine(other, wire, 3, PERIOD, 100, clock=clock, resume=state), clock, wire)
    b.start()
    b.send(b.token(0), b.token(1), b.query(0, 2, "early"))
    assert b.clocks == [] and b.answers["early"] == b"the world is resuming from a checkpoint; ask again"
    b.send(b.token(2))  # the checkpoint's live robots are back: clock 2 again
    resumed = b.clocks[0]
    assert (resumed.tick, resumed.expect, resumed.alive) == (2, at_2.expect, TEAM) and resumed.t_sim == at_2.t_sim
    assert resumed.seq == at_2.seq and all(same_reading(resumed.readings[r], at_2.readings[r]) for r in TEAM)
    b.send(*commands_for(b, 2, cmd=(0.2, 0.1)))
    assert b.clocks[-1].tick == 3 and b.clocks[-1].expect == at_3.expect
    assert all(same_reading(b.clocks[-1].readings[r], at_3.readings[r]) for r in TEAM)
    b.m.close()


def test_a_checkpoint_of_the_end_resumes_into_the_end_and_missing_robots_are_not_waited_for(world, pristine, tmp_path):
    spec = pristine[0]
    path = tmp_path / "world.ckpt"
    a = machine_for(world, checkpoint=path, mission=_mission(spec, 100))
    a.send(*commands_for(a, 0), *commands_for(a, 1, status="declared"))
    a.send(*commands_for(a, 1, status="declared"))
    a.m.close()
    other = copy.deepcopy(pristine[1])
    state = read_checkpoint(path, _mission(spec, 100), other)
    assert state["over"] and state["tick"] == 1
    clock, wire = FakeClock(), Wire(None)
    b = FakeTransport(
        WorldMachine(other, wire, 3, PERIOD, 100, timeouts=WorldTimeouts(resume_s=2.0), clock=clock, resume=state),
        clock,
        wire,
    )
    b.start()
    b.send(b.token(0), b.token(1))
    while not b.clocks:  # robot 2 does not come back: resumed without it
        b.wait()
    assert b.clock.t - 1000.0 == pytest.approx(2.0)
    assert b.clocks[0].done and b.clocks[0].tick == 1 and b.clocks[0].alive == (0, 1)
    b.send(b.report(0), b.report(1))
    assert b.results[0].ticks == 1 and b.results[0].trajectories.shape == (2, 3, 3)
