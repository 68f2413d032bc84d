"""The messages robots exchange, as plain frozen dataclasses.

This module is the wire contract (DESIGN §4). This version holds the message types and their raw
payload sizes, which the batch runtime routes in memory; the msgpack framing, the belief codecs
and the Zenoh key builders arrive with the Zenoh swarm and extend these same types.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SCHEMA_VERSION = 1
_HEADER_BYTES = 4 + 4 + 8 + 8 + 8  # v, sender, seq, stamp_ns, t_sim


@dataclass(frozen=True, eq=False)
class BeliefMessage:
    """A robot's local belief after iteration ``iteration`` (log probabilities over the N_e
    candidates, −inf allowed), with the pose it had when it shared it."""

    sender: int
    seq: int
    t_sim: float
    iteration: int
    pose: np.ndarray
    log_belief: np.ndarray

    def payload_nbytes(self) -> int:
        """Bytes of the header, iteration, pose and the belief as raw float32 (before any codec)."""
        return _HEADER_BYTES + 4 + 3 * 8 + 4 * int(self.log_belief.size)


@dataclass(frozen=True, eq=False)
class MeasurementsMessage:
    """Raw sensor readings with their positions (Measurement Aggregation baseline only).

    positions_m: (K, 2); values: (K,) in the sensor's own units (V, or ppm when calibrated).
    """

    sender: int
    seq: int
    t_sim: float
    iteration: int
    positions_m: np.ndarray
    values: np.ndarray

    def payload_nbytes(self) -> int:
        return _HEADER_BYTES + 4 + int(self.values.size) * (2 * 4 + 4)


@dataclass(frozen=True, eq=False)
class StateMessage:
    """A robot's pose, current goal (NaN when it has none), iteration and status
    ("searching" / "declared"), published a few times a second for traffic and monitoring."""

    sender: int
    seq: int
    t_sim: float
    iteration: int
    pose: np.ndarray
    goal_xy: np.ndarray
    status: str

    def payload_nbytes(self) -> int:
        return _HEADER_BYTES + 4 + 3 * 8 + 2 * 8 + 1


Message = BeliefMessage | MeasurementsMessage | StateMessage
