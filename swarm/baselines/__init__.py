"""The field's baselines beside the paper's two methods (docs/baselines.md): surge-cast plume
tracking and infotaxis, flown by the same robots over the same wire. ``registry.robot_class``
gives the robot class of a method."""
