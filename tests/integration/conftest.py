"""Fixtures of the Zenoh integration tests."""

from __future__ import annotations

import pytest
from swarm_helpers import SwarmUp

from tools.mission import MissionConfig, mission_knowledge


@pytest.fixture(scope="session")
def warm_cache(wind_cache_dir):
    """Wind fields and plume tables of the maps used here, solved once in this process."""
    for name in ("wind_tunnel", "office"):
        mission_knowledge(MissionConfig(map=name), wind_cache_dir)
    return wind_cache_dir


@pytest.fixture
def swarm(tmp_path, warm_cache):
    started: list[SwarmUp] = []

    def start(*args):
        s = SwarmUp(*args, cache_dir=warm_cache, out=tmp_path / f"run{len(started)}")
        started.append(s)
        return s

    yield start
    for s in started:
        s.kill()
