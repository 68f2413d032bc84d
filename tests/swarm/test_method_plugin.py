"""A fifth method is one module and one registry entry (swarm/methods/__init__.py): a method
defined outside the project (tests/plugins/toy_method.py), declared as an entry point of
``gsl_swarm.methods`` on the path, flies a batch mission and a swarm mission over Zenoh with the
same record."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

from swarm import methods
from swarm.errors import ConfigError

PLUGIN = Path(__file__).resolve().parents[1] / "plugins" / "toy_method.py"


def install_plugin(root: Path, value: str = "toy_method:Sweep", name: str = "toy-sweep") -> Path:
    """A folder holding the module and a distribution's metadata with its entry point, as pip
    would install a package that declares one."""
    root.mkdir(parents=True, exist_ok=True)
    shutil.copy(PLUGIN, root / "toy_method.py")
    info = root / "toy_sweep-0.1.dist-info"
    info.mkdir(exist_ok=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: toy-sweep\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[gsl_swarm.methods]\n{name} = {value}\n")
    return root


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    root = install_plugin(tmp_path / "site")
    monkeypatch.syspath_prepend(str(root))
    monkeypatch.setenv("PYTHONPATH", f"{root}:{':'.join(sys.path)}")
    assert methods.discover() == ("toy-sweep",)
    yield root
    methods.unregister("toy-sweep")
    sys.modules.pop("toy_method", None)


def test_an_entry_point_method_is_registered_after_the_built_in_ones(plugin):
    names = methods.method_names()
    assert names[:4] == ("belief-sharing", "measurement-aggregation", "surge-cast", "infotaxis")
    assert names[-1] == "toy-sweep" and methods.method_class("toy-sweep").__module__ == "toy_method"
    assert "toy-sweep" not in methods.paper_methods()


def test_a_broken_entry_point_is_named(tmp_path, monkeypatch):
    root = install_plugin(tmp_path / "bad", value="toy_method:Nope", name="toy-nope")
    monkeypatch.syspath_prepend(str(root))
    with pytest.raises(ConfigError, match="toy-nope = toy_method:Nope"):
        methods.discover()
    sys.modules.pop("toy_method", None)


def test_a_name_is_registered_once():
    class Other(methods.method_class("belief-sharing")):
        pass

    with pytest.raises(ValueError, match="already registered"):
        methods.register(Other)


def _batch(wind_cache_dir, **kw):
    from tools.batch import run_mission
    from tools.mission import MissionConfig

    return run_mission(MissionConfig(**kw), cache_dir=wind_cache_dir)


@pytest.mark.slow
def test_the_plugin_flies_a_batch_mission_and_a_swarm_mission_alike(plugin, tmp_path, wind_cache_dir):
    from swarm_helpers import VOLATILE, SwarmUp, wait_gone

    kw = dict(map="wind_tunnel", robots=2, method="toy-sweep", sensors="uncalibrated", seed=0, max_time_s=120.0)
    record, mission = _batch(wind_cache_dir, **kw)
    assert record["method"] == "toy-sweep" and record["declared"], record
    assert all(len(r.method.waypoints) == 0 for r in mission.robots)  # every corner visited
    assert sum(record["measurements"]) > 0
    run = SwarmUp(
        "--map", "wind_tunnel", "--robots", "2", "--method", "toy-sweep", "--seed", "0", "--max-time-s", "120",
        cache_dir=wind_cache_dir,
        out=tmp_path / "swarm",
    )  # fmt: skip
    try:
        pids = run.child_pids()
        rc, swarm_record = run.finish(timeout_s=240)
        assert rc == 0, "\n".join(run.lines[-40:])
        assert wait_gone(pids.values()) == []
    finally:
        run.kill()
    assert swarm_record is not None and swarm_record["runtime"] == "swarm"
    strip = set(VOLATILE)
    assert {k: v for k, v in swarm_record.items() if k not in strip} == {
        k: v for k, v in record.items() if k not in strip
    }
