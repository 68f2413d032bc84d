"""swarm.scipy_ext gives scipy's own results without importing scipy.optimize / scipy.ndimage,
and swarm.planner.inflate is scipy.ndimage.binary_dilation exactly (docs/benchmarks-footprint.md)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage
from scipy.optimize import linear_sum_assignment as scipy_lsap

from swarm import scipy_ext
from swarm.grids import OccupancyGrid
from swarm.planner import inflate

ROOT = Path(__file__).resolve().parents[2]


def test_linear_sum_assignment_is_scipys_function():
    scipy_ext._lsap.cache_clear()
    assert scipy_ext._lsap() is scipy_lsap
    rng = np.random.default_rng(0)
    for shape in ((3, 3), (4, 7), (8, 8), (1, 1)):
        cost = rng.random(shape)
        cost[0, :] = cost[0, 0]  # ties
        for a, b in zip(scipy_ext.linear_sum_assignment(cost), scipy_lsap(cost)):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("seed", range(6))
def test_label4_is_ndimage_label(seed):
    rng = np.random.default_rng(seed)
    shape = tuple(int(v) for v in rng.integers(1, 60, size=2))
    mask = rng.random(shape) < rng.uniform(0.2, 0.9)
    got = scipy_ext.label4(mask)
    want, _ = ndimage.label(mask)
    assert got.dtype == want.dtype
    np.testing.assert_array_equal(got, want)


def test_loaded_alone_the_modules_are_the_ones_scipy_later_exports():
    """In a fresh process: the kernels load without their packages, and importing the packages
    afterwards re-exports the very same objects (one module each, not a second copy)."""
    code = """
import sys
import numpy as np
from swarm import scipy_ext
mask = np.array([[1, 0, 1], [1, 0, 1], [0, 0, 1]], dtype=bool)
labels = scipy_ext.label4(mask)
rows, cols = scipy_ext.linear_sum_assignment(np.array([[4.0, 1.0], [2.0, 8.0]]))
assert "scipy.optimize" not in sys.modules and "scipy.ndimage" not in sys.modules
lsap, ni_label = sys.modules["scipy.optimize._lsap"], sys.modules["scipy.ndimage._ni_label"]
import scipy.ndimage
import scipy.optimize
assert scipy.optimize.linear_sum_assignment is lsap.linear_sum_assignment
from scipy.ndimage import _ni_label
assert _ni_label is ni_label
assert (scipy.ndimage.label(mask)[0] == labels).all()
assert rows.tolist() == [0, 1] and cols.tolist() == [1, 0]
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def _reference_inflate(occupancy: OccupancyGrid, radius_m: float) -> np.ndarray:
    """The former body of swarm.planner.inflate, on scipy.ndimage.binary_dilation."""
    import math

    h = occupancy.cell_size_m
    k = math.ceil(radius_m / h) + 1
    d = np.arange(-k, k + 1)
    gap_x = np.maximum(np.abs(d)[None, :] - 0.5, 0.0) * h
    gap_y = np.maximum(np.abs(d)[:, None] - 0.5, 0.0) * h
    structure = np.hypot(gap_x, gap_y) < radius_m
    ny, nx = occupancy.shape
    padded = np.ones((ny + 2 * k, nx + 2 * k), dtype=bool)
    padded[k:-k, k:-k] = occupancy.solid
    return ndimage.binary_dilation(padded, structure=structure)[k:-k, k:-k]


@pytest.mark.parametrize("radius_m", [0.0, 0.03, 0.12, 0.17, 0.5])
def test_inflate_is_the_binary_dilation_it_replaced(radius_m):
    from world.geometry import rasterize
    from world.maps import builtin_map_names, resolve_map

    rng = np.random.default_rng(1)
    grids = [OccupancyGrid(cell_size_m=0.05, solid=rng.random((37, 53)) < 0.08)]
    specs = [resolve_map(name) for name in builtin_map_names()]
    grids += [OccupancyGrid(cell_size_m=s.cell_size_m, solid=rasterize(s).solid) for s in specs]
    for occupancy in grids:
        got = inflate(occupancy, radius_m).solid
        want = _reference_inflate(occupancy, radius_m)
        assert got.shape == occupancy.shape and got.dtype == bool
        np.testing.assert_array_equal(got, want)
