"""Every config section: a bad value or an unknown key gives one line naming the file and the key,
and exit code 2, at start — before any process or simulation runs; a setting the build would
override is refused with the flag that owns it; the link and fault specifications are parsed once
into typed values and their robot ids checked against the team."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from dataclasses import fields, is_dataclass
from pathlib import Path

import pytest

from swarm.errors import ConfigError
from swarm.wire import LinkBurst, LinkLossSpec, Partition
from tools.mission import MissionConfig, apply_overrides, read_mission, write_mission

ROOT = Path(__file__).resolve().parents[2]
MAP = (ROOT / "configs" / "maps" / "office.toml").read_text()
SENSOR = (ROOT / "configs" / "sensors" / "tgs2620.toml").read_text()


class Result:
    def __init__(self, returncode: int, stderr: str):
        self.returncode, self.stderr = returncode, stderr


@pytest.fixture
def run_cli(capsys):
    """Run gsl-run or swarm-up in this process (they reject bad input before starting anything)."""
    from tools.gsl_run import main as gsl_run
    from tools.launcher import up_main

    def run(tool: str, *args: str) -> Result:
        capsys.readouterr()
        try:
            rc = {"gsl-run": gsl_run, "swarm-up": up_main}[tool](list(args))
        except SystemExit as exc:  # argparse rejects a choice this way
            rc = exc.code
        return Result(rc, capsys.readouterr().err)

    return run


def edited(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


MAP_CASES = [  # (what, edit of office.toml, key the error must name)
    ("unknown top-level key", lambda t: "colour = 'red'\n" + t, "colour"),
    ("bad cell size", lambda t: edited(t, "cell_size_m = 0.05", "cell_size_m = -1"), "cell_size_m"),
    ("not TOML", lambda t: t + "\n[[[", "<toml>"),
]
SENSOR_CASES = [
    ("unknown key", lambda t: edited(t, "[curve]\n", "[curve]\nslope = 3\n"), "curve.slope"),
    ("bad value", lambda t: edited(t, "tau_decay_s = 15.71", "tau_decay_s = -2"), "tau_decay_s"),
    ("wrong schema version", lambda t: edited(t, "schema_version = 1", "schema_version = 9"), "schema_version"),
]


@pytest.mark.parametrize("tool", ["gsl-run", "swarm-up"])
@pytest.mark.parametrize("what, edit, key", MAP_CASES, ids=[c[0] for c in MAP_CASES])
def test_bad_map_file(tmp_path, run_cli, tool, what, edit, key):
    path = tmp_path / "bad_map.toml"
    path.write_text(edit(MAP))
    proc = run_cli(tool, "--map", str(path))
    assert proc.returncode == 2, proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert str(path) in line and key in line


@pytest.mark.parametrize("tool", ["gsl-run", "swarm-up"])
@pytest.mark.parametrize("what, edit, key", SENSOR_CASES, ids=[c[0] for c in SENSOR_CASES])
def test_bad_sensor_file(tmp_path, run_cli, tool, what, edit, key):
    path = tmp_path / "bad_sensor.toml"
    path.write_text(edit(SENSOR))
    args = ["--set", f"sensor_file={path}"] if tool == "swarm-up" else ["--sensor-file", str(path)]
    proc = run_cli(tool, "--map", "office", *args)
    assert proc.returncode == 2, proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert str(path) in line and key in line


@pytest.mark.parametrize(
    "args, key",
    [
        (["--set", "robot.no_such_key=1"], "robot.no_such_key"),
        (["--set", "robot.allocation.alpha=-1"], "alpha"),
        (["--set", "robot.entropy_threshold_nats=abc"], "entropy_threshold_nats"),
        (["--links", "0-2=0.5"], "link_links"),
        (["--partition", "1@90-30"], "link_partition"),
        (["--burst", "0.1"], "link_burst"),
        (["--link-loss", "1.5"], "link_loss"),
        (["--radio-range-m", "-2"], "link_range_m"),
        (["--robots", "0"], "robots"),
        (["--codec", "float16"], "--codec"),
    ],
)
def test_bad_mission_values(run_cli, args, key):
    proc = run_cli("swarm-up", "--map", "office", *args)
    assert proc.returncode == 2, proc.stderr
    assert key in proc.stderr.strip().splitlines()[-1]


def test_bad_zenoh_config_file(tmp_path):
    path = tmp_path / "bad.json5"
    path.write_text("{ mode: 'peer', listen: { endpoints: [ }")
    proc = subprocess.run(
        [sys.executable, "-m", "tools.swarm_cli", "router", "--zenoh-config", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    line = proc.stderr.strip().splitlines()[-1]
    assert str(path) in line and "zenoh-config" in line


def test_missing_zenoh_config_file(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "tools.swarm_cli", "world", "--zenoh-config", str(tmp_path / "none.json5")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "none.json5" in proc.stderr and "zenoh-config" in proc.stderr


# ------------------------------------------------------------------ the command lines, as a user runs them
# each entry point as its console script runs it (pyproject's [project.scripts] names these functions)
ENTRY = {
    "gsl-run": "from tools.gsl_run import main",
    "gsl-bench": "from tools.bench import main",
    "swarm-up": "from tools.launcher import up_main as main",
    "swarm-robot": "from tools.swarm_cli import robot_main as main",
    "swarm-world": "from tools.swarm_cli import world_main as main",
}


def cli(tool: str, args: list[str], tmp_path: Path, timeout_s: float = 120.0) -> subprocess.CompletedProcess:
    extra = ["--cache-dir", str(tmp_path / "cache")]
    if tool == "gsl-bench":
        extra += ["--maps", "office", "--seeds", "0", "--jobs", "1", "--out", str(tmp_path / "rows.csv")]
    else:
        extra += ["--map", "office", "--max-time-s", "0.4"] if "--max-time-s" not in args else ["--map", "office"]
    if tool == "swarm-robot":
        extra += ["--id", "0"]
    code = f"import sys; {ENTRY[tool]}; sys.exit(main(sys.argv[1:]))"
    return subprocess.run(
        [sys.executable, "-c", code, *args, *extra],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        cwd=ROOT,
    )


CLI_CASES = [  # (tool, flags, what the one line must name, what it must not)
    ("gsl-run", ["--set", "robot.belief_codec=raw-f32"], ["robot.belief_codec", "--codec"], []),
    ("gsl-run", ["--set", "robot.method=infotaxis"], ["robot.method", "--method"], ["--methods"]),
    ("gsl-run", ["--set", "robot.radius_m=0.5"], ["robot.radius_m", "world physics"], []),
    ("gsl-run", ["--set", "robot.poison_xy=[1, 2]"], ["robot.poison_xy", "--faults"], []),
    ("gsl-run", ["--links", "0->9=0.5"], ["link_links", "robot 9", "0..2"], []),
    ("gsl-run", ["--links", "*->3=0.5"], ["link_links", "robot 3"], []),
    ("gsl-run", ["--links", "0->0=0.5"], ["link_links", "self-link"], []),
    ("gsl-run", ["--links", "0->1=1.5"], ["link_links", "[0, 1]"], []),
    ("gsl-run", ["--partition", "5@60-120"], ["link_partition", "robot 5"], []),
    ("gsl-run", ["--faults", "3:stuck"], ["faults"], []),
    ("gsl-run", ["--faults", "1:stuck,1:poison"], ["faults", "two faults"], []),
    ("gsl-run", ["--seed", "-1"], ["seed", ">= 0"], []),
    ("gsl-run", ["--max-time-s", "-5"], ["max_time_s"], ["control_period_s"]),
    ("gsl-run", ["--max-time-s", "0"], ["max_time_s"], []),
    ("gsl-run", ["--set", "control_period_s=0"], ["control_period_s"], ["max_time_s"]),
    ("gsl-run", ["--set", "belief_cell_m=-0.2"], ["belief_cell_m"], []),
    ("gsl-run", ["--link-loss", "-0.5"], ["link_loss"], []),
    ("gsl-run", ["--radio-wall-factor", "2"], ["link_wall_factor", "[0, 1]"], []),
    ("gsl-run", ["--radio-range-m", "3", "--set", "robot.belief_delta=true"], ["link_range_m", "belief_delta"], []),
    ("gsl-run", ["--set", "link_loss=0.2", "--link-loss", "0.1"], ["link_loss", "--link-loss"], []),
    ("gsl-run", ["--set", "seed=3"], ["seed", "--seed"], ["--seeds"]),
    ("gsl-run", ["--set", "map=lab"], ["map", "--map"], ["--maps"]),
    ("gsl-bench", ["--set", "seed=3"], ["seed", "--seeds"], []),
    ("gsl-bench", ["--set", "method=infotaxis"], ["method", "--methods"], []),
    ("gsl-bench", ["--set", "robot.belief_codec=raw-f32"], ["robot.belief_codec", "--set belief_codec"], []),
    ("gsl-bench", ["--set", "link_links=0->9=0.5"], ["link_links", "robot 9"], []),
    ("gsl-bench", ["--set", "max_time_s=-5"], ["max_time_s"], ["control_period_s"]),
    ("swarm-up", ["--set", "robot.radius_m=0.5"], ["robot.radius_m"], []),
    ("swarm-up", ["--seed", "-1"], ["seed"], []),
    ("swarm-robot", ["--partition", "5@60-120"], ["link_partition", "robot 5"], []),
    ("swarm-world", ["--set", "seed=3"], ["seed", "--seed"], ["--seeds"]),
]


@pytest.mark.parametrize("tool, args, named, unnamed", CLI_CASES, ids=[f"{c[0]} {' '.join(c[1])}" for c in CLI_CASES])
def test_a_bad_mission_flag_exits_2_with_one_line_naming_the_key(tmp_path, tool, args, named, unnamed):
    proc = cli(tool, args, tmp_path)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and lines[0].startswith(f"{tool}: "), proc.stderr
    for text in named:
        assert text in lines[0], (text, lines[0])
    for text in unnamed:
        assert text not in lines[0], (text, lines[0])


def test_valid_specifications_still_fly(tmp_path, wind_cache_dir):
    """The checks refuse only what is wrong: a wildcard, a partition and a burst of the team run."""
    args = ["--links", "*->2=0.5,0->1=0.2", "--partition", "1@0-60", "--burst", "0.05,0.3", "--json"]
    proc = subprocess.run(
        [sys.executable, "-m", "tools.gsl_run", "--map", "office", "--max-time-s", "0.4", *args]
        + ["--cache-dir", str(wind_cache_dir)],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    record = json.loads(proc.stdout)
    assert (record["link_links"], record["link_partition"]) == ("*->2=0.5,0->1=0.2", "1@0-60")


# ------------------------------------------------------------------------------- the typed values
def test_the_specifications_are_parsed_once_into_typed_values():
    config = MissionConfig(
        robots=4,
        link_loss=0.1,
        link_links="0->2=0.5, *->1=0.2; 3->*=1",
        link_partition="0,1@30-90;2@100-160",
        link_burst="0.05,0.3",
        faults="1:stuck,3:poison",
    )
    assert config.link_spec() == LinkLossSpec(
        0.1,
        {"0->2": 0.5, "*->1": 0.2, "3->*": 1.0},
        (Partition((0, 1), 30.0, 90.0), Partition((2,), 100.0, 160.0)),
        LinkBurst(0.05, 0.3, 1.0),
    )
    assert config.fault_map() == {1: "stuck", 3: "poison"}
    assert config.link_spec() is config.link_spec()  # parsed in __post_init__, not per call


def test_the_typed_values_survive_the_mission_file(tmp_path):
    config = MissionConfig(robots=4, link_links="*->3=0.4", link_partition="2@10-20", faults="0:reversed")
    back = read_mission(write_mission(config, tmp_path / "m.json"))
    assert back == config and back.link_spec() == config.link_spec() and back.fault_map() == config.fault_map()


@pytest.mark.parametrize(
    "kwargs, key",
    [
        ({"link_links": "0->3=0.5"}, "link_links"),
        ({"link_links": "*->3=0.5"}, "link_links"),
        ({"link_links": "2->2=0.5"}, "link_links"),
        ({"link_links": "*->*=0.5"}, "link_links"),
        ({"link_links": "0->1=-0.1"}, "link_links"),
        ({"link_partition": "0,3@1-2"}, "link_partition"),
        ({"faults": "-1:stuck"}, "faults"),
        ({"seed": -1}, "seed"),
        ({"seed": "3"}, "seed"),
        ({"robots": 2.0}, "robots"),
        ({"max_time_s": float("inf")}, "max_time_s"),
        ({"control_period_s": -0.2}, "control_period_s"),
        ({"link_loss": float("nan")}, "link_loss"),
        ({"link_range_m": float("nan")}, "link_range_m"),
        ({"link_wall_factor": -0.5}, "link_wall_factor"),
    ],
)
def test_a_bad_value_names_its_key(kwargs, key):
    with pytest.raises(ConfigError) as info:
        MissionConfig(**kwargs)
    assert info.value.key == key


def test_a_mission_file_cannot_set_what_the_build_overrides(tmp_path):
    data = MissionConfig().to_dict()
    data["robot"]["belief_codec"] = "raw-f32"
    path = tmp_path / "m.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match="robot.belief_codec.*belief_codec") as info:
        read_mission(path)
    assert info.value.path == str(path)


def test_the_override_keys_of_the_committed_rows_keep_working():
    """NO change of results: every overrides cell of docs/results still applies, to the same values."""
    from tools.bench import BENCH_FLAGS

    cells = set()
    for path in sorted((ROOT / "docs" / "results").rglob("*.csv")):
        with path.open(newline="") as fh:
            cells |= {(row["overrides"], int(row["robots"])) for row in csv.DictReader(fh) if row.get("overrides")}
    assert cells
    for text, robots in cells:
        overrides = json.loads(text)
        config = apply_overrides(MissionConfig(robots=robots), overrides, flags=BENCH_FLAGS)
        for key, value in overrides.items():
            got = config
            for part in key.split("."):
                got = getattr(got, part)
            assert got == (tuple(value) if isinstance(value, list) else value), key


def _keys(obj, prefix=""):
    for f in fields(obj):
        value = getattr(obj, f.name)
        if is_dataclass(value):
            yield from _keys(value, f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}"


def test_every_mission_key_is_documented():
    text = (ROOT / "docs" / "settings.md").read_text()
    missing = [key for key in _keys(MissionConfig()) if f"`{key}`" not in text]
    assert not missing, f"docs/settings.md lacks {missing}"
