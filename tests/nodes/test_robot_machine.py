"""The robot node's state machine (swarm/node/machine.py) driven through its public interface:
scripted events in, actions out, a fake clock, a fake robot core that records what it was given.
No Zenoh, no sleeping (docs/protocol.md §5 is the protocol these tests walk through)."""

from __future__ import annotations

import logging
import subprocess
import sys

import numpy as np
import pytest

from swarm.node import (
    AliveChange,
    ClockSample,
    LinkLossSample,
    Log,
    NodeTimeouts,
    PeerSample,
    Publish,
    PublishCommand,
    Query,
    QueryDone,
    Recover,
    Recovered,
    RecoverQuery,
    RecoverReply,
    ResultSeen,
    RobotMachine,
    SenseFailed,
    SenseReplied,
    Start,
    TickPassed,
    WorldLost,
)
from swarm.recovery import RecoveryRequest
from swarm.robot import DECLARED, StepOutput
from swarm.wire import (
    TOOL_SENDER,
    WORLD_SENDER,
    BeliefMessage,
    ClockMessage,
    CommandMessage,
    Keys,
    LinkLossMessage,
    LinkLossSpec,
    RecoverRequest,
    RelayMessage,
    ReportMessage,
    SenseReply,
    SenseRequest,
    StateMessage,
    Wire,
)

TEAM = (0, 1, 2)
ME = 1
FREE = np.ones((2, 3), dtype=bool)  # a 6-cell belief grid, enough to put beliefs on the wire
LOG_B = np.log(np.full(6, 1 / 6))


class FakeClock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        self.t += dt


class FakeRobot:
    """What the machine needs of a ``Robot``; every step is recorded, and it shares one state
    message per step (and a belief every ``belief_every``-th step)."""

    def __init__(self, robot_id: int = ME, team: tuple[int, ...] = TEAM, declare_at: int | None = None):
        self.id, self.team = robot_id, team
        self.phase, self.iteration, self.history = "waiting", 0, []
        self.final_entropy_nats = 1.5
        self.messages_malformed = 0
        self.recovery_requests = 0
        self.requests: dict[int, list] = {}  # step number (1-based) -> recovery requests it makes
        self.beliefs: dict[int, int] = {}  # step number -> iteration of a belief it shares then
        self.steps: list[tuple] = []  # (obs, [(sender, seq)], alive)
        self._seq = 0
        self._declare_at = declare_at

    def step(self, obs, inbox, alive=None, lost=()) -> StepOutput:
        self.steps.append((obs, [(m.sender, m.seq) for m in inbox], alive))
        if self._declare_at is not None and len(self.steps) >= self._declare_at:
            self.phase = DECLARED
        self._seq += 1
        state = StateMessage(self.id, self._seq, obs.t_s, self.iteration, obs.pose, np.zeros(2), "searching")
        requests = self.requests.get(len(self.steps), [])
        self.recovery_requests += len(requests)
        outbox: list = [state]
        if len(self.steps) in self.beliefs:
            self._seq += 1
            outbox.append(BeliefMessage(self.id, self._seq, obs.t_s, self.beliefs[len(self.steps)], obs.pose, LOG_B))
        return StepOutput(np.array([0.1 * len(self.steps), 0.0]), outbox, requests)

    def live_team(self) -> tuple[int, ...]:
        return self.team

    def estimate(self):
        return np.array([1.0, 2.0]), self.phase == DECLARED

    def report(self, t_s, bytes_sent, messages_dropped) -> ReportMessage:
        self._seq += 1
        return ReportMessage(
            self.id,
            self._seq,
            t_s,
            self.iteration,
            self.phase == DECLARED,
            np.array([1.0, 2.0]),
            self.final_entropy_nats,
            0,
            bytes_sent,
            messages_dropped,
            self.messages_malformed,
        )


class Rig:
    """The machine with a fake transport: feeds events, keeps every action, decodes what went out."""

    def __init__(self, robot: FakeRobot | None = None, timeouts: NodeTimeouts | None = None, links=None):
        self.now = FakeClock()
        self.keys = Keys()
        self.wire = Wire(FREE, 1.0, keys=self.keys, clock=lambda: 7_000_000)
        self.robot = robot or FakeRobot()
        self.m = RobotMachine(
            self.robot, Wire(FREE, 1.0, keys=self.keys), timeouts or NodeTimeouts(), links, seed=3, now=self.now
        )
        self.actions: list = []
        self._world_seq = 0

    # ------------------------------------------------------------------ events in
    def feed(self, *events) -> list:
        out = self.m.handle(*events)
        self.actions += out
        return out

    def wait(self, dt: float) -> list:
        """Time passes with nothing arriving (the adapter calls ``handle()`` at ``wake_at``)."""
        self.now.advance(dt)
        return self.feed()

    def peer(self, sender: int, seq: int, t_sim: float = 0.0, recv_ns: int = 0) -> PeerSample:
        msg = StateMessage(sender, seq, t_sim, 0, np.zeros(3), np.zeros(2), "searching")
        return PeerSample(self.keys.state(sender), self.wire.encode(msg), recv_ns)

    def reading(self, tick: int, t_sim: float | None = None) -> SenseReply:
        t = 0.2 * tick if t_sim is None else t_sim
        return SenseReply(
            WORLD_SENDER,
            100 + tick,
            t,
            tick,
            ME,
            np.array([1.0, 1.0, 0.0]),
            np.array([t]),
            np.array([[1.0, 1.0]]),
            np.array([0.5 + tick]),
        )

    def clock(
        self, tick: int, expect=None, readings=(), done: bool = False, alive=TEAM, mode: str = "lockstep"
    ) -> ClockSample:
        self._world_seq += 1
        msg = ClockMessage(
            WORLD_SENDER,
            self._world_seq,
            0.2 * max(tick, 0),
            tick,
            mode,
            dict(expect or {}),
            done,
            tuple(alive),
            {ME: self.reading(tick)} if ME in readings else {},
        )
        return ClockSample(self.wire.encode(msg))

    def sense_reply(self, query: int, tick: int) -> SenseReplied:
        return SenseReplied(query, self.wire.encode(self.reading(tick)))

    def start(self) -> None:
        """Up to the first clock: every peer seen, a hello said."""
        self.feed(Start(), *(AliveChange(self.keys.alive(p), True) for p in TEAM if p != ME))
        assert self.m.phase == "hello"

    # --------------------------------------------------------------- actions out
    def sent(self, kind: str, since: int = 0) -> list:
        return [
            self.wire.decode(getattr(self.keys, kind)(ME), a.payload)
            for a in self.actions[since:]
            if (isinstance(a, Publish) and a.kind == kind) or (kind == "cmd" and isinstance(a, PublishCommand))
        ]

    def commands(self, since: int = 0) -> list[CommandMessage]:
        return self.sent("cmd", since)

    def queries(self, since: int = 0) -> list[Query]:
        return [a for a in self.actions[since:] if isinstance(a, Query)]

    def logs(self, level: int = logging.DEBUG) -> list[str]:
        return [a.text() for a in self.actions if isinstance(a, Log) and a.level >= level]


def handled_tick(rig: Rig, tick: int, **clock) -> None:
    """Hand the machine clock ``tick`` with its reading in it; it steps and commands."""
    n = len(rig.robot.steps)
    rig.feed(rig.clock(tick, readings=(ME,), **clock))
    assert len(rig.robot.steps) == n + 1 and rig.commands()[-1].tick == tick


# ------------------------------------------------------------------------------ start
def test_waits_for_every_peer_then_says_hello_until_the_first_clock():
    rig = Rig()
    rig.feed(Start(), AliveChange(rig.keys.alive(0), True))
    assert rig.m.phase == "peers" and rig.commands() == []
    assert rig.m.wake_at == rig.now() + NodeTimeouts().start_s
    rig.feed(AliveChange(rig.keys.alive(ME), True))  # its own token does not count
    assert rig.m.phase == "peers"
    rig.feed(AliveChange(rig.keys.alive(2), True))
    hello = rig.commands()
    assert len(hello) == 1 and hello[0].tick == -1 and hello[0].status == "searching" and hello[0].sent == ()
    assert "ready: subscribed, 2 peers alive; saying hello to the world" in rig.logs()
    assert rig.wait(0.3) == [] and rig.m.wake_at == pytest.approx(rig.now() + 0.2)
    rig.wait(0.2)
    rig.wait(0.5)
    hellos = rig.commands()
    assert [c.tick for c in hellos] == [-1, -1, -1] and len({c.seq for c in hellos}) == 3
    handled_tick(rig, 0)
    rig.wait(0.5)
    assert [c.tick for c in rig.commands()] == [-1, -1, -1, 0]  # no hello once the clock came


def test_a_robot_that_finds_the_clock_running_does_not_wait_for_its_peers():
    rig = Rig()
    rig.feed(Start(), rig.clock(5, expect={0: (9,)}, readings=(ME,)))
    assert [c.tick for c in rig.commands()] == [-1, 5]
    assert any("joining a running mission at tick 5" in line for line in rig.logs())


def test_peers_that_never_appear_or_a_world_that_never_clocks_end_the_robot():
    rig = Rig(timeouts=NodeTimeouts(start_s=5.0))
    rig.feed(Start())
    rig.wait(4.9)
    assert rig.m.exit_code is None
    rig.wait(0.1)
    assert rig.m.exit_code == 3 and rig.m.phase == "done"
    assert "peers [0, 2] did not appear within 5 s" in rig.logs(logging.ERROR)

    rig = Rig(timeouts=NodeTimeouts(start_s=2.0))
    rig.start()
    for _ in range(4):
        rig.wait(0.5)
    assert rig.m.exit_code is None
    rig.wait(0.5)
    assert rig.m.exit_code == 3 and "no clock from the world within 2 s" in rig.logs(logging.ERROR)
    assert len(rig.commands()) == 5  # a hello every 0.5 s until then


# ---------------------------------------------------------------------------- barrier
def test_the_barrier_delivers_exactly_the_expected_seqs_in_sender_seq_order():
    rig = Rig()
    rig.start()
    handled_tick(rig, 0)
    # tick 0's messages of the peers, out of order, and one that peer 0 already sent in tick 1
    rig.feed(rig.peer(2, 1), rig.peer(0, 3), rig.peer(0, 2))
    n = len(rig.actions)
    rig.feed(rig.clock(1, expect={0: (1, 2), 2: (1,), ME: (1,)}, readings=(ME,)))
    assert rig.m.phase == "barrier" and len(rig.robot.steps) == 1 and rig.commands(n) == []
    assert rig.m.wake_at == rig.now() + NodeTimeouts().barrier_s
    rig.wait(5.0)
    assert rig.m.phase == "barrier"
    rig.feed(rig.peer(0, 1))
    assert rig.robot.steps[-1][1] == [(0, 1), (0, 2), (2, 1)]  # (0, 3) waits for its tick
    assert rig.commands()[-1].tick == 1 and rig.m.messages_late == 0
    rig.feed(rig.peer(2, 2))
    handled_tick(rig, 2, expect={0: (3,), 2: (2,)})
    assert rig.robot.steps[-1][1] == [(0, 3), (2, 2)]
    handled_tick(rig, 3)
    assert rig.robot.steps[-1][1] == []
    assert rig.m.received == 5


def test_the_barrier_gives_up_on_missing_messages_and_skips_peers_that_left():
    rig = Rig(timeouts=NodeTimeouts(barrier_s=3.0))
    rig.start()
    handled_tick(rig, 0)
    rig.feed(rig.peer(0, 1))
    rig.feed(rig.clock(1, expect={0: (1, 2), 2: (1,)}, readings=(ME,)))
    rig.feed(AliveChange(rig.keys.alive(2), False))  # robot 2 left: not waited for any more
    assert "robot 2 left (liveliness token gone)" in rig.logs(logging.WARNING)
    assert rig.m.phase == "barrier"
    rig.wait(2.9)
    assert rig.m.phase == "barrier"
    rig.wait(0.1)
    assert rig.m.messages_late == 1 and rig.robot.steps[-1][1] == [(0, 1)]
    assert "tick 1: 1 expected messages still missing after 3.0 s: {0: [2]}" in rig.logs(logging.WARNING)
    rig.feed(rig.peer(0, 2))  # late: delivered with the next tick's
    rig.feed(rig.clock(2, expect={0: (3,)}, readings=(ME,)))
    assert rig.m.phase == "barrier"
    rig.feed(rig.peer(0, 3))
    assert rig.robot.steps[-1][1] == [(0, 2), (0, 3)]


def test_real_time_delivers_what_arrived_and_always_queries():
    rig = Rig()
    rig.start()
    rig.feed(rig.peer(0, 4), rig.peer(2, 1))
    rig.feed(rig.clock(0, expect={0: (9,)}, readings=(ME,), mode="realtime"))
    (q,) = rig.queries()  # the reading in a clock is for lockstep only
    rig.feed(rig.peer(0, 5))
    rig.feed(rig.sense_reply(q.query, 2))  # real time: a later reading is fine
    assert rig.robot.steps[-1][1] == [(0, 4), (2, 1)] and rig.commands()[-1].tick == 0
    assert rig.robot.steps[-1][0].t_s == pytest.approx(0.4)
    n = len(rig.actions)
    rig.feed(rig.clock(1, mode="realtime"))
    (q,) = rig.queries(n)
    rig.feed(rig.sense_reply(q.query, 1))
    assert rig.robot.steps[-1][1] == [(0, 5)]


# ---------------------------------------------------------------------------- sensing
def test_a_reading_in_the_clock_is_used_without_a_query():
    rig = Rig()
    rig.start()
    rig.feed(rig.clock(0, readings=(ME,), alive=(0, 2)))
    assert rig.queries() == []
    obs, inbox, alive = rig.robot.steps[0]
    reading = rig.reading(0)
    assert obs.t_s == reading.t_sim and np.array_equal(obs.pose, reading.pose)
    assert np.array_equal(obs.concentration_ppm, reading.concentration_ppm)
    assert np.array_equal(obs.positions_m, reading.positions_m) and np.array_equal(obs.sample_t_s, reading.sample_t_s)
    assert alive == frozenset({0, 1, 2})  # the clock's live set, and itself
    (state,) = rig.sent("state")
    (cmd,) = rig.commands()[1:]
    assert cmd.tick == 0 and cmd.sent == (state.seq,) and cmd.status == "searching"
    assert np.allclose(cmd.command, [0.1, 0.0])
    payload = next(a.payload for a in rig.actions if isinstance(a, Publish) and a.kind == "state")
    assert rig.m.bytes_sent == len(payload) * (len(TEAM) - 1)


def test_without_a_reading_in_the_clock_the_robot_queries_and_retries():
    rig = Rig(timeouts=NodeTimeouts(world_s=1.0))
    rig.start()
    handled_tick(rig, 2)
    rig.feed(rig.clock(3))
    (q,) = rig.queries()
    assert q.key == rig.keys.sense(ME) and q.timeout_s == NodeTimeouts().sense_s
    request = rig.wire.decode(q.key, q.payload)
    assert isinstance(request, SenseRequest) and request.tick == 3 and request.seq == q.query
    assert rig.m.awaiting_query == q.query and rig.m.wake_at is None
    rig.feed(
        SenseFailed(q.query, "resuming"), SenseReplied(q.query, b"\x00garbage"), rig.sense_reply(q.query, 2)
    )  # an older tick's reading: not this tick's
    assert "sensor query at tick 3 failed: resuming" in rig.logs(logging.WARNING)
    assert rig.m.messages_malformed == 1 and len(rig.robot.steps) == 1
    rig.feed(QueryDone(q.query))
    assert rig.m.awaiting_query is None and rig.m.wake_at == pytest.approx(rig.now() + 0.1)
    assert rig.wait(0.05) == [] and len(rig.queries()) == 1
    rig.wait(0.06)
    q2 = rig.queries()[-1]
    assert q2.query != q.query
    rig.feed(rig.sense_reply(q.query, 3))  # a reply of the old query: not waited for
    assert len(rig.robot.steps) == 1
    rig.feed(rig.sense_reply(q2.query, 3))
    assert len(rig.robot.steps) == 2 and rig.commands()[-1].tick == 3
    # a world that answers no query for world_s is lost
    rig.feed(rig.clock(4))
    q3 = rig.queries()[-1]
    rig.now.advance(0.6)
    rig.feed(QueryDone(q3.query))
    rig.wait(0.1)
    rig.now.advance(0.6)
    rig.feed(QueryDone(rig.queries()[-1].query))
    assert rig.m.exit_code == 3
    assert "the world answered no sensor query for 1 s (tick 4)" in rig.logs(logging.ERROR)


def test_a_repeat_of_the_clock_with_this_robots_reading_serves_between_queries():
    """The world re-sends clock k with the reading of a robot that appeared during tick k: the
    robot takes it before its next query; other clocks do not serve (ported from the robot half
    of the former tests/tools/test_node_joiner.py)."""
    rig = Rig()
    rig.start()
    handled_tick(rig, 6)
    rig.feed(rig.clock(7))
    for other in (
        rig.clock(7, readings=()),  # a repeat without this robot's reading
        rig.clock(6, readings=(ME,)),  # an older repeat: not this tick's
        rig.clock(7, readings=(ME,), done=True),
    ):
        query = rig.queries()[-1]
        rig.feed(other, QueryDone(query.query))
        rig.wait(0.1)
        assert rig.queries()[-1].query != query.query and rig.robot.steps[-1][0].t_s == pytest.approx(1.2)
    rig.feed(rig.clock(7, readings=(ME,)), QueryDone(rig.queries()[-1].query))
    rig.wait(0.1)
    assert rig.robot.steps[-1][0].t_s == pytest.approx(1.4) and rig.commands()[-1].tick == 7
    assert rig.m.commands_resent == 0  # consumed: the clock phase did not take it as a repeat
    # the done clock that stayed pending in between was replaced by the repeats after it


def test_a_repeat_without_the_reading_stays_for_the_clock_phase():
    rig = Rig()
    rig.start()
    rig.feed(rig.clock(0))
    q = rig.queries()[-1]
    rig.feed(rig.clock(0), rig.sense_reply(q.query, 0))
    assert [c.tick for c in rig.commands()] == [-1, 0, 0]  # handled, then the repeat re-sends
    assert rig.m.commands_resent == 1 and len(rig.robot.steps) == 1


def test_a_joiner_whose_tick_has_passed_goes_on_with_the_later_clock():
    """The CI failure: the restarted robot got a repeat of clock k just before the world, not
    waiting for it (not live when k started), went on to k+1. The robot leaves tick k untouched
    (no step, no command, its messages pending) and handles k+1 — whether it learns of k+1 from
    a pending clock or from the reply to its query (ported from the former tests/tools/test_node_joiner.py)."""
    for via_reply in (False, True):
        rig = Rig()
        rig.feed(Start(), rig.clock(7, expect={0: (1,), 2: (1,)}, alive=(0, 2)))
        assert any("joining a running mission at tick 7" in line for line in rig.logs())
        rig.feed(rig.peer(0, 2))  # sent by peer 0 during tick 7
        (q,) = rig.queries()
        if via_reply:
            rig.feed(rig.sense_reply(q.query, 8))  # the world keeps that reading for tick 8
            assert rig.robot.steps == [] and [c.tick for c in rig.commands()] == [-1]
            assert rig.m.tick == -1 and rig.m.phase == "clock"
            rig.feed(rig.clock(8, expect={0: (2,)}, readings=(ME,)))
        else:
            rig.feed(rig.clock(8, expect={0: (2,)}, readings=(ME,)), QueryDone(q.query))
            rig.wait(0.1)  # the pending clock of tick 8, before the next query
        assert str(TickPassed(7, 8)) == "tick 7 passed; the world is at tick 8"
        assert any(
            line.startswith("tick 7 passed; the world is at tick 8 without this robot's command")
            for line in rig.logs(logging.WARNING)
        )
        assert len(rig.queries()) == 1 and len(rig.robot.steps) == 1  # tick 8 only, from its clock's reading
        assert rig.robot.steps[0][1] == [(0, 2)] and rig.robot.steps[0][0].t_s == pytest.approx(1.6)
        assert rig.m.tick == 8 and [c.tick for c in rig.commands()] == [-1, 8]


# ---------------------------------------------------------------------------- repeats
def test_a_repeated_clock_resends_the_same_command_bytes_rate_limited_and_never_steps_again():
    rig = Rig()
    rig.start()
    for tick in range(4):
        handled_tick(rig, tick)
    cmds = {a.payload: None for a in rig.actions if isinstance(a, PublishCommand)}
    n = len(rig.actions)
    rig.feed(rig.clock(3, readings=(ME,)))
    rig.feed(rig.clock(3, readings=(ME,)))  # within 0.2 s: not again
    rig.now.advance(0.1)
    rig.feed(rig.clock(3))
    rig.now.advance(0.15)
    rig.feed(rig.clock(3))
    rig.feed(rig.clock(2))  # the tick before: the world resumed there
    rig.feed(rig.clock(1))  # older: nothing kept
    resent = [a.payload for a in rig.actions[n:] if isinstance(a, Publish)]
    assert [rig.wire.decode(rig.keys.cmd(ME), p).tick for p in resent] == [3, 3, 2]
    assert all(p in cmds for p in resent)  # the very bytes sent when the tick was handled
    assert len(rig.robot.steps) == 4 and rig.m.commands_resent == 3 and rig.m.tick == 3


def test_a_silent_world_is_warned_about_then_given_up():
    rig = Rig(timeouts=NodeTimeouts(silent_warn_s=2.0, world_s=6.0))
    rig.start()
    handled_tick(rig, 0)
    assert rig.m.wake_at == pytest.approx(rig.now() + 2.0)
    rig.wait(2.0)
    assert "no clock from the world for 2 s after tick 0; waiting up to 6 s" in rig.logs(logging.WARNING)
    assert rig.m.wake_at == pytest.approx(rig.now() + 4.0)
    rig.feed(rig.clock(0))  # back, at the tick it handled
    assert "the world is back (tick 0)" in rig.logs()
    assert "the world is back at tick 0, which this robot has handled: command of tick 0 re-sent" in rig.logs(
        logging.INFO
    )
    rig.wait(5.9)
    assert rig.m.exit_code is None
    rig.wait(0.1)
    assert rig.m.exit_code == 3 and "no clock from the world for 6 s (tick 0)" in rig.logs(logging.ERROR)


# --------------------------------------------------------------------------- malformed
def test_malformed_payloads_are_counted_and_dropped():
    rig = Rig()
    rig.start()
    handled_tick(rig, 0)
    stranger = StateMessage(5, 1, 0.0, 0, np.zeros(3), np.zeros(2), "searching")
    rig.feed(
        PeerSample(rig.keys.state(0), b"\x93garbage", 0),
        PeerSample(rig.keys.state(5), rig.wire.encode(stranger), 0),  # not of this team
        PeerSample(rig.keys.state(ME), b"own", 0),  # its own: ignored
        rig.peer(2, 1),
        ClockSample(b"not a clock"),
        LinkLossSample(b"nor a spec"),
    )
    handled_tick(rig, 1, expect={2: (1,)})
    assert rig.robot.steps[-1][1] == [(2, 1)]
    assert rig.m.messages_malformed == 4 and rig.m.received == 1
    warnings = rig.logs(logging.WARNING)
    for what in (
        "dropped malformed message",
        "not a peer of team",
        "dropped a malformed clock",
        "dropped a malformed link-loss specification",
    ):
        assert any(what in line for line in warnings), what
    rig.feed(rig.clock(2, done=True), ResultSeen())
    (report,) = rig.sent("report")
    assert report.messages_malformed == 4


def test_the_queue_of_undecoded_peer_payloads_is_bounded():
    rig = Rig()
    rig.m.QUEUE_LIMIT = 3
    rig.start()
    handled_tick(rig, 0)
    rig.feed(*(rig.peer(0, s) for s in range(1, 6)))
    assert rig.m.backlog == 3 and rig.m.queue_overflows == 2
    handled_tick(rig, 1, expect={0: (1, 2, 3)})
    assert rig.m.backlog == 0 and rig.robot.steps[-1][1] == [(0, 1), (0, 2), (0, 3)]


# --------------------------------------------------------------------------- link loss
def test_a_link_loss_specification_from_the_tool_is_applied():
    rig = Rig()
    rig.start()
    handled_tick(rig, 0)
    spec = LinkLossSpec(links={"0->1": 1.0})
    rig.feed(LinkLossSample(rig.wire.encode(LinkLossMessage(TOOL_SENDER, 1, 0.0, spec))))
    rig.feed(rig.peer(0, 1), rig.peer(2, 1))
    handled_tick(rig, 1, expect={0: (1,), 2: (1,)})
    assert rig.robot.steps[-1][1] == [(2, 1)] and rig.m.messages_dropped == 1
    assert rig.m.links is not None and rig.m.links.spec == spec
    assert any(line.startswith("link loss now") for line in rig.logs(logging.INFO))
    for tick in (2, 3):  # the tool re-publishes every 2 s: the same specification is not applied or logged again
        rig.feed(LinkLossSample(rig.wire.encode(LinkLossMessage(TOOL_SENDER, 3 + tick, 0.0, spec))))
        rig.feed(rig.peer(2, tick))
        handled_tick(rig, tick, expect={2: (tick,)})
    assert sum(line.startswith("link loss now") for line in rig.logs(logging.INFO)) == 1
    rig.feed(LinkLossSample(rig.wire.encode(LinkLossMessage(TOOL_SENDER, 2, 0.0, LinkLossSpec()))))
    rig.feed(rig.peer(0, 2))
    handled_tick(rig, 4, expect={0: (2,)})
    assert rig.robot.steps[-1][1] == [(0, 2)] and rig.m.messages_dropped == 1
    rig.feed(rig.clock(5, done=True), ResultSeen())
    report = rig.sent("report")[0]
    assert report.messages_dropped == 1
    # the record says what loss was in effect, and from when (the simulated time of the last tick handled)
    assert [(round(t, 1), sp) for t, sp in report.linkloss_applied] == [(0.0, spec), (0.6, LinkLossSpec())]


class RelayingRobot(FakeRobot):
    """A FakeRobot that numbers the relays its machine publishes (``Robot.next_seq``)."""

    def next_seq(self) -> int:
        self._seq += 1
        return self._seq


def radio_clock(rig: Rig, tick: int, places: dict[int, tuple[float, float]], expect=None) -> ClockSample:
    """Clock ``tick`` with every robot's reading at the given places (this robot's is its reading)."""
    readings = {}
    for rid, (x, y) in places.items():
        r = rig.reading(tick)
        readings[rid] = SenseReply(
            WORLD_SENDER,
            100 + tick,
            r.t_sim,
            tick,
            rid,
            np.array([x, y, 0.0]),
            *(r.sample_t_s, r.positions_m, r.concentration_ppm),
        )
    rig._world_seq += 1
    msg = ClockMessage(
        WORLD_SENDER, rig._world_seq, 0.2 * tick, tick, "lockstep", dict(expect or {}), False, TEAM, readings
    )
    return ClockSample(rig.wire.encode(msg))


def test_the_tools_radio_range_hides_far_peers_and_relays_pass_shares_on_once():
    """docs/radio.md: robot 0 is 5 m away, robot 2 0.5 m; with the tool's 1 m radio robot 0's own
    messages are unheard, robot 2's belief is taken and relayed, and robot 0's belief reaches this
    robot through robot 2's relay once — the second copy is a duplicate."""
    rig = Rig(robot=RelayingRobot())
    rig.start()
    places = {0: (6.0, 1.0), 1: (1.0, 1.0), 2: (1.5, 1.0)}
    rig.feed(radio_clock(rig, 0, places))
    rig.feed(LinkLossSample(rig.wire.encode(LinkLossMessage(TOOL_SENDER, 1, 0.0, LinkLossSpec(range_m=1.0)))))
    far = BeliefMessage(0, 7, 0.0, 0, np.array([6.0, 1.0, 0.0]), LOG_B)
    near = BeliefMessage(2, 3, 0.0, 0, np.array([1.5, 1.0, 0.0]), LOG_B)
    far_payload = rig.wire.encode(far)
    relay = RelayMessage(2, 4, 0.0, 0, "belief", 1, far_payload)
    again = RelayMessage(2, 5, 0.0, 0, "belief", 2, far_payload)
    rig.feed(
        rig.peer(0, 6),
        PeerSample(rig.keys.belief(0), far_payload, 0),
        PeerSample(rig.keys.belief(2), rig.wire.encode(near), 0),
        PeerSample(rig.keys.relay(2), rig.wire.encode(relay), 0),
        PeerSample(rig.keys.relay(2), rig.wire.encode(again), 0),
    )
    n = len(rig.robot.steps)
    rig.feed(radio_clock(rig, 1, places, expect={0: (6, 7), 2: (3, 4, 5)}))
    assert len(rig.robot.steps) == n + 1
    assert rig.robot.steps[-1][1] == [(2, 3), (0, 7)]  # robot 2's directly, then robot 0's once, by the relay
    assert rig.m.messages_unheard == 2 and rig.m.messages_dropped == 0 and rig.m.relay_book.duplicates == 1
    relays = rig.sent("relay")
    assert sorted((r.origin, r.hops) for r in relays) == [(0, 2), (2, 1)]  # passed on, one hop further
    assert {r.origin: r.payload for r in relays}[0] == far_payload  # byte for byte
    assert set(rig.commands()[-1].sent) >= {r.seq for r in relays}  # the barrier expects them
    assert rig.robot.steps[-1][2] == frozenset(TEAM)  # both peers heard of within IN_TOUCH_S


# --------------------------------------------------------------------------- recovery
def recovers(rig: Rig, since: int = 0) -> list[Recover]:
    return [a for a in rig.actions[since:] if isinstance(a, Recover)]


def test_a_request_of_the_core_becomes_a_query_whose_reply_reaches_the_next_step():
    robot = FakeRobot()
    robot.requests = {2: [RecoveryRequest(0, "belief", 0), RecoveryRequest(2, "meas", 1)]}
    rig = Rig(robot=robot)
    rig.start()
    handled_tick(rig, 0)
    n = len(rig.actions)
    rig.feed(rig.clock(1, readings=(ME,)))
    asked = recovers(rig, n)
    assert [a.key for a in asked] == [rig.keys.recover(0), rig.keys.recover(2)]
    reqs = [rig.wire.decode(a.key, a.payload) for a in asked]
    assert [(r.sender, r.peer, r.kind, r.iteration, r.t_sim) for r in reqs] == [
        (ME, 0, "belief", 0, 0.2),
        (ME, 2, "meas", 1, 0.2),
    ]
    assert [r.seq for r in reqs] == [1, 2]  # numbered by the core's count, as in the batch runtime
    # the command waits for the exchanges' end, so the world cannot move on before it
    assert rig.m.phase == "recover" and [c.tick for c in rig.commands()] == [-1, 0]
    belief = BeliefMessage(0, 44, 0.0, 0, np.zeros(3), LOG_B)
    rig.feed(Recovered(asked[0].query, rig.wire.encode(belief)))
    assert rig.m.phase == "recover"
    rig.feed(Recovered(asked[1].query, None))
    assert rig.m.phase == "clock" and rig.commands()[-1].tick == 1
    handled_tick(rig, 2)
    assert rig.robot.steps[-1][1] == [(0, 44)]  # the recovered belief, after the tick's own messages
    assert rig.m.recovery_replies == 1
    assert rig.m.recovery_bytes == sum(len(a.payload) for a in asked) + len(rig.wire.encode(belief))
    rig.feed(Recovered(asked[0].query, rig.wire.encode(belief)))  # a late duplicate is ignored
    handled_tick(rig, 3)
    assert rig.robot.steps[-1][1] == []


def test_a_reply_the_link_model_loses_is_counted_but_never_delivered():
    robot = FakeRobot()
    robot.requests = {2: [RecoveryRequest(0, "belief", 0)], 3: [RecoveryRequest(2, "belief", 0)]}
    rig = Rig(robot=robot, links=None)
    rig.start()
    handled_tick(rig, 0)
    rig.feed(
        LinkLossSample(
            rig.wire.encode(LinkLossMessage(TOOL_SENDER, 1, 0.0, LinkLossSpec(links={"0->1": 1.0, "1->2": 1.0})))
        )
    )
    rig.feed(rig.clock(1, readings=(ME,)))
    (lost_back,) = recovers(rig)  # robot 0 got the request; its reply cannot come back
    payload = rig.wire.encode(BeliefMessage(0, 44, 0.0, 0, np.zeros(3), LOG_B))
    rig.feed(Recovered(lost_back.query, payload))
    assert rig.commands()[-1].tick == 1
    n = len(rig.actions)
    handled_tick(rig, 2)
    assert rig.robot.steps[-1][1] == [] and rig.m.recovery_replies == 0
    assert recovers(rig, n) == []  # robot 2 never hears the request: no query goes out
    assert rig.m.recovery_bytes > len(payload)


def test_the_queryable_serves_this_robots_shares_from_before_the_requests_tick():
    robot = FakeRobot()
    robot.beliefs = {1: 0, 3: 1}
    rig = Rig(robot=robot)
    rig.start()
    handled_tick(rig, 0)
    handled_tick(rig, 1)
    handled_tick(rig, 2)
    shared = rig.sent("belief")

    def serve(payload: bytes, ticket: object = "t") -> bytes | None:
        (reply,) = [a for a in rig.feed(RecoverQuery(payload, ticket)) if not isinstance(a, Log)]
        assert isinstance(reply, RecoverReply) and reply.ticket == ticket  # an event in, its answer out
        return reply.payload

    ask = lambda it, t: serve(rig.wire.encode(RecoverRequest(0, 9, t, ME, "belief", it)))  # noqa: E731
    assert rig.wire.decode(rig.keys.belief(ME), ask(0, 0.2)).seq == shared[0].seq
    assert rig.wire.decode(rig.keys.belief(ME), ask(0, 0.4)).seq == shared[0].seq  # the iteration asked
    assert ask(1, 0.4) is None  # shared in the request's own tick: not served yet
    assert serve(b"garbage") is None
    assert serve(rig.wire.encode(RecoverRequest(0, 9, 1.0, 2, "belief", 0))) is None  # not ours
    assert rig.m.messages_malformed == 2 and rig.m.phase == "clock"  # serving never moves the machine
    # a request of a tick this robot has not stepped yet (it is faster than this robot) waits for
    # that step, so it is served from the history as it is then, whoever stepped first
    n = len(rig.actions)
    assert rig.feed(RecoverQuery(rig.wire.encode(RecoverRequest(0, 10, 0.6, ME, "belief", 1)), "later")) == []
    handled_tick(rig, 3)
    (reply,) = [a for a in rig.actions[n:] if isinstance(a, RecoverReply)]
    assert reply.ticket == "later" and rig.wire.decode(rig.keys.belief(ME), reply.payload).seq == shared[1].seq
    assert rig.feed(RecoverQuery(rig.wire.encode(RecoverRequest(2, 11, 9.0, ME, "belief", 2)), "end")) == []
    rig.feed(rig.clock(4, done=True))  # no more steps: what is kept is all there is
    (reply,) = [a for a in rig.actions if isinstance(a, RecoverReply) and a.ticket == "end"]
    assert reply.payload is None


def test_replies_reach_the_core_in_request_order_whatever_order_they_end_in():
    robot = FakeRobot()
    robot.requests = {2: [RecoveryRequest(0, "belief", 0), RecoveryRequest(2, "belief", 0)]}
    rig = Rig(robot=robot)
    rig.start()
    handled_tick(rig, 0)
    rig.feed(rig.clock(1, readings=(ME,)))
    first, second = recovers(rig)
    b0 = rig.wire.encode(BeliefMessage(0, 40, 0.0, 0, np.zeros(3), LOG_B))
    b2 = rig.wire.encode(BeliefMessage(2, 42, 0.0, 0, np.zeros(3), LOG_B))
    rig.feed(Recovered(second.query, b2), Recovered(first.query, b0))  # the later query ends first
    handled_tick(rig, 2)
    assert rig.robot.steps[-1][1] == [(0, 40), (2, 42)]


def test_a_recovery_query_that_never_ends_holds_the_command_at_most_recover_wait_s():
    robot = FakeRobot()
    robot.requests = {2: [RecoveryRequest(0, "belief", 0)]}
    rig = Rig(robot=robot)
    rig.start()
    handled_tick(rig, 0)
    rig.feed(rig.clock(1, readings=(ME,)))
    (asked,) = recovers(rig)
    assert rig.m.wake_at == pytest.approx(rig.now() + RobotMachine.RECOVER_WAIT_S)
    rig.wait(RobotMachine.RECOVER_WAIT_S / 2)
    assert rig.commands()[-1].tick == 0
    rig.wait(RobotMachine.RECOVER_WAIT_S / 2)
    assert rig.commands()[-1].tick == 1 and rig.m.phase == "clock"
    rig.feed(Recovered(asked.query, rig.wire.encode(BeliefMessage(0, 44, 0.0, 0, np.zeros(3), LOG_B))))
    handled_tick(rig, 2)
    assert rig.robot.steps[-1][1] == []  # given up: a reply that comes after is not taken


# ------------------------------------------------------------------------------ the end
def test_the_final_report_is_repeated_until_the_worlds_result():
    rig = Rig(robot=FakeRobot(declare_at=2))
    rig.start()
    handled_tick(rig, 0)
    belief = BeliefMessage(0, 1, 0.0, 0, np.zeros(3), np.log(np.full(6, 1 / 6)))
    rig.feed(PeerSample(rig.keys.belief(0), rig.wire.encode(belief), 7_000_000 + 2_000_000))  # 2 ms late
    handled_tick(rig, 1, expect={0: (1,)})
    assert rig.commands()[-1].status == "declared"
    assert any(line.startswith("declared the source at (1.00, 2.00) m") for line in rig.logs())
    rig.feed(rig.clock(2, done=True))
    assert "world ended the mission at t_sim 0.4 s (tick 2)" in rig.logs()
    assert rig.m.phase == "report" and len(rig.sent("report")) == 1
    assert rig.wait(0.4) == [] and rig.m.wake_at == pytest.approx(rig.now() + 0.1)
    rig.wait(0.1)
    rig.wait(0.5)
    reports = rig.sent("report")
    assert len(reports) == 3 and len({(r.seq, r.t_sim) for r in reports}) == 1  # the same report
    rig.feed(ResultSeen())
    assert rig.m.exit_code == 0 and rig.m.phase == "done" and rig.m.wake_at is None
    assert any(line.startswith("done: 1 messages received") for line in rig.logs())
    report = reports[0]
    assert report.declared and report.t_sim == pytest.approx(0.2)
    assert report.bytes_sent == rig.m.bytes_sent and report.messages_late == 0
    assert report.latency_ms == pytest.approx((2.0, 2.0, 2.0))


def test_a_report_the_world_never_acknowledges_is_given_up_after_report_s():
    rig = Rig(timeouts=NodeTimeouts(report_s=1.0))
    rig.start()
    handled_tick(rig, 0)
    rig.feed(rig.clock(1, done=True))
    for _ in range(2):
        rig.wait(0.5)
    assert rig.m.exit_code is None and len(rig.sent("report")) == 3
    rig.wait(0.5)
    assert rig.m.exit_code == 0 and len(rig.sent("report")) == 3
    assert "the world did not acknowledge the report within 1 s" in rig.logs(logging.WARNING)


def test_the_world_lost_error_and_a_wrong_event():
    assert issubclass(WorldLost, RuntimeError)
    rig = Rig()
    with pytest.raises(TypeError, match="not an event"):
        rig.feed("clock")


def test_the_machine_imports_no_zenoh():
    code = "import sys, swarm.node.machine, swarm.node; assert 'zenoh' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)
