"""The root of every error hydroarm raises on purpose (each layer derives its own from it).

It lives at the bottom so that the topic contract, the simulator and the controller raise
errors a caller can catch with one `except HydroarmError`, without importing each other.
"""

from __future__ import annotations


class HydroarmError(Exception):
    """Root of every error hydroarm raises on purpose."""


class InputRejected(HydroarmError, ValueError):
    """An input refused with a countable `reason` (`rejected/<topic>/<reason>` on /diagnostics)
    and a `detail` for the log. Each layer has its own: a message that breaks the topic
    contract (hydroarm_msgs_py.convert.ConversionError), a stamp outside its window
    (hydroarm_control.chain.errors.StampError), a value outside the safety envelope
    (hydroarm_control.safety.EnvelopeViolation). A receiver catches this one class."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}")


class InvalidArgument(HydroarmError, ValueError):
    """A value a constructor or function cannot work with (a setting, a size, a period), found
    where it is given; the message names it and what was expected. Each package derives its
    own (hydroarm_control.chain.errors.SettingsError, ...); still a ValueError for callers that
    catch that."""
