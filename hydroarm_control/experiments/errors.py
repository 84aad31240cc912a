"""Errors of the experiments (hydroarm_control.experiments), under the root HydroarmError.

`RunFailed` (launch.py) and `InProcessError` (inprocess.py) are experiment errors too.
"""

from __future__ import annotations

from hydroarm_base.errors import HydroarmError, InvalidArgument


class ExperimentError(HydroarmError):
    """Root of the experiments' own errors."""


class ExperimentArgumentError(ExperimentError, InvalidArgument):
    """An experiment part was given unusable input (duplicate run keys)."""
