"""The root of every error hydroarm raises on purpose (each layer derives its own from it).

It lives at the bottom so that the topic contract, the simulator and the controller raise
errors a caller can catch with one `except HydroarmError`, without importing each other.
"""

from __future__ import annotations


class HydroarmError(Exception):
    """Root of every error hydroarm raises on purpose."""
