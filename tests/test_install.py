"""The package works installed, not only checked out: build the wheel, install it into a fresh
venv that sees the dependencies but not the checkout, and fly a mission with gsl-run and with
swarm-up from a folder outside the repository (the built-in maps, the sensor type and the Zenoh
examples must come from the wheel's package data).

Offline: the wheel is built without build isolation and installed with --no-index --no-deps;
the fresh venv reaches the dependencies through a .pth file naming this venv's site-packages
(a folder named in a .pth file is not scanned for .pth files, so this venv's editable install of
the checkout stays invisible). Every process started is ended by its PID; waits have deadlines."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
from swarm_helpers import wait_gone

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
# what a source tree needs to build; the rest of the checkout stays behind
IGNORE = shutil.ignore_patterns(
    ".git",
    ".venv",
    "out",
    "build",
    "*.egg-info",
    "__pycache__",
    ".pytest_cache",
    ".hypothesis",
    "docs",
    "benchmarks",
    "tests",
)


def _run(argv: list[str], timeout_s: float, **kwargs) -> subprocess.CompletedProcess:
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=timeout_s, **kwargs)
    assert proc.returncode == 0, (
        f"{' '.join(map(str, argv))} -> {proc.returncode}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    )
    return proc


class Installed:
    """A fresh venv with the wheel installed, a working folder outside the repository and the
    environment to run its console scripts in."""

    def __init__(self, venv: Path, cwd: Path, env: dict[str, str]):
        self.venv, self.cwd, self.env = venv, cwd, env
        self.bin = venv / "bin"

    def run(self, script: str, *args: str, timeout_s: float) -> subprocess.CompletedProcess:
        return _run([str(self.bin / script), *args], timeout_s, cwd=self.cwd, env=self.env)


@pytest.fixture(scope="module")
def installed(tmp_path_factory, wind_cache_dir) -> Installed:
    tmp = tmp_path_factory.mktemp("install")
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=IGNORE)
    wheels = tmp / "wheels"
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "--quiet",
            "-w",
            str(wheels),
            str(src),
        ],
        300,
        cwd=tmp,
    )
    (wheel,) = wheels.glob("gsl_swarm-*.whl")

    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], 120)
    py = venv / "bin" / "python"
    _run(
        [sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "--no-index", "--quiet", str(wheel)],
        300,
    )
    site = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], 60).stdout.strip())
    ours = dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib"))
    (site / "_gsl_test_dependencies.pth").write_text("".join(f"{p}\n" for p in ours))

    work = tmp / "work"  # not the repository: the checkout must not be importable from here
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env.update(GSL_SWARM_CACHE=str(wind_cache_dir), PYTHONUNBUFFERED="1", PATH=f"{venv / 'bin'}:{env.get('PATH', '')}")
    return Installed(venv, work, env)


def test_the_installed_package_is_the_wheel_with_its_data(installed):
    probe = (
        "import json, configs, knowledge, swarm, tools, world\n"
        "from knowledge.ddpm import DEFAULT_CHECKPOINT\n"
        "from world.maps import builtin_map_names\n"
        "from swarm.sensor import builtin_sensor_file\n"
        "from tools.zenoh_acl import builtin_zenoh_config_names\n"
        "print(json.dumps({'files': [m.__file__ for m in (configs, knowledge, swarm, tools, world)],\n"
        "                  'checkpoint': str(DEFAULT_CHECKPOINT),\n"
        "                  'maps': builtin_map_names(), 'sensor': str(builtin_sensor_file()),\n"
        "                  'zenoh': builtin_zenoh_config_names()}))\n"
    )
    out = json.loads(installed.run("python", "-c", probe, timeout_s=60).stdout)
    site = str(installed.venv)
    assert all(f.startswith(site) for f in out["files"]), out["files"]
    assert out["maps"] == ["lab", "office", "warehouse", "wind_tunnel"]
    assert out["sensor"].startswith(site) and Path(out["sensor"]).is_file()
    assert out["checkpoint"].startswith(site) and Path(out["checkpoint"]).is_file()  # the DDPM's weights
    assert {"peer", "router", "client", "router-acl"} <= set(out["zenoh"])


def test_gsl_run_flies_a_mission_installed(installed):
    proc = installed.run("gsl-run", "--map", "office", "--max-time-s", "20", "--json", timeout_s=400)
    record = json.loads(proc.stdout.strip().splitlines()[-1])
    assert record["map"] == "office" and record["robots"] >= 1
    assert not (installed.cwd / "configs").exists()


@pytest.mark.zenoh
def test_swarm_up_flies_a_mission_installed(installed):
    """swarm-up on loopback (peer topology, no multicast scouting): the world and 2 robot
    processes, all started from the installed scripts."""
    out = installed.cwd / "swarm"
    stderr_path = installed.cwd / "swarm-up.err"
    with open(stderr_path, "w") as err:
        proc = subprocess.Popen(
            [
                str(installed.bin / "swarm-up"),
                "--robots",
                "2",
                "--map",
                "office",
                "--max-time-s",
                "20",
                "--json",
                "--quiet",
                "--out",
                str(out),
            ],
            cwd=installed.cwd,
            env=installed.env,
            stdout=subprocess.PIPE,
            stderr=err,
            text=True,
        )
        children: list[int] = []
        try:
            stdout, _ = proc.communicate(timeout=400)
        finally:
            log = stderr_path.read_text()
            for m in re.finditer(r"swarm-up: started (.*)", log):
                children += [int(pid) for pid in re.findall(r"\(pid (\d+)\)", m.group(1))]
            if proc.poll() is None:  # past the deadline: end swarm-up by its PID, then its children
                proc.terminate()
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(timeout=30)
            left = wait_gone(children, timeout_s=30)
    assert proc.returncode == 0, log[-4000:]
    assert children and left == [], (children, left)
    record = json.loads(stdout.strip().splitlines()[-1])
    assert record["map"] == "office" and record["robots"] == 2
    assert (out / "result.json").is_file()
    assert (out / "mission.png").stat().st_size > 0 and f"figure of the trajectories in {out / 'mission.png'}" in log
