"""make's install step compiles the numba kernels once (tools/warm_kernels.py): one short mission
of every registered method, on the default map."""

from __future__ import annotations

from swarm.methods import method_names
from tools import warm_kernels
from tools.mission import MissionConfig


def test_the_warm_up_flies_one_short_mission_of_every_method(monkeypatch, capsys):
    flown: list[MissionConfig] = []
    monkeypatch.setattr(warm_kernels, "run_mission", lambda config: flown.append(config))
    assert warm_kernels.main([]) == 0
    assert [c.method for c in flown] == list(method_names())
    assert all(c.map == MissionConfig().map and c.max_time_s == warm_kernels.WARM_UP_MISSION_S for c in flown)
    assert "kernels compiled and cached" in capsys.readouterr().err
