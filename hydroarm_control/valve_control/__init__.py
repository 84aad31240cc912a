"""ROS-free valve control: joint PID with velocity feed-forward and anti-windup (Table 3)."""

from hydroarm_control.valve_control.pid import PERCENT_PER_DEGREE, JointPid, PidParams, PidTerms
from hydroarm_control.valve_control.schedule import HoldMarginSchedule

__all__ = ["PERCENT_PER_DEGREE", "JointPid", "PidParams", "PidTerms", "HoldMarginSchedule"]
