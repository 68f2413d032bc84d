"""Every config section: a bad value or an unknown key gives one line naming the file and the key,
and exit code 2, at start — before any process or simulation runs."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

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
