"""gsl-run: fly one mission in the batch runtime and print its result record."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from dataclasses import replace

from swarm.errors import ConfigError
from swarm.robot import METHODS
from tools.batch import SENSOR_SETTINGS, MissionConfig, run_mission
from world.ddpm import DDPMCheckpointError
from world.maps import MapError, builtin_map_names
from world.plume_models import PLUME_MODELS


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="gsl-run", description=__doc__)
    parser.add_argument("--map", default="wind_tunnel",
                        help=f"built-in map ({', '.join(builtin_map_names())}) or a .toml path")
    parser.add_argument("--robots", type=int, default=3)
    parser.add_argument("--method", choices=METHODS, default="belief-sharing")
    parser.add_argument("--sensors", choices=SENSOR_SETTINGS, default="uncalibrated")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--plume", default=MissionConfig.plume,
                        help=f"the estimator's plume model: {' or '.join(PLUME_MODELS)} (default {MissionConfig.plume})")
    parser.add_argument("--max-time-s", type=float, default=MissionConfig.max_time_s)
    parser.add_argument("--link-loss", type=float, default=0.0, help="loss probability on every directed link")
    parser.add_argument("--links", default="", help="per-link loss, e.g. '0->2=0.5,*->1=0.2'")
    parser.add_argument("--partition", default="", help="robots cut off for a while, e.g. '1@60-120' (simulated s)")
    parser.add_argument("--burst", default="", help="Gilbert–Elliott bursts: 'p_enter,p_leave[,loss_bad]'")
    parser.add_argument("--lag-aware", action="store_true",
                        help="pass the predictions through the sensor's first-order lag before ranking")
    parser.add_argument("--sensor-file", default=MissionConfig.sensor_file, help="sensor type (TOML, configs/sensors/)")
    parser.add_argument("--json", action="store_true", help="print the result record as one JSON object")
    parser.add_argument("--figure", default=None, help="write a mission figure (PNG) here")
    parser.add_argument("--cache-dir", default=None, help="wind/plume cache (default: $GSL_SWARM_CACHE or ~/.cache/gsl-swarm)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        config = MissionConfig(map=args.map, robots=args.robots, method=args.method, sensors=args.sensors,
                               seed=args.seed, plume=args.plume, max_time_s=args.max_time_s, link_loss=args.link_loss,
                               link_links=args.links, link_partition=args.partition, link_burst=args.burst,
                               sensor_file=args.sensor_file)
        if args.lag_aware:
            config = replace(config, robot=replace(config.robot, estimator=replace(
                config.robot.estimator, lag_aware=True)))
        record, mission = run_mission(config, cache_dir=args.cache_dir)
    except (MapError, ConfigError, DDPMCheckpointError) as exc:
        print(f"gsl-run: {exc}", file=sys.stderr)
        return 2
    if args.figure:
        from tools.figures import mission_figure

        mission_figure(mission, record, args.figure)
    if args.json:
        print(json.dumps(record))
    else:
        for key in ("map", "seed", "method", "sensors", "robots", "true_source_xy_m", "declared_xy_m", "error_m",
                    "success", "declared", "iterations", "team_path_m", "t_sim_s", "wall_s", "final_entropy",
                    "bytes_sent", "messages_dropped"):
            print(f"{key:18s} {record[key]}")
    if args.figure:
        print(f"figure             {args.figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
