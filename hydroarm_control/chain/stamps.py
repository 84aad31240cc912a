"""Stamp checks and stamp-keyed pairing shared by the chain cores.

Lock-step (docs/lockstep.md) pairs messages by their exact header stamp: the planner's command for
the joint state of stamp t is stamped t, and so on down the chain. Two small pieces do that:

- `StampGuard` judges one input stream's stamps against the receiver's clock: a stamp later than
  now + `max_future` is rejected as "stamp_future"; one older than the stream's ordering
  baseline, or than now - `max_age`, as "stamp_past". A repeat of the last accepted stamp is
  allowed (the plant re-sends a step it got no answer for; the cores answer repeats from their
  cache). When the receiver's clock runs backwards (the simulation restarted) the stream's
  memory is cleared.

  Recovery rule (docs/lockstep.md, "One early message cannot stall the loop"): the ordering
  baseline is the newest accepted stamp, but never later than the receiver's clock when it was
  accepted. So a single message stamped ahead of the clock (a copy of a joint state stamped
  +0.4 s, inside the 0.5 s future tolerance) cannot make the real stream look old: the next
  real message, stamped at the clock, is accepted (recovery in zero periods). With
  `reject_ahead` (sim time: the clock is the plant's step, so nothing real is further ahead than
  a period or two) a message more than `max_lead` ahead is itself rejected as "stamp_future".
- `StampBuffer` keeps the most recent items by stamp for exact pairing.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Generic, TypeVar

from hydroarm_msgs_py.convert import ConversionError, ns_to_seconds

T = TypeVar("T")

# A clock step backwards larger than this [ns] means the time source restarted.
CLOCK_REWIND_NS = 1_000_000


@dataclass(frozen=True)
class StampPolicy:
    """Limits of `StampGuard` [ns]; `max_age_ns` 0 disables the age check. With `reject_ahead`
    inputs more than `max_lead_ns` ahead of the clock are rejected (module docstring);
    `max_lead_ns` None keeps today's newest-wins baseline (the ablation of the recovery rule)."""

    max_future_ns: int
    max_age_ns: int
    max_lead_ns: int | None = 0
    reject_ahead: bool = False


class StampGuard:
    """Checks the stamps of one input stream (see the module docstring)."""

    def __init__(self, policy: StampPolicy) -> None:
        self.policy = policy
        self.last_ns: int | None = None  # the last accepted stamp (repeats are of this one)
        self.floor_ns: int | None = None  # the ordering baseline (module docstring)
        self._last_now: int | None = None

    def reset(self) -> None:
        self.last_ns = None
        self.floor_ns = None

    def check(self, stamp_ns: int, now_ns: int | None) -> bool:
        """Raise ConversionError("stamp_past"/"stamp_future") or return True for a repeat of
        the last accepted stamp and False for a new one (which becomes the last accepted).

        `now_ns` None means the receiver has no time yet (sim time before the first /clock):
        only the ordering check applies.
        """
        p = self.policy
        if now_ns is not None:
            if self._last_now is not None and now_ns < self._last_now - CLOCK_REWIND_NS:
                self.reset()  # the clock went back: a new run
            self._last_now = now_ns
            if stamp_ns > now_ns + p.max_future_ns:
                raise ConversionError(
                    "stamp_future", f"stamp {ns_to_seconds(stamp_ns):.6f} s is "
                    f"{ns_to_seconds(stamp_ns - now_ns):.3f} s ahead of the clock")
            if p.reject_ahead and p.max_lead_ns is not None and \
                    stamp_ns > now_ns + p.max_lead_ns:
                raise ConversionError(
                    "stamp_future", f"stamp {ns_to_seconds(stamp_ns):.6f} s is "
                    f"{ns_to_seconds(stamp_ns - now_ns):.3f} s ahead of the step clock (more "
                    f"than {ns_to_seconds(p.max_lead_ns):.3f} s: not a current message)")
            if p.max_age_ns and stamp_ns < now_ns - p.max_age_ns:
                raise ConversionError(
                    "stamp_past", f"stamp {ns_to_seconds(stamp_ns):.6f} s is "
                    f"{ns_to_seconds(now_ns - stamp_ns):.3f} s old")
        if self.last_ns is not None and stamp_ns == self.last_ns:
            return True
        if self.floor_ns is not None and stamp_ns < self.floor_ns:
            raise ConversionError(
                "stamp_past", f"stamp {ns_to_seconds(stamp_ns):.6f} s is older than the "
                f"stream's accepted {ns_to_seconds(self.floor_ns):.6f} s")
        self.last_ns = stamp_ns
        floor = stamp_ns
        if now_ns is not None and p.max_lead_ns is not None:
            floor = min(floor, now_ns)
        self.floor_ns = floor if self.floor_ns is None else max(self.floor_ns, floor)
        return False


class StampBuffer(Generic[T]):
    """The most recent `capacity` items keyed by stamp [ns], oldest dropped first."""

    def __init__(self, capacity: int = 64) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self._items: OrderedDict[int, T] = OrderedDict()

    def put(self, stamp_ns: int, item: T) -> None:
        self._items[stamp_ns] = item
        self._items.move_to_end(stamp_ns)
        while len(self._items) > self.capacity:
            self._items.popitem(last=False)

    def get(self, stamp_ns: int) -> T | None:
        return self._items.get(stamp_ns)

    def pop(self, stamp_ns: int) -> T | None:
        return self._items.pop(stamp_ns, None)

    def drop_older_than(self, stamp_ns: int) -> int:
        """Remove every item stamped before `stamp_ns`; returns how many."""
        old = [s for s in self._items if s < stamp_ns]
        for s in old:
            del self._items[s]
        return len(old)

    def latest(self) -> tuple[int, T] | None:
        if not self._items:
            return None
        stamp = next(reversed(self._items))
        return stamp, self._items[stamp]

    def latest_at_or_before(self, stamp_ns: int) -> tuple[int, T] | None:
        for stamp in reversed(self._items):
            if stamp <= stamp_ns:
                return stamp, self._items[stamp]
        return None

    def clear(self) -> None:
        self._items.clear()

    def __len__(self) -> int:
        return len(self._items)
