"""Errors of the chain cores (hydroarm_control.chain), under the one root HydroarmError.

- `StampError`: an input whose stamp is outside its window (`StampGuard`): an `InputRejected`
  with reason "stamp_past" or "stamp_future", counted and logged like any rejected input, but
  not a `ConversionError`: the message itself kept the contract, its time did not fit.
- `SettingsError`: a core built with settings it cannot run with (names the setting, the value
  and what was expected).
"""

from __future__ import annotations

from hydroarm_base.errors import HydroarmError, InputRejected, InvalidArgument


class ChainError(HydroarmError):
    """Root of the chain cores' errors."""


class StampError(ChainError, InputRejected):
    """A stamp outside its stream's window; `reason` is "stamp_past" or "stamp_future"."""


class SettingsError(ChainError, InvalidArgument):
    """A chain core's setting is unusable: `name` = `value`, expected `expected`."""

    def __init__(self, name: str, value: object, expected: str) -> None:
        self.name = name
        self.value = value
        self.expected = expected
        super().__init__(f"{name} = {value!r}: expected {expected}")
