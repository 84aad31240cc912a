"""Redundancy resolution (eqs 14-34) behind one name-keyed registry.

    from hydroarm_control.resolution import resolve
    result = resolve(model, q, xdot, "flow_optimization")
"""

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

# Method modules register themselves on import; keep this list in sync with the method files.
import hydroarm_control.resolution.paper  # noqa: E402,F401  (the paper's four methods)
import hydroarm_control.resolution.optimal  # noqa: E402,F401  (issue 7: the optimal method)

__all__ = [
    "Method", "Resolution", "ResolutionParams", "Resolver", "UnknownMethodError", "get_method",
    "methods", "register", "resolve",
]
