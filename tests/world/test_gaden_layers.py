"""GADEN's z layer of a height (world/gaden.py, ``Occupancy3D.layer_of``) off the layer centres:
the layer is floor((h − z_min) / C), so a height just below a boundary belongs to the layer under
it, one on or just above the boundary to the layer over it, the bottom to layer 0, and the top of
the grid (the open end of [z_min, z_max)) to no layer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from world.gaden import GadenError, Occupancy3D

Z_MIN_M, CELL_M, NZ = -0.25, 0.5, 4  # layers [-0.25, 0.25), [0.25, 0.75), [0.75, 1.25), [1.25, 1.75)
TOP_M = Z_MIN_M + NZ * CELL_M


def occupancy() -> Occupancy3D:
    return Occupancy3D(
        path=Path("OccupancyGrid3D.csv"),
        env_min=(0.0, 0.0, Z_MIN_M),
        env_max=(1.0, 1.0, TOP_M),
        num_cells=(2, 2, NZ),
        cell_size_m=CELL_M,
        codes=np.zeros((NZ, 2, 2), dtype=np.int8),
        sha256="",
    )


@pytest.mark.parametrize(
    "height_m, layer",
    [
        (Z_MIN_M, 0),  # the bottom
        (Z_MIN_M + 1e-6, 0),
        (0.2, 0),  # above layer 0's centre (0.0): rounding would give layer 1
        (0.25 - 1e-6, 0),  # just below the first boundary
        (0.25, 1),  # on it
        (0.25 + 1e-6, 1),  # just above it
        (0.7, 1),
        (0.75 - 1e-6, 1),
        (0.75, 2),
        (1.2, 2),
        (1.25, 3),
        (TOP_M - 1e-6, 3),  # just below the top
    ],
)
def test_a_height_falls_in_the_layer_under_it(height_m, layer):
    assert occupancy().layer_of(height_m) == layer


@pytest.mark.parametrize("height_m", [TOP_M, TOP_M + 0.1, Z_MIN_M - 1e-6, Z_MIN_M - 0.3])
def test_heights_outside_the_grid_are_named(height_m):
    with pytest.raises(GadenError, match=rf"height {height_m} m is outside the grid's z range \[-0\.25, 1\.75\)"):
        occupancy().layer_of(height_m)
