"""The result record of a mission (docs/architecture.md, the result record): one JSON object
composed the same way by both runtimes from the robots' reports and the world's account. Field
names are a contract: add fields, never rename."""

from __future__ import annotations

import json
from dataclasses import asdict, replace

import numpy as np

from knowledge.build import belief_grid
from swarm.grids import BeliefGrid
from swarm.wire import ReportMessage
from tools.mission.config import MissionConfig
from world.cache import json_default
from world.maps import resolve_map

SUCCESS_RADIUS_M = 0.5
# what the tools print of a record, in this order (gsl-run; swarm-up adds its own)
SUMMARY_KEYS = (
    "map",
    "seed",
    "method",
    "sensors",
    "robots",
    "true_source_xy_m",
    "declared_xy_m",
    "error_m",
    "success",
    "declared",
    "iterations",
    "team_path_m",
    "t_sim_s",
    "wall_s",
    "final_entropy",
    "credible_area_m2",
    "credible_contains_source",
    "bytes_sent",
    "messages_dropped",
)


def summary_lines(record: dict, keys: tuple[str, ...] = SUMMARY_KEYS) -> list[str]:
    """One aligned ``key value`` line per key of the record (a missing key prints None)."""
    return [f"{key:18s} {record.get(key)}" for key in keys]


def compose_record(
    cfg: MissionConfig,
    source_xy,
    reports: list[ReportMessage],
    path_m,
    t_sim_s: float,
    messages_dropped: int,
    wall_s: float,
    runtime: str,
) -> dict:
    """The result record from the robots' reports and the world's account; shared by the batch
    and the swarm runtime, so with the same inputs the two records are the same."""
    reports = sorted(reports, key=lambda r: r.sender)
    lead = next((r for r in reports if r.declared), reports[0])
    declared = np.asarray(lead.estimate_xy, dtype=float)
    error = float(np.hypot(*(declared - np.asarray(source_xy, dtype=float))))
    per_robot = [int(r.bytes_sent) for r in reports]
    return {
        "map": cfg.map,
        "seed": cfg.seed,
        "method": cfg.method,
        "sensors": cfg.sensors,
        "robots": cfg.robots,
        "true_source_xy_m": [round(float(v), 4) for v in source_xy],
        "declared_xy_m": [round(float(v), 4) for v in declared],
        "error_m": round(error, 4),
        "success": bool(error <= SUCCESS_RADIUS_M),
        "declared": bool(lead.declared),
        "team_path_m": round(float(np.sum(path_m)), 3),
        "iterations": int(max(r.iteration for r in reports)),
        "t_sim_s": round(float(t_sim_s), 3),
        "wall_s": round(wall_s, 3),
        "final_entropy": round(float(lead.final_entropy), 4),
        **credible_fields(cfg, lead, source_xy),
        "bytes_sent": {
            "per_robot": per_robot,
            "total": int(sum(per_robot)),
            "belief": int(sum(r.belief_bytes for r in reports)),
        },
        "messages_dropped": int(messages_dropped),
        "messages_malformed": int(sum(r.messages_malformed for r in reports)),
        "measurements": [int(r.measurements) for r in reports],
        "link_loss": cfg.link_loss,
        "link_links": cfg.link_links,
        "link_partition": cfg.link_partition,
        "link_burst": cfg.link_burst,
        # specifications the link-loss tool sent during the mission, as each robot applied them
        "link_loss_tool": {
            str(r.sender): [[round(float(t), 3), plain(asdict(sp))] for t, sp in r.linkloss_applied]
            for r in reports
            if r.linkloss_applied
        },
        "share_timeouts": int(sum(r.share_timeouts for r in reports)),
        "recovery": {
            "requests": int(sum(r.recovery_requests for r in reports)),
            "replies": int(sum(r.recovery_replies for r in reports)),
            "bytes": int(sum(r.recovery_bytes for r in reports)),
        },
        "belief_codec": cfg.belief_codec,
        "plume": cfg.plume,
        "faults": cfg.faults,
        "runtime": runtime,
        "config": {
            "control_period_s": cfg.control_period_s,
            "max_time_s": cfg.max_time_s,
            "belief_cell_m": cfg.belief_cell_m,
            # the method the robots flew (cfg.robot's own field is the default's until build_robot sets it)
            "robot": plain(asdict(replace(cfg.robot, method=cfg.method))),
        },
    }


def credible_fields(cfg: MissionConfig, report: ReportMessage, source_xy) -> dict:
    """The 90 % credible region of the estimate's belief: its area and whether the source lies in
    one of its cells (a report with no region, or one naming cells the grid lacks, gives None)."""
    grid = belief_grid(resolve_map(cfg.map), cfg.belief_cell_m)
    cells = np.asarray(report.credible_cells, dtype=np.int64)
    if cells.size == 0 or cells.max() >= grid.n_candidates:
        return {"credible_area_m2": None, "credible_contains_source": None}
    return {
        "credible_area_m2": round(float(cells.size * grid.cell_size_m**2), 4),
        "credible_contains_source": bool(source_cell(grid, source_xy) in set(cells.tolist())),
    }


def source_cell(grid: BeliefGrid, source_xy) -> int:
    """The candidate whose cell holds the point ``source_xy`` (the nearest candidate centre when
    that cell is not a candidate)."""
    x, y = (float(v) for v in source_xy)
    h = grid.cell_size_m
    j = min(max(int(y // h), 0), grid.shape[0] - 1)
    i = min(max(int(x // h), 0), grid.shape[1] - 1)
    index = int(grid.index_grid()[j, i])
    if index >= 0:
        return index
    return int(np.argmin(np.hypot(*(grid.centers_m() - np.array([x, y])).T)))


def plain(value: object) -> object:
    """``value`` as plain JSON values (numpy scalars and arrays as Python numbers and lists,
    tuples as lists), the way the record is written."""
    return json.loads(json.dumps(value, default=json_default))
