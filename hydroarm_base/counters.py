"""Event counters of a node (rejected inputs by topic and reason, timeouts, stale events).

One `Counters` per core (no global state); nodes publish `snapshot()` on /diagnostics.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping


class Counters:
    """Named non-negative event counts; keys like "rejected/joint_states/non_finite"."""

    def __init__(self, *always: str) -> None:
        self._counts: Counter[str] = Counter({k: 0 for k in always})

    def inc(self, key: str, by: int = 1) -> int:
        self._counts[key] += by
        return self._counts[key]

    def reject(self, topic: str, reason: str) -> int:
        """Count one rejected input on `topic` for `reason`; also the total "rejected"."""
        self._counts["rejected"] += 1
        return self.inc(f"rejected/{topic}/{reason}")

    def __getitem__(self, key: str) -> int:
        return self._counts.get(key, 0)

    def snapshot(self) -> Mapping[str, int]:
        return dict(sorted(self._counts.items()))
