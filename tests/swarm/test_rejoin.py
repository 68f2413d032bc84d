"""A peer *rejoins* (its robot's method re-shares its last belief to it) only when it comes back to
life: alive now, not at the last step, alive at some step before. A peer the runtime names for the
first time after the mission started — the world saw its liveliness token after the first clock —
was subscribed since its hello and missed nothing; re-sharing to it would send bytes the batch
runtime never sends (the batch ≡ swarm record differed in bytes_sent by that one belief)."""

from __future__ import annotations

import numpy as np
from test_surgecast import toy_robot  # a surge-cast robot of a scripted room (tests/swarm)

from swarm.robot import Observation


def _obs(t: float) -> Observation:
    ts = np.array([t - 0.1, t])
    return Observation(t, np.array([1.0, 1.0, 0.0]), ts, np.tile([1.0, 1.0], (2, 1)), np.zeros(2), np.zeros((2, 2)))


def test_a_peer_named_alive_for_the_first_time_is_not_rejoined_one_back_to_life_is():
    method = toy_robot(0, team=(0, 1, 2))
    robot = method.robot
    seen: list[frozenset[int]] = []
    advance = method.advance

    def recording(obs, rejoined):
        seen.append(rejoined)
        return advance(obs, rejoined)

    method.advance = recording  # type: ignore[method-assign]
    for k, alive in enumerate(([0, 2], [0, 1, 2], [0, 2], [0, 1, 2], [0, 1, 2])):
        robot.step(_obs(0.2 * (k + 1)), [], alive=frozenset(alive))
    assert seen == [frozenset(), frozenset(), frozenset(), frozenset({1}), frozenset()]
