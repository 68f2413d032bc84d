"""Shared fixtures: the built-in maps' winds, solved once per test session into a private cache."""

from __future__ import annotations

import pytest

from world.maps import builtin_map_names, resolve_map
from world.wind import load_wind


@pytest.fixture(scope="session")
def wind_cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("wind-cache")


@pytest.fixture(scope="session")
def builtin_winds(wind_cache_dir):
    """{map name: WindField} for every built-in map, default WindParams."""
    return {name: load_wind(resolve_map(name), cache_dir=wind_cache_dir) for name in builtin_map_names()}
