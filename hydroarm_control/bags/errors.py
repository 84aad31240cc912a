"""Errors of the bag tools. One root (`BagError`), so the CLI prints every one as one line."""

from __future__ import annotations

from hydroarm_base.errors import HydroarmError, InvalidArgument


class BagError(HydroarmError):
    """A bag cannot be read, written or analysed; the message says which bag and why."""


class BagNotFoundError(BagError):
    """No bag at the given path (neither a rosbag2 directory nor an .mcap file)."""


class TruncatedBagError(BagError):
    """The MCAP file ends without its summary and footer (the recorder was killed).

    `hydroarm-bag recover BAG` rebuilds the summary and metadata.yaml from the complete chunks.
    """


class MissingTopicError(BagError):
    """The bag has no messages on a topic that an operation needs."""

    def __init__(self, bag: str, topic: str, available: list[str]) -> None:
        self.bag = bag
        self.topic = topic
        self.available = available
        listed = ", ".join(available) if available else "none"
        super().__init__(f"{bag}: no topic {topic!r} in the bag (topics: {listed})")


class BagWriteError(BagError):
    """Writing a bag failed (unwritable path, disk full, bag already exists, ...)."""


class MetricInputError(BagError, InvalidArgument):
    """A metric was given unusable input (a reference path that does not move, ...)."""


class MetricDefinitionError(BagError, InvalidArgument):
    """A metric of the registry is defined wrongly (key, digits, a key registered twice)."""
