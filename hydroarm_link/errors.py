"""Errors of the UDP link (one root under HydroarmError)."""

from __future__ import annotations

from hydroarm_base.errors import HydroarmError, InvalidArgument


class LinkError(HydroarmError):
    """The link cannot be set up or used (bind failure, closed socket, ...)."""


class LinkArgumentError(LinkError, InvalidArgument):
    """A link part was built with an unusable setting (a window, no message types)."""
