"""The mission both runtimes fly: its config (``config``), how it is built from the seed
(``build``) and the result record (``record``)."""

from tools.mission.build import (
    PAPER_BASELINES_OHM,
    assumed_mixing,
    build_robot,
    build_world,
    mission_knowledge,
    mission_wire,
    model_description,
    trial_source,
    trial_streams,
)
from tools.mission.config import (
    FAULT_KINDS,
    PRESETS,
    SENSOR_SETTINGS,
    MissionConfig,
    add_mission_arguments,
    add_role_arguments,
    apply_overrides,
    mission_from_args,
    parse_set,
    parse_value,
    preset_overrides,
    read_mission,
    write_mission,
)
from tools.mission.record import SUMMARY_KEYS, compose_record, plain, summary_lines

__all__ = [
    "FAULT_KINDS",
    "PAPER_BASELINES_OHM",
    "PRESETS",
    "SENSOR_SETTINGS",
    "MissionConfig",
    "add_mission_arguments",
    "add_role_arguments",
    "apply_overrides",
    "assumed_mixing",
    "build_robot",
    "build_world",
    "compose_record",
    "mission_from_args",
    "mission_knowledge",
    "mission_wire",
    "model_description",
    "parse_set",
    "parse_value",
    "plain",
    "preset_overrides",
    "summary_lines",
    "SUMMARY_KEYS",
    "read_mission",
    "trial_source",
    "trial_streams",
    "write_mission",
]
