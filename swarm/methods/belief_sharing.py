"""Belief Sharing, the paper's method: every robot ranks its own readings into a local belief,
shares it when it reaches its goal, and the team fuses the beliefs of an iteration by product of
experts (or the robust fusion of swarm/fusion.py, ``robot.fusion``)."""

from __future__ import annotations

import numpy as np

from swarm import fusion
from swarm.methods.rank import RankSearch
from swarm.wire import BeliefMessage


class BeliefSharing(RankSearch):
    name = "belief-sharing"
    label = "Belief Sharing"
    short = "BS"
    paper = True
    regions = True  # its allocation can be redone from the beliefs on the wire (the recorder)

    def __init__(self, robot, wind_rng=None):
        super().__init__(robot, wind_rng)
        self.rejected: tuple[int, ...] = ()  # experts the last robust fusion left out
        self._reputation = fusion.Reputation(self.params.fusion)  # whom robust fusion has left out

    def fused(self, shares: dict[int, BeliefMessage], used: tuple[int, ...]) -> np.ndarray:
        fused, self.rejected = self._reputation.fuse(used, [shares[r].log_belief for r in used])
        return fused
