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
- `StampPairer` is the pairing state machine of the optimizer and controller cores: an input
  stamped t (a command, a setpoint) is answered with the joint state stamped t, whichever of the
  two arrives first. It holds a guard per stream, the joint states by stamp, the inputs still
  waiting for their joint state (dropped, counted as unpaired, once a newer joint state shows
  theirs will never come) and the last answer (a repeat of its stamp gets it again).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import TYPE_CHECKING, Generic, TypeVar

from hydroarm_control.chain.errors import SettingsError, StampError
from hydroarm_msgs_py.convert import ns_to_seconds

if TYPE_CHECKING:
    from hydroarm_control.chain.counters import Counters

T = TypeVar("T")
S = TypeVar("S")  # the joint state (the stream every input is paired with)
D = TypeVar("D")  # the input that drives a step (a command, a setpoint)
R = TypeVar("R")  # the step's answer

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
        """Raise StampError("stamp_past"/"stamp_future") or return True for a repeat of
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
                raise StampError(
                    "stamp_future", f"stamp {ns_to_seconds(stamp_ns):.6f} s is "
                    f"{ns_to_seconds(stamp_ns - now_ns):.3f} s ahead of the clock")
            if p.reject_ahead and p.max_lead_ns is not None and \
                    stamp_ns > now_ns + p.max_lead_ns:
                raise StampError(
                    "stamp_future", f"stamp {ns_to_seconds(stamp_ns):.6f} s is "
                    f"{ns_to_seconds(stamp_ns - now_ns):.3f} s ahead of the step clock (more "
                    f"than {ns_to_seconds(p.max_lead_ns):.3f} s: not a current message)")
            if p.max_age_ns and stamp_ns < now_ns - p.max_age_ns:
                raise StampError(
                    "stamp_past", f"stamp {ns_to_seconds(stamp_ns):.6f} s is "
                    f"{ns_to_seconds(now_ns - stamp_ns):.3f} s old")
        if self.last_ns is not None and stamp_ns == self.last_ns:
            return True
        if self.floor_ns is not None and stamp_ns < self.floor_ns:
            raise StampError(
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
            raise SettingsError("capacity", capacity, ">= 1")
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


class StampPairer(Generic[S, D, R]):
    """Pairs each input stamped t with the joint state stamped t (module docstring).

    A core calls, for a joint state, `state_seen` (raises StampError for a stamp its guard
    rejects; True for a repeat, which needs nothing) and then `add_state`, which returns the
    input waiting for that state, if any; for an input, `input_seen` and then, unless it is a
    repeat (answer it with `answer_for`), `add_input`, which returns its joint state if that is
    already here. Each step's answer goes to `remember`. Inputs that can no longer be paired are
    counted on `counters` as `unpaired`.
    """

    def __init__(self, policy: StampPolicy, counters: Counters, unpaired: str,
                 capacity: int = 256) -> None:
        self.counters = counters
        self.unpaired = unpaired
        self.states: StampBuffer[S] = StampBuffer(capacity)
        self.pending: StampBuffer[D] = StampBuffer(capacity)  # inputs waiting for their state
        self.state_guard = StampGuard(policy)
        self.input_guard = StampGuard(policy)
        self._answer: tuple[int, R] | None = None  # (stamp, answer) of the last step

    def state_seen(self, stamp_ns: int, now_ns: int | None) -> bool:
        """The joint-state stream's stamp check (`StampGuard.check`, StampError): True for a
        repeat."""
        return self.state_guard.check(stamp_ns, now_ns)

    def add_state(self, stamp_ns: int, state: S) -> D | None:
        """Keep an accepted joint state; the input of its stamp waiting for it, if any."""
        self.states.put(stamp_ns, state)
        if not len(self.pending):
            return None
        # Joint states arrive in stamp order: an input waiting for an older one never gets it.
        self.counters.inc(self.unpaired, self.pending.drop_older_than(stamp_ns))
        return self.pending.pop(stamp_ns)

    def input_seen(self, stamp_ns: int, now_ns: int | None) -> bool:
        """The input stream's stamp check (`StampGuard.check`): True for a repeat."""
        return self.input_guard.check(stamp_ns, now_ns)

    def add_input(self, stamp_ns: int, item: D) -> S | None:
        """The joint state of a new input's stamp if it is here; otherwise the input waits for
        it, or, when a newer joint state is already here (its own never comes), it is dropped
        and counted."""
        state = self.states.get(stamp_ns)
        if state is not None:
            return state
        latest = self.states.latest()
        if latest is not None and latest[0] > stamp_ns:
            self.counters.inc(self.unpaired)
            return None
        self.pending.put(stamp_ns, item)  # its joint state is still on the way
        return None

    def answer_for(self, stamp_ns: int) -> R | None:
        """The answer to a repeated input: the last step's, if it was for this stamp."""
        answer = self._answer
        return answer[1] if answer is not None and answer[0] == stamp_ns else None

    def remember(self, stamp_ns: int, answer: R) -> None:
        self._answer = (stamp_ns, answer)

    def latest_state_at_or_before(self, stamp_ns: int) -> tuple[int, S] | None:
        return self.states.latest_at_or_before(stamp_ns)
