"""Which robot class flies which method (tools.mission.build builds every robot through it)."""

from __future__ import annotations

from swarm.robot import INFOTAXIS, SURGE_CAST, Robot


def robot_class(method: str) -> type[Robot]:
    """The robot class that flies ``method``: a baseline's own, else swarm.robot.Robot."""
    if method == SURGE_CAST:
        from swarm.baselines.surgecast import SurgeCastRobot

        return SurgeCastRobot
    if method == INFOTAXIS:
        from swarm.baselines.infotaxis import InfotaxisRobot

        return InfotaxisRobot
    return Robot
