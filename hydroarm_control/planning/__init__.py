"""Target and endpoint-velocity generation: the circle of eq 36 and the potential field of
eq 37."""

from hydroarm_control.planning.planner import CircleTarget, PotentialFieldPlanner

__all__ = ["CircleTarget", "PotentialFieldPlanner"]
