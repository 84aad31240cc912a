"""Redundancy resolution (eqs 14-34) behind one name-keyed registry.

    from hydroarm_control.resolution import resolve
    result = resolve(model, q, xdot, "flow_optimization")
"""

# Method modules register themselves on import; keep this list in sync with the method files.
import hydroarm_control.resolution.optimal  # noqa: F401  (issue 7: the optimal method)
import hydroarm_control.resolution.paper  # noqa: F401  (the paper's four methods)
import hydroarm_control.resolution.preview  # noqa: F401  (issue 17: receding horizon)
from hydroarm_control.resolution.base import Resolution, ResolutionParams
from hydroarm_control.resolution.registry import (
    Method,
    Resolver,
    UnknownMethodError,
    get_method,
    methods,
    register,
    resolve,
)

__all__ = [
    "Method", "Resolution", "ResolutionParams", "Resolver", "UnknownMethodError", "get_method",
    "methods", "register", "resolve",
]
