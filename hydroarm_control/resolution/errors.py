"""Errors of the resolution methods (hydroarm_control.resolution), under the root HydroarmError.

The registry's `UnknownMethodError` and the optimal method's `SolverError` are resolution errors
too (they live with their modules and derive from HydroarmError directly).
"""

from __future__ import annotations

from hydroarm_base.errors import HydroarmError, InvalidArgument


class ResolutionError(HydroarmError):
    """Root of the resolution pieces' errors."""


class ResolutionArgumentError(ResolutionError, InvalidArgument):
    """A resolution piece was given an unusable argument (dt, margin, deceleration, ...)."""
