"""Errors of the UDP link (one root under HydroarmError)."""

from __future__ import annotations

from hydroarm_base.errors import HydroarmError


class LinkError(HydroarmError):
    """The link cannot be set up or used (bind failure, closed socket, ...)."""
