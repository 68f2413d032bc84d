"""Batch missions: determinism under a seed, one allocation for the whole team, the result record,
link loss, and gsl-run."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from swarm.errors import ConfigError
from tools.batch import LinkModel, run_mission
from tools.gsl_run import main as gsl_run
from tools.mission import MissionConfig

pytestmark = pytest.mark.slow

RECORD_KEYS = {
    "map",
    "seed",
    "method",
    "sensors",
    "robots",
    "true_source_xy_m",
    "declared_xy_m",
    "error_m",
    "success",
    "team_path_m",
    "iterations",
    "t_sim_s",
    "wall_s",
    "final_entropy",
    "bytes_sent",
    "messages_dropped",
}


def without_wall(record):
    return {k: v for k, v in record.items() if k not in ("wall_s", "loop_wall_s")}


@pytest.mark.parametrize("method", ["belief-sharing", "measurement-aggregation"])
def test_same_seed_same_record_and_one_allocation_for_the_team(wind_cache_dir, builtin_winds, method):
    config = MissionConfig(map="warehouse", seed=3, method=method, max_time_s=240.0)
    a, mission = run_mission(config, cache_dir=wind_cache_dir)
    b, _ = run_mission(config, cache_dir=wind_cache_dir)
    assert set(a) >= RECORD_KEYS
    assert without_wall(a) == without_wall(b)
    assert a["iterations"] >= 1 and a["team_path_m"] > 0
    # every robot fused the same belief and computed the same allocation at every iteration
    histories = [r.history for r in mission.robots]
    assert len({len(h) for h in histories}) == 1
    for records in zip(*histories):
        assert len({rec.iteration for rec in records}) == 1
        for rec in records[1:]:
            assert np.array_equal(rec.fused_log_belief, records[0].fused_log_belief)
            if rec.allocation is not None:
                assert np.array_equal(rec.allocation.labels, records[0].allocation.labels)


def test_four_configurations_of_a_trial_share_source_and_starts(wind_cache_dir, builtin_winds):
    records = []
    for method in ("belief-sharing", "measurement-aggregation"):
        for sensors in ("uncalibrated", "calibrated"):
            rec, mission = run_mission(
                MissionConfig(map="office", seed=5, method=method, sensors=sensors, max_time_s=30.0),
                cache_dir=wind_cache_dir,
            )
            records.append((rec["true_source_xy_m"], [t[0].tolist() for t in mission.trajectories]))
    assert all(r == records[0] for r in records)


def test_lossy_links_drop_messages_reproducibly(wind_cache_dir, builtin_winds):
    config = MissionConfig(map="warehouse", seed=2, link_loss=0.5, max_time_s=120.0)
    a, _ = run_mission(config, cache_dir=wind_cache_dir)
    b, _ = run_mission(config, cache_dir=wind_cache_dir)
    assert a["messages_dropped"] > 0
    assert without_wall(a) == without_wall(b)


def test_link_model_rates():
    link = LinkModel(3, 0.3, seed=0)
    delivered = np.mean([link.delivers(0, 1) for _ in range(20000)])
    assert delivered == pytest.approx(0.7, abs=0.02)
    assert all(LinkModel(2, 0.0, seed=0).delivers(0, 1) for _ in range(100))


def test_bad_mission_config_names_the_key():
    with pytest.raises(ConfigError, match="sensors"):
        MissionConfig(sensors="half")
    with pytest.raises(ConfigError, match="link_loss"):
        MissionConfig(link_loss=2.0)


def test_gsl_run_prints_the_record_alone_and_writes_a_figure(tmp_path, wind_cache_dir, builtin_winds, capsys):
    """With --json, stdout is one JSON document; the figure's line goes to stderr."""
    fig = tmp_path / "mission.png"
    rc = gsl_run(
        [
            "--map",
            "warehouse",
            "--seed",
            "1",
            "--max-time-s",
            "120",
            "--json",
            "--figure",
            str(fig),
            "--cache-dir",
            str(wind_cache_dir),
        ]
    )
    assert rc == 0
    printed = capsys.readouterr()
    record = json.loads(printed.out)
    assert set(record) >= RECORD_KEYS and record["map"] == "warehouse"
    assert str(fig) in printed.err
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_gsl_run_bad_map_exits_2(capsys):
    assert gsl_run(["--map", "nowhere"]) == 2
    assert "no built-in map 'nowhere'" in capsys.readouterr().err


@pytest.mark.parametrize("name, seed", [("wind_tunnel", 0), ("office", 0), ("warehouse", 1)])
def test_belief_sharing_with_uncalibrated_sensors_localizes(wind_cache_dir, builtin_winds, name, seed):
    """Fixed seeds, one per map (the success rate over many seeds is in docs/robot-core.md)."""
    record, _ = run_mission(MissionConfig(map=name, seed=seed), cache_dir=wind_cache_dir)
    assert record["declared"] and record["error_m"] <= 0.5, record


# ---------------------------------------------------------------- recovery (docs/protocol.md §5.1)
def _with_recovery(config: MissionConfig, on: bool) -> MissionConfig:
    return replace(config, robot=replace(config.robot, recovery=on))


NO_RECOVERY = {"requests": 0, "replies": 0, "bytes": 0}


def test_without_loss_recovery_asks_nothing_and_changes_no_decision(wind_cache_dir, builtin_winds):
    """Nothing is lost, so a robot waiting for a peer still on its way asks it nothing (the peer's
    state says it has not shared yet): the mission is the one of the paper's protocol, decision
    for decision, and its record shows no recovery at all, which a user would read as loss."""
    config = MissionConfig(map="office", seed=2, max_time_s=240.0)
    on, _ = run_mission(_with_recovery(config, True), cache_dir=wind_cache_dir)
    off, _ = run_mission(_with_recovery(config, False), cache_dir=wind_cache_dir)
    assert on["recovery"] == NO_RECOVERY and off["recovery"] == NO_RECOVERY
    ignore = ("wall_s", "loop_wall_s", "recovery", "config")
    assert {k: v for k, v in on.items() if k not in ignore} == {k: v for k, v in off.items() if k not in ignore}


def test_a_loss_free_team_of_32_asks_nothing_again(wind_cache_dir, builtin_winds):
    """32 robots wait longest for the slowest of their peers (the safety net's poll fired about
    500 times in these 40 s before issue 29, every request unanswered): still nothing is asked."""
    config = MissionConfig(map="wind_tunnel", robots=32, seed=100, max_time_s=40.0)
    record, _ = run_mission(config, cache_dir=wind_cache_dir)
    assert record["iterations"] >= 1 and record["messages_dropped"] == 0
    assert record["recovery"] == NO_RECOVERY


def test_recovery_turns_a_lost_belief_into_seconds_not_the_share_timeout(wind_cache_dir, builtin_winds):
    config = MissionConfig(map="office", seed=0, link_loss=0.3, max_time_s=600.0)
    on, _ = run_mission(_with_recovery(config, True), cache_dir=wind_cache_dir)
    off, _ = run_mission(_with_recovery(config, False), cache_dir=wind_cache_dir)
    assert on["messages_dropped"] > 0 and off["messages_dropped"] > 0
    assert off["share_timeouts"] > 0  # the paper's protocol waits 90 s for every lost belief
    assert on["share_timeouts"] == 0 and on["recovery"]["replies"] > 0
    assert on["t_sim_s"] < 0.6 * off["t_sim_s"]
    again, _ = run_mission(_with_recovery(config, True), cache_dir=wind_cache_dir)
    assert without_wall(again) == without_wall(on)  # the recovery draws are seeded too


def test_a_robot_partitioned_for_60_s_rejoins_and_the_team_decides_as_if_it_had_been_there(
    wind_cache_dir, builtin_winds
):
    """Robot 1 is cut off during [30 s, 90 s): once the partition heals, it and its peers fetch the
    beliefs they missed; no iteration is decided without a member's belief."""
    config = MissionConfig(map="office", seed=1, link_partition="1@30-90", max_time_s=600.0)
    on, mission = run_mission(_with_recovery(config, True), cache_dir=wind_cache_dir)
    off, _ = run_mission(_with_recovery(config, False), cache_dir=wind_cache_dir)
    clean, _ = run_mission(MissionConfig(map="office", seed=1, max_time_s=600.0), cache_dir=wind_cache_dir)
    assert on["messages_dropped"] > 0 and on["recovery"]["replies"] > 0
    assert off["share_timeouts"] > 0 and on["share_timeouts"] == 0
    assert on["success"] == clean["success"] and on["declared"]
    # every iteration after the partition fused all three robots, each at the team's iteration
    for robot in mission.robots:
        assert all(rec.peers_used == (0, 1, 2) for rec in robot.history)
    assert len({len(r.history) for r in mission.robots}) == 1
