"""Small worlds the world tests share (no LBM solve: fast)."""

from __future__ import annotations

import numpy as np

from world.flow import WindField
from world.maps import parse_map

CELL_M = 0.05


def sheared_channel():
    """A 6 m × 2 m channel (inlet east, outlet west) whose analytic wind varies in space (u with y,
    v with x; divergence-free), so the wind at a sample depends on where it was taken and a
    rotation of the local vector is visible."""
    doc = {
        "schema_version": 1,
        "name": "sheared",
        "area": {"width_m": 6.0, "height_m": 2.0, "cell_size_m": CELL_M},
        "inlets": [{"wall": "east", "start_m": 0.0, "end_m": 2.0, "speed_mps": 0.5}],
        "outlets": [{"wall": "west", "start_m": 0.0, "end_m": 2.0}],
        "source_region": {"x_min_m": 4.5, "y_min_m": 0.5, "x_max_m": 5.5, "y_max_m": 1.5},
        "start_region": {"x_min_m": 0.5, "y_min_m": 0.5, "x_max_m": 1.5, "y_max_m": 1.5},
    }
    spec = parse_map(doc, "sheared.toml")
    ny, nx = spec.shape
    y_c = (np.arange(ny) + 0.5) * CELL_M
    x_c = (np.arange(nx) + 0.5) * CELL_M
    u = np.repeat((-0.3 - 0.2 * y_c)[:, None], nx + 1, axis=1)
    v = np.repeat((0.05 * np.sin(2.0 * x_c))[None, :], ny + 1, axis=0)
    return spec, WindField(cell_size_m=CELL_M, solid=np.zeros((ny, nx), bool), u_face_mps=u, v_face_mps=v)
