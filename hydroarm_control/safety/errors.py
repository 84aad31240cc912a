"""Errors of the safety envelope (hydroarm_control.safety), under the one root HydroarmError."""

from __future__ import annotations

from hydroarm_base.errors import HydroarmError, InputRejected, InvalidArgument


class SafetyError(HydroarmError):
    """Root of the safety envelope's errors."""


class EnvelopeViolation(SafetyError, InputRejected):
    """An input outside the safety envelope; `reason` is one of STATE_REASONS /
    SETPOINT_REASONS (counted by the receiver as rejected/<topic>/<reason>)."""


class EnvelopeSettingsError(SafetyError, InvalidArgument):
    """A limit the envelope cannot work with: `name` = `value`, expected `expected`."""

    def __init__(self, name: str, value: object, expected: str) -> None:
        self.name = name
        self.value = value
        self.expected = expected
        super().__init__(f"{name} = {value!r}: expected {expected}")
