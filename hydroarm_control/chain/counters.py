"""Event counters of a node: `Counters` lives in `hydroarm_base.counters` (the simulator's
lock-step core counts with it too) and is re-exported here for the chain cores."""

from hydroarm_base.counters import Counters

__all__ = ["Counters"]
