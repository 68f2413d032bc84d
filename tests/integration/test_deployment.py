"""A real multi-host deployment on one machine: three network namespaces ("hosts") joined by veth
pairs, one Zenoh router per host linked to the others across the veths, and every swarm process a
client of its own host's router on 127.0.0.1 (each namespace has its own loopback).

    host A (netns A): router A + world      10.77.1.1 (to B), 10.77.2.1 (to C)
    host B (netns B): router B + robots 0 1 10.77.1.2
    host C (netns C): router C + robot 2    10.77.2.2

Every process is started with ``ip netns exec NS python -m tools.swarm_cli ROLE --zenoh-config
FILE ...`` (the commands of docs/deployment.md) and ended by its PID; the namespaces are deleted
in the fixture teardown, even when a test fails. The mission's record must equal the one-host
batch record for the same seed.

Needs root and ``ip`` with network namespaces and veth: without the ``ip`` binary, without root, or
when ``ip`` reports no permission or no kernel support, the tests are skipped with the reason; any
other failure to build the hosts fails them.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tools.batch import run_mission
from tools.launcher import _die_with_parent
from tools.mission import MissionConfig, mission_knowledge
from tools.zenoh_acl import client_config, router_config, write

pytestmark = pytest.mark.zenoh

REPO = Path(__file__).resolve().parents[2]
VOLATILE = ("wall_s", "loop_wall_s", "runtime", "robots_reported", "belief_latency_ms", "messages_late")
MISSION = ["--map", "office", "--robots", "3", "--seed", "3", "--max-time-s", "40"]
PORT = 7447
ROBOT_HOST = {0: "b", 1: "b", 2: "c"}
ROUTER_ADDR = {"b": "10.77.1.1", "c": "10.77.2.1"}  # router A as seen from host B / host C


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20, check=check)


# what `ip` prints when this machine cannot do it at all (no privilege in a sandbox, no kernel
# support); any other error of `ip netns add` / `ip link add` fails the test
_NO_CAPABILITY = (
    "Operation not permitted",
    "Permission denied",
    "Unknown device type",
    "Operation not supported",
    "Read-only file system",
    "Function not implemented",
)


def _missing_capability(stderr: str) -> bool:
    return any(text in stderr for text in _NO_CAPABILITY)


@pytest.fixture(scope="module")
def hosts():
    """{"a"|"b"|"c": namespace name}: three hosts, A linked to B and to C by veth pairs."""
    if shutil.which("ip") is None:
        pytest.skip("the `ip` command (iproute2) is not installed: no network namespaces")
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root (CAP_NET_ADMIN); run as root to test the multi-host deployment")
    tag = f"{os.getpid() % 100000}"
    ns = {h: f"gsl{tag}{h}" for h in "abc"}
    made: list[str] = []
    try:
        for name in ns.values():
            r = _ip("netns", "add", name, check=False)
            if r.returncode != 0:
                what = f"cannot create a network namespace (`ip netns add {name}`): {r.stderr.strip()}"
                if _missing_capability(r.stderr):
                    pytest.skip(what)
                pytest.fail(what)
            made.append(name)
        for peer, subnet in (("b", 1), ("c", 2)):
            va, vp = f"gv{tag}a{peer}", f"gv{tag}{peer}a"  # <= 15 characters
            r = _ip(
                "link", "add", va, "netns", ns["a"], "type", "veth", "peer", "name", vp, "netns", ns[peer], check=False
            )
            if r.returncode != 0:
                # namespaces work here: a veth pair that cannot be made is a failure, unless the
                # kernel has no veth driver or the sandbox forbids it
                what = f"cannot create a veth pair between namespaces: {r.stderr.strip()}"
                if _missing_capability(r.stderr):
                    pytest.skip(what)
                pytest.fail(what)
            _ip("-n", ns["a"], "addr", "add", f"10.77.{subnet}.1/24", "dev", va)
            _ip("-n", ns[peer], "addr", "add", f"10.77.{subnet}.2/24", "dev", vp)
            _ip("-n", ns["a"], "link", "set", va, "up")
            _ip("-n", ns[peer], "link", "set", vp, "up")
        for name in ns.values():
            _ip("-n", name, "link", "set", "lo", "up")
        yield ns
    finally:
        for name in made:
            _ip("netns", "del", name, check=False)


class Proc:
    """One swarm process in a namespace; its output goes to a log file that the test reads."""

    def __init__(self, name: str, ns: str, argv: list[str], log_dir: Path, env: dict, module: str):
        self.name = name
        self.log = log_dir / f"{name}.log"
        self._f = open(self.log, "w")
        self.proc = subprocess.Popen(
            ["ip", "netns", "exec", ns, sys.executable, "-m", module, *argv],
            cwd=REPO,
            env=env,
            stdout=self._f,
            stderr=subprocess.STDOUT,
            preexec_fn=_die_with_parent,
        )  # `ip netns exec` execs: same PID

    @property
    def pid(self) -> int:
        return self.proc.pid

    def text(self) -> str:
        return self.log.read_text(errors="replace")

    def wait_for(self, pattern: str, timeout_s: float) -> re.Match:
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while True:
            if m := rx.search(self.text()):
                return m
            if self.proc.poll() is not None:
                raise AssertionError(
                    f"{self.name} exited ({self.proc.returncode}) before printing {pattern!r}:\n" + self.text()[-3000:]
                )
            if time.monotonic() > deadline:
                raise AssertionError(f"{self.name}: no {pattern!r} within {timeout_s} s:\n" + self.text()[-3000:])
            time.sleep(0.1)  # polling a log file, with a deadline

    def wait_exit(self, timeout_s: float) -> int:
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"{self.name} still running after {timeout_s} s:\n" + self.text()[-3000:]) from None

    def stop(self) -> None:
        if self.proc.poll() is None:
            os.kill(self.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.kill(self.pid, signal.SIGKILL)
                self.proc.wait(timeout=5)
        self._f.close()


@pytest.fixture(scope="module")
def warm_office(wind_cache_dir):
    """The office's wind field and plume table solved once here: the children only read the cache."""
    mission_knowledge(MissionConfig(map="office"), wind_cache_dir)
    return wind_cache_dir


@pytest.fixture(scope="module")
def batch_record(warm_office):
    record, _ = run_mission(MissionConfig(map="office", seed=3, max_time_s=40.0), cache_dir=warm_office)
    return record


@pytest.fixture
def launch(hosts, warm_office, tmp_path):
    """launch(name, host, argv) starts ``python -m tools.swarm_cli ARGV`` (or another module) in that
    host's namespace; every process is ended by its PID at teardown, whatever happened."""
    env = dict(os.environ, GSL_SWARM_CACHE=str(warm_office), PYTHONUNBUFFERED="1", NUMBA_NUM_THREADS="1")
    procs: list[Proc] = []

    def start(name: str, host: str, argv: list[str], module: str = "tools.swarm_cli") -> Proc:
        p = Proc(name, hosts[host], argv, tmp_path, env, module)
        procs.append(p)
        return p

    yield start
    for p in reversed(procs):
        p.stop()


def _configs(tmp_path: Path, secure: bool) -> dict[str, Path]:
    """Zenoh configs of every process (the ones docs/deployment.md has you write on each host)."""
    cfg = tmp_path / "zenoh"
    cfg.mkdir()
    sec: dict[str, dict] = {}
    scheme = "tcp"
    acl = {}
    if secure:  # mutual TLS everywhere, access control by certificate common name on every router
        scheme = "tls"
        certs = tmp_path / "certs"
        subprocess.run(
            [
                "bash",
                str(REPO / "scripts" / "make-certs.sh"),
                str(certs),
                "router-a@10.77.1.1,10.77.2.1",
                "router-b@10.77.1.2",
                "router-c@10.77.2.2",
                "world",
                "tool",
                "robot0",
                "robot1",
                "robot2",
            ],
            check=True,
            capture_output=True,
            timeout=60,
        )
        sec = {
            n: {
                "ca": str(certs / "ca.pem"),
                "cert": str(certs / f"{n}.pem"),
                "key": str(certs / f"{n}.key"),
                "mtls": True,
            }
            for n in ("router-a", "router-b", "router-c", "world", "tool", "robot0", "robot1", "robot2")
        }
        acl = {"robots": 3, "by": "cn", "router_cns": ["router-a", "router-b", "router-c"]}
    local = f"{scheme}/127.0.0.1:{PORT}"
    files = {
        "router-a": write(
            cfg / "router-a.json5", router_config([f"{scheme}/0.0.0.0:{PORT}"], [], **acl, **sec.get("router-a", {}))
        ),
        "router-b": write(
            cfg / "router-b.json5",
            router_config([local], [f"{scheme}/{ROUTER_ADDR['b']}:{PORT}"], **acl, **sec.get("router-b", {})),
        ),
        "router-c": write(
            cfg / "router-c.json5",
            router_config([local], [f"{scheme}/{ROUTER_ADDR['c']}:{PORT}"], **acl, **sec.get("router-c", {})),
        ),
        "world": write(cfg / "world.json5", client_config([local], **sec.get("world", {}))),
        "tool": write(cfg / "tool.json5", client_config([local], **sec.get("tool", {}))),
    }
    for rid in ROBOT_HOST:
        files[f"robot{rid}"] = write(cfg / f"robot{rid}.json5", client_config([local], **sec.get(f"robot{rid}", {})))
    return files


@pytest.mark.parametrize("secure", [False, True], ids=["tcp", "mtls-acl"])
def test_three_host_mission_equals_the_batch_record(launch, batch_record, tmp_path, secure):
    files = _configs(tmp_path, secure)
    routers = [launch(f"router-{h}", h, ["router", "--zenoh-config", str(files[f"router-{h}"])]) for h in "abc"]
    for r in routers:
        r.wait_for(r"ready", 60)
    result = tmp_path / "result.json"
    world = launch(
        "world",
        "a",
        [
            "world",
            *MISSION,
            "--zenoh-config",
            str(files["world"]),
            "--result",
            str(result),
            "--trajectory",
            str(tmp_path / "trajectory.npz"),
        ],
    )
    world.wait_for(r"waiting for 3 robots", 120)
    # swarm check on host C, started before the robots: it waits until every robot's liveliness
    # token (two of them from host B) is visible through router C
    check = launch(
        "check-c",
        "c",
        ["--robots", "3", "--wait-s", "120", "--zenoh-config", str(files["tool"])],
        module="tools.check_node",
    )
    robots = [
        launch(f"robot{rid}", host, ["robot", "--id", str(rid), *MISSION, "--zenoh-config", str(files[f"robot{rid}"])])
        for rid, host in ROBOT_HOST.items()
    ]
    assert check.wait_exit(150) == 0 and "all 3 robots alive" in check.text(), check.text()
    world.wait_for(r"mission starts", 150)
    assert world.wait_exit(180) == 0, world.text()[-3000:]
    for r in robots:
        assert r.wait_exit(30) == 0, r.text()[-3000:]
    record = json.loads(result.read_text())
    assert record["robots_reported"] == [0, 1, 2]
    assert record["messages_dropped"] == 0 and record["messages_malformed"] == 0

    def drop(rec: dict) -> dict:
        return {k: v for k, v in rec.items() if k not in VOLATILE}

    assert drop(record) == drop(batch_record)
    # every robot saw the liveliness tokens of both peers, across the hosts, before it started
    for r in robots:
        assert "2 peers alive" in r.text(), r.text()[-2000:]


def test_only_a_missing_capability_skips_the_deployment():
    """The hosts fixture skips when this machine cannot make namespaces or veths at all, and fails on
    any other error (a name clash, a broken iproute2)."""
    assert _missing_capability("mount --make-shared /run/netns failed: Operation not permitted")
    assert _missing_capability("Error: Unknown device type.")
    assert not _missing_capability('Cannot create namespace file "/run/netns/gsl1a": File exists')
    assert not _missing_capability("RTNETLINK answers: File exists")
