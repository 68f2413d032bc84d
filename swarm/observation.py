"""What a robot's drivers report each control period (``Observation``): the input of
``swarm.robot.Robot.step`` and of its method's ``advance``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Observation:
    """What the robot's drivers report since the previous step: the simulated time, the pose
    now, and the true concentration the sensor was exposed to at each world step
    (sample_t_s (K,), positions_m (K, 2), concentration_ppm (K,)) and the wind there."""

    t_s: float
    pose: np.ndarray
    sample_t_s: np.ndarray
    positions_m: np.ndarray
    concentration_ppm: np.ndarray
    # the world's wind at each sample (K, 2) m/s, for a robot that carries an anemometer
    # (swarm.anemometer adds its noise); None when the runtime has none
    wind_mps: np.ndarray | None = None
