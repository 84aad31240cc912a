"""`hydroarm-launch`: the ROS 2 XML launch files of share/hydroarm/launch without a ROS install."""

from hydroarm_control.launcher.description import (
    LaunchError,
    LaunchPlan,
    NodeProcess,
    load_plan,
    parse_arguments,
)

__all__ = ["LaunchError", "LaunchPlan", "NodeProcess", "load_plan", "parse_arguments"]
