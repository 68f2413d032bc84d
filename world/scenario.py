"""Trial set-up: a source drawn in the map's source region, robot starts drawn in its start region."""

from __future__ import annotations

import math

import numpy as np

from world.kinematics import BodyParams, clearance_m
from world.maps import MapSpec

MAX_DRAWS = 10_000


def draw_source(spec: MapSpec, rng: np.random.Generator, clearance: float = 0.05) -> np.ndarray:
    """A source position (2,) in m, uniform over the free part of the source region."""
    reg = spec.source_region
    for _ in range(MAX_DRAWS):
        xy = rng.uniform([reg.x_min_m, reg.y_min_m], [reg.x_max_m, reg.y_max_m])
        if clearance_m(spec, xy[0], xy[1]) >= clearance:
            return xy
    raise ValueError(f"map {spec.name!r}: no free point with {clearance} m clearance in source_region")


def draw_starts(
    spec: MapSpec, n_robots: int, rng: np.random.Generator, params: BodyParams = BodyParams(), spacing_m: float = 0.1
) -> np.ndarray:
    """Start poses (n_robots, 3): uniform in the start region, clear of walls and obstacles,
    bodies at least ``spacing_m`` apart, headings uniform."""
    reg = spec.start_region
    poses: list[np.ndarray] = []
    for _ in range(MAX_DRAWS):
        if len(poses) == n_robots:
            break
        xy = rng.uniform([reg.x_min_m, reg.y_min_m], [reg.x_max_m, reg.y_max_m])
        heading = rng.uniform(-math.pi, math.pi)
        if clearance_m(spec, xy[0], xy[1]) < params.radius_m + 0.02:
            continue
        if any(math.hypot(*(xy - p[:2])) < 2 * params.radius_m + spacing_m for p in poses):
            continue
        poses.append(np.array([xy[0], xy[1], heading]))
    if len(poses) < n_robots:
        raise ValueError(f"map {spec.name!r}: start_region fits only {len(poses)} of {n_robots} robots")
    return np.array(poses)
