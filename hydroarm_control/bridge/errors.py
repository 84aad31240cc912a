"""Errors of the bridge layer (one root under HydroarmError)."""

from __future__ import annotations

from hydroarm_link.errors import LinkArgumentError, LinkError

COMMAND_REJECT_REASONS: tuple[str, ...] = ("non_finite", "out_of_range", "length", "names",
                                           "stamp", "mode", "malformed")


# The link cannot be set up or used (bind failure, closed socket, ...): the link's own error,
# raised by hydroarm_link.transport, under this name for the bridge's callers.
BridgeError = LinkError
BridgeArgumentError = LinkArgumentError  # an unusable setting or argument, likewise


class CommandRejected(BridgeError, ValueError):
    """A command from ROS that must not reach the target; `reason` in COMMAND_REJECT_REASONS."""

    def __init__(self, reason: str, detail: str) -> None:
        if reason not in COMMAND_REJECT_REASONS:
            raise BridgeArgumentError(f"unknown reject reason {reason!r}")
        self.reason = reason
        self.detail = detail
        super().__init__(f"command rejected ({reason}): {detail}")
