"""Trial set-up draws: inside their regions, clear of obstacles, reproducible under a seed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from world.kinematics import BodyParams, clearance_m
from world.maps import builtin_map_names, resolve_map
from world.scenario import draw_source, draw_starts


@pytest.mark.parametrize("name", builtin_map_names())
def test_draws_lie_in_their_regions(name):
    spec = resolve_map(name)
    rng = np.random.default_rng(7)
    for _ in range(50):
        s = draw_source(spec, rng)
        assert spec.source_region.contains(*s)
        starts = draw_starts(spec, 5, rng)
        for m, p in enumerate(starts):
            assert spec.start_region.contains(p[0], p[1])
            assert clearance_m(spec, p[0], p[1]) >= BodyParams().radius_m
            for q in starts[m + 1 :]:
                assert math.hypot(*(p[:2] - q[:2])) >= 2 * BodyParams().radius_m


def test_same_seed_same_draws():
    spec = resolve_map("office")
    a = draw_starts(spec, 3, np.random.default_rng(3)), draw_source(spec, np.random.default_rng(3))
    b = draw_starts(spec, 3, np.random.default_rng(3)), draw_source(spec, np.random.default_rng(3))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_too_many_robots_is_a_clear_error():
    with pytest.raises(ValueError, match="fits only"):
        draw_starts(resolve_map("wind_tunnel"), 400, np.random.default_rng(0))
