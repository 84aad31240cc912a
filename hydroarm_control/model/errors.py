"""Errors of the model layer, under the one root `HydroarmError` (`hydroarm_base.errors`,
re-exported here), so callers can catch everything hydroarm raises."""

from __future__ import annotations

from hydroarm_base.errors import HydroarmError

__all__ = ["ConfigError", "HydroarmError", "InputError"]


class ConfigError(HydroarmError):
    """A configuration file is missing, unreadable, or holds a bad value.

    The message names the key (dotted path), the value found and what was expected.
    """

    def __init__(self, key: str, value: object, expected: str, source: str = "") -> None:
        self.key = key
        self.value = value
        self.expected = expected
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{key} = {value!r}: expected {expected}")


class InputError(HydroarmError, ValueError):
    """A state or command given to a model or algorithm function is malformed (NaN, shape, ...)."""
