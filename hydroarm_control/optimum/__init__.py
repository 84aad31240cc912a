"""The whole-task optimum (issue 17): the least flow, or the least time, any method could reach
on an endpoint path, by trajectory optimisation over the whole path (IPOPT through CasADi).

`problem` holds the nonlinear programs, `symbolic` the arm as CasADi functions, `paths` the
circle lap and recorded paths, `cli` the `hydroarm-optimum` command. docs/optimum.md explains.
"""

from hydroarm_control.optimum.problem import (
    Optimum,
    OptimumError,
    OptimumSettings,
    TaskPath,
    fastest_under_cap,
    min_mean_flow,
    min_peak_flow,
)
from hydroarm_control.optimum.symbolic import FlowKinematics

__all__ = ["FlowKinematics", "Optimum", "OptimumError", "OptimumSettings", "TaskPath",
           "fastest_under_cap", "min_mean_flow", "min_peak_flow"]
