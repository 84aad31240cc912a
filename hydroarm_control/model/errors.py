"""Errors of the model layer. One root, so callers can catch everything hydroarm raises."""

from __future__ import annotations


class HydroarmError(Exception):
    """Root of every error hydroarm raises on purpose."""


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
