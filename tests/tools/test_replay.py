"""gsl-replay (docs/replay.md): a readings table of a simulated mission replays to the robots' own
local beliefs and an estimate within 0.5 m of the source; the ranks make any strictly increasing
transform of the values give the same beliefs; bad input exits 2 naming the file and the column
or line; a recorded 3-robot swarm mission replays bit for bit, and a changed belief is found."""

from __future__ import annotations

import csv
import json
import re
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from swarm_helpers import run_swarm_up

from tools import replay
from tools.batch import run_mission
from tools.mission import MissionConfig, mission_knowledge

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def flown(wind_cache_dir):
    """The default mission (wind_tunnel, seed 0) in the batch runtime: it declares after 83 s."""
    record, mission = run_mission(MissionConfig(), cache_dir=wind_cache_dir)
    return record, mission


def write_table(path: Path, mission, transform=lambda v: v, wind: bool = False) -> Path:
    """Each robot's readings (t, x, y, the sensor's voltage) as the table's rows, robots interleaved."""
    rows = []
    for r in mission.robots:
        for t, x, y, v in r.readings:
            rows.append((t, r.id, x, y, transform(v)))
    rows.sort(key=lambda row: (row[0], row[1]))
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t_s", "robot", "x_m", "y_m", "value", *(["wind_u_mps", "wind_v_mps"] if wind else [])])
        for row in rows:
            w.writerow([repr(float(c)) if isinstance(c, float) else c for c in row] + (["0.5", "0.0"] if wind else []))
    return path


def run(capsys, *argv: str) -> tuple[int, str, str]:
    rc = replay.main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_a_logged_table_replays_to_the_robots_beliefs_and_the_source(flown, tmp_path, capsys, wind_cache_dir):
    record, mission = flown
    table = write_table(tmp_path / "readings.csv", mission)
    sx, sy = record["true_source_xy_m"]
    out = tmp_path / "out"
    rc, stdout, _ = run(
        capsys, "--readings", str(table), "--source", f"{sx},{sy}", "--out", str(out), "--json",
        "--cache-dir", str(wind_cache_dir),
    )  # fmt: skip
    assert rc == 0
    summary = json.loads(stdout)  # exactly one JSON document on stdout
    assert summary["error_m"] <= 0.5 and summary["success"] and summary["credible_contains_source"]
    assert summary["robots"] == [0, 1, 2] and sum(summary["readings"].values()) == sum(record["measurements"])
    assert json.loads((out / "replay.json").read_text()) == summary
    assert (out / "replay.png").stat().st_size > 10_000
    beliefs = np.load(out / "beliefs.npz")
    n = mission.grid.n_candidates
    assert (
        beliefs["local_log_belief"].shape == (len(beliefs["t_s"]), 3, n) and beliefs["fused_log_belief"].shape[1] == n
    )
    assert np.all(np.diff(beliefs["t_s"]) > 0)
    # each robot's estimator ends exactly where the robot's own did: the same classes, the same readings
    for k, robot in enumerate(mission.robots):
        assert np.array_equal(beliefs["local_log_belief"][-1, k], robot.local_belief())


def test_any_strictly_increasing_transform_of_the_values_gives_the_same_beliefs(
    flown, tmp_path, capsys, wind_cache_dir
):
    _, mission = flown
    results = []
    for name, f, kind in (
        ("plain", lambda v: v, "rising"),
        ("affine", lambda v: 3 * v + 7, "rising"),
        ("exp", np.exp, "rising"),
        ("negated", lambda v: -v, "falling"),
    ):
        table = write_table(tmp_path / f"{name}.csv", mission, f)
        out = tmp_path / name
        args = ["--readings", str(table), "--value", kind, "--every-s", "20", "--out", str(out), "--no-figure"]
        rc, _, err = run(capsys, *args, "--cache-dir", str(wind_cache_dir), "-q")
        assert rc == 0, err
        b = np.load(out / "beliefs.npz")
        results.append((b["local_log_belief"], b["fused_log_belief"]))
    for local, fused in results[1:]:
        assert np.array_equal(local, results[0][0]) and np.array_equal(fused, results[0][1])


def test_a_table_with_wind_weighs_and_reports_the_wind(flown, tmp_path, capsys, wind_cache_dir):
    _, mission = flown
    table = write_table(tmp_path / "wind.csv", mission, wind=True)
    rc, stdout, err = run(
        capsys, "--readings", str(table), "--out", str(tmp_path / "o"), "--json", "--no-figure",
        "--cache-dir", str(wind_cache_dir),
    )  # fmt: skip
    assert rc == 0, err
    summary = json.loads(stdout)
    assert summary["wind"] and set(summary["wind_fit"]) == {"0", "1", "2"}


BAD_TABLES = {
    "missing column": ("t_s,robot,x_m,y_m\n1,0,1,1\n", r"column 'value': missing"),
    "unknown robot": ("t_s,robot,x_m,y_m,value\n1,0,1,1,2.0\n2,7,1,1,2.1\n", r"line 3: unknown robot 7"),
    "not a number": ("t_s,robot,x_m,y_m,value\n1,0,1,1,2.0\n2,0,1,one,2.1\n", r"line 3: column 'y_m': 'one'"),
    "not an id": ("t_s,robot,x_m,y_m,value\n1,0.5,1,1,2.0\n", r"line 2: column 'robot'"),
    "outside the map": ("t_s,robot,x_m,y_m,value\n1,0,1,1,2.0\n2,0,11,1,2.1\n", r"line 3: position \(11, 1\)"),
    "half a wind": ("t_s,robot,x_m,y_m,value,wind_u_mps\n1,0,1,1,2,0.3\n", r"column 'wind_v_mps': missing"),
    "only a header": ("t_s,robot,x_m,y_m,value\n", r"no readings"),
    "short row": ("t_s,robot,x_m,y_m,value\n1,0,1\n", r"line 2: 3 cells"),
}


@pytest.mark.parametrize("case", sorted(BAD_TABLES))
def test_a_malformed_table_exits_2_naming_the_problem(case, tmp_path, capsys, wind_cache_dir):
    text, pattern = BAD_TABLES[case]
    path = tmp_path / "bad.csv"
    path.write_text(text)
    rc, stdout, err = run(
        capsys, "--readings", str(path), "--out", str(tmp_path / "o"), "--cache-dir", str(wind_cache_dir)
    )
    assert rc == 2 and stdout == ""
    assert err.startswith(f"gsl-replay: {path}: ") and re.search(pattern, err), err


def test_a_file_that_is_not_mcap_and_a_table_of_another_method_exit_2(tmp_path, capsys, wind_cache_dir):
    path = tmp_path / "mission.mcap"
    path.write_text("t_s,robot,x_m,y_m,value\n")
    rc, _, err = run(capsys, "--mcap", str(path), "--out", str(tmp_path / "o"))
    assert rc == 2 and f"{path}: <file>: not an MCAP file" in err
    rc, _, err = run(capsys, "--mcap", str(tmp_path / "none.mcap"), "--out", str(tmp_path / "o"))
    assert rc == 2 and "cannot read the recording" in err
    table = tmp_path / "t.csv"
    table.write_text("t_s,robot,x_m,y_m,value\n1,0,1,1,2\n")
    rc, _, err = run(capsys, "--readings", str(table), "--method", "surge-cast", "--cache-dir", str(wind_cache_dir))
    assert rc == 2 and "rank-based methods" in err


def test_an_mcap_without_the_recorders_metadata_and_mission_flags_with_mcap_exit_2(tmp_path, capsys):
    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        w.finish()
    rc, _, err = run(capsys, "--mcap", str(path), "--out", str(tmp_path / "o"))
    assert rc == 2 and f"{path}: metadata 'run': missing" in err
    rc, _, err = run(capsys, "--mcap", str(path), "--seed", "4", "--out", str(tmp_path / "o"))
    assert rc == 2 and "the mission is the recording's" in err


# ---------------------------------------------------------------------------- a recording
@pytest.fixture(scope="module")
def recording(wind_cache_dir, tmp_path_factory):
    """swarm-up --record of the default 3-robot mission (wind_tunnel, seed 0; it declares after
    83 s simulated, 10-20 s of wall time) with 30 % link loss, so that the robots recover lost
    beliefs from each other; on loopback with Zenoh's multicast scouting off (the launcher's
    default); every process is ended by its PID."""
    mission_knowledge(MissionConfig(), wind_cache_dir)
    out = tmp_path_factory.mktemp("replay-recording")
    mcap = out / "mission.mcap"
    argv = ["--json", "--quiet", "--out", str(out), "--record", str(mcap), "--link-loss", "0.3"]
    t0 = time.perf_counter()
    rc, stdout, stderr, left = run_swarm_up(argv, wind_cache_dir, ROOT)
    assert rc == 0 and not left, stderr[-3000:]
    print(f"recorded the mission in {time.perf_counter() - t0:.1f} s of wall time")
    return mcap, json.loads(stdout.strip().splitlines()[-1])


@pytest.mark.zenoh
def test_a_recorded_swarm_mission_replays_bit_for_bit(recording, tmp_path, capsys, wind_cache_dir):
    mcap, record = recording
    out = tmp_path / "out"
    rc, stdout, err = run(capsys, "--mcap", str(mcap), "--out", str(out), "--json", "--cache-dir", str(wind_cache_dir))
    assert rc == 0, err
    summary = json.loads(stdout)
    assert summary["all_identical"], summary["beliefs_check"]
    for rid, check in summary["beliefs_check"].items():
        assert check["recorded"] == check["replayed"] == check["identical"] > 1, (rid, check)
        assert check["text"] == f"{check['identical']} beliefs, all identical"
        assert check["commands"] > 0 and check["commands_differ"] == 0
    # the lost beliefs were asked for again and served from the peers' recorded publications
    assert sum(c["recoveries"] for c in summary["beliefs_check"].values()) > 0 and record["recovery"]["replies"] > 0
    # the replayed robots declare what the swarm declared
    assert summary["declared_xy_m"] == record["declared_xy_m"] and summary["declared"] == record["declared"]
    assert summary["true_source_xy_m"] == record["true_source_xy_m"]
    assert summary["iterations"] == record["iterations"]
    assert np.load(out / "beliefs.npz")["fused_log_belief"].shape[0] >= 1 and (out / "replay.png").exists()


@pytest.mark.zenoh
def test_a_belief_that_differs_from_the_robots_is_named(recording, tmp_path, capsys, wind_cache_dir):
    mcap, _ = recording
    changed = tmp_path / "changed.mcap"
    seq = tamper(mcap, changed, "gsl/belief/1")
    rc, stdout, _ = run(capsys, "--mcap", str(changed), "--out", str(tmp_path / "o"), "--json", "--no-figure")
    assert rc == 1
    check = json.loads(stdout)["beliefs_check"]
    assert check["0"]["text"].endswith("all identical") and check["2"]["text"].endswith("all identical")
    assert re.fullmatch(
        rf"first difference: belief seq {seq} \(iteration 1, t_sim [\d.]+ s\): pose", check["1"]["text"]
    )


@pytest.mark.zenoh
def test_a_recording_with_a_robot_outside_the_team_exits_2(recording, tmp_path, capsys, wind_cache_dir):
    mcap, _ = recording
    changed = tmp_path / "seven.mcap"
    tamper(mcap, changed, "gsl/belief/1", extra="gsl/belief/7")
    rc, _, err = run(capsys, "--mcap", str(changed), "--out", str(tmp_path / "o"), "--cache-dir", str(wind_cache_dir))
    assert rc == 2 and f"{changed}: channel 'gsl/belief/7': unknown robot 7" in err


def tamper(src: Path, dst: Path, topic: str, extra: str | None = None) -> int:
    """A copy of the recording whose second belief on ``topic`` has its pose moved by 1 mm (or,
    with ``extra``, is also sent on that key instead); its seq."""
    with open(src, "rb") as f:
        reader = make_reader(f)
        meta = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
        msgs = [(c, m) for _, c, m in reader.iter_messages(log_time_order=True) if c.message_encoding == "msgpack"]
    seen, seq = 0, -1
    with open(dst, "wb") as f:
        w = Writer(f)
        w.start()
        channels: dict[str, int] = {}
        for c, m in msgs:
            if c.topic not in channels:
                channels[c.topic] = w.register_channel(topic=c.topic, message_encoding="msgpack", schema_id=0)
            data = m.data
            if c.topic == topic:
                seen += 1
                if seen == 2 and extra is not None:
                    if extra not in channels:
                        channels[extra] = w.register_channel(topic=extra, message_encoding="msgpack", schema_id=0)
                    w.add_message(channels[extra], log_time=m.log_time, data=data, publish_time=m.publish_time)
                elif seen == 2:
                    d = msgpack.unpackb(data, raw=False)
                    d["pose"][0] += 1e-3
                    seq, data = d["seq"], msgpack.packb(d, use_bin_type=True)
            w.add_message(channels[c.topic], log_time=m.log_time, data=data, publish_time=m.publish_time)
        for name, data in meta:
            w.add_metadata(name, data)
        w.finish()
    return seq


@pytest.mark.zenoh
def test_a_recorded_mission_with_a_radio_of_limited_range_replays_bit_for_bit(tmp_path, capsys, wind_cache_dir):
    """docs/radio.md: the relays are recorded on gsl/relay/<id> and replayed into each robot like its
    peers' shares, and each robot's radio decides from the recorded clocks' poses as it did live."""
    mission_knowledge(MissionConfig(), wind_cache_dir)
    mcap = tmp_path / "radio.mcap"
    argv = ["--json", "--quiet", "--out", str(tmp_path / "run"), "--record", str(mcap), "--max-time-s", "120"]
    rc, stdout, stderr, left = run_swarm_up(
        argv + ["--radio-range-m", "2", "--radio-wall-factor", "0.5"], wind_cache_dir, ROOT
    )
    assert rc == 0 and not left, stderr[-3000:]
    record = json.loads(stdout.strip().splitlines()[-1])
    assert record["radio"]["relays"] > 0 and record["radio"]["unheard"] > 0
    rc, out, err = run(
        capsys, "--mcap", str(mcap), "--out", str(tmp_path / "out"), "--json", "--cache-dir", str(wind_cache_dir)
    )
    assert rc == 0, err
    summary = json.loads(out)
    assert summary["all_identical"], summary["beliefs_check"]
    assert summary["declared_xy_m"] == record["declared_xy_m"] and summary["iterations"] == record["iterations"]
