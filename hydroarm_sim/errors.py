"""Errors of the simulator (hydroarm_sim), under the root HydroarmError."""

from __future__ import annotations

from hydroarm_base.errors import HydroarmError, InvalidArgument


class SimError(HydroarmError):
    """Root of the simulator's errors."""


class SimArgumentError(SimError, InvalidArgument):
    """A simulator part was built with an unusable setting (a period, a pacing factor)."""
