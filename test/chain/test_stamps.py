"""The stamp pairer both cores use (hydroarm_control.chain.stamps.StampPairer), against an
independent reference of the lock-step pairing rule (docs/lockstep.md) over random arrival
orders."""

from __future__ import annotations

import random

import pytest

from hydroarm_base.errors import HydroarmError, InputRejected
from hydroarm_control.chain.counters import Counters
from hydroarm_control.chain.errors import StampError
from hydroarm_control.chain.stamps import StampPairer, StampPolicy
from hydroarm_msgs_py.convert import ConversionError

MS = 1_000_000
POLICY = StampPolicy(500 * MS, 0)  # age check off: only the pairing rule is under test


def _pairer() -> tuple[StampPairer[str, str, str], Counters]:
    counters = Counters("unpaired")
    return StampPairer(POLICY, counters, "unpaired"), counters


def _drive(events: list[tuple[str, int]]) -> tuple[dict[int, str], int, int]:
    """Feed (kind, stamp) events; returns stamp -> paired state, unpaired count, pending."""
    pairer, counters = _pairer()
    paired: dict[int, str] = {}
    for kind, t in events:
        if kind == "state":
            assert pairer.state_seen(t, None) is False
            item = pairer.add_state(t, f"state{t}")
            if item is not None:
                assert item == f"input{t}"
                paired[t] = f"state{t}"
        else:
            assert pairer.input_seen(t, None) is False
            state = pairer.add_input(t, f"input{t}")
            if state is not None:
                paired[t] = state
    return paired, counters["unpaired"], len(pairer.pending)


def _reference(events: list[tuple[str, int]]) -> tuple[set[int], int]:
    """The rule written out: input t pairs iff state t arrives, and it arrives either before
    input t or while no newer state has arrived. An input is unpaired once a newer state has
    arrived without its own (states come in stamp order)."""
    pos = {(k, t): i for i, (k, t) in enumerate(events)}
    states = [t for k, t in events if k == "state"]
    paired, unpaired = set(), 0
    for kind, t in events:
        if kind != "input":
            continue
        i = pos[("input", t)]
        newer_before = any(s > t and pos[("state", s)] < i for s in states)
        if ("state", t) in pos and (pos[("state", t)] < i or not newer_before):
            paired.add(t)
        elif any(s > t for s in states):
            unpaired += 1
    return paired, unpaired


def _random_events(rng: random.Random, n: int) -> list[tuple[str, int]]:
    """States and inputs each in stamp order, some of each missing, interleaved at random."""
    state_stamps = [k * 10 * MS for k in range(1, n + 1) if rng.random() > 0.2]
    input_stamps = [k * 10 * MS for k in range(1, n + 1) if rng.random() > 0.2]
    a, b = list(state_stamps), list(input_stamps)
    events: list[tuple[str, int]] = []
    while a or b:
        if a and (not b or rng.random() < 0.5):
            events.append(("state", a.pop(0)))
        else:
            events.append(("input", b.pop(0)))
    return events


@pytest.mark.parametrize("seed", range(200))
def test_the_pairer_pairs_exactly_as_the_lockstep_rule_over_random_arrival_orders(seed) -> None:
    events = _random_events(random.Random(seed), 30)
    paired, unpaired, _ = _drive(events)
    want_paired, want_unpaired = _reference(events)
    assert set(paired) == want_paired
    assert all(paired[t] == f"state{t}" for t in paired)  # each with its own stamp's state
    assert unpaired == want_unpaired


def test_an_input_ahead_of_its_state_waits_and_pairs_when_the_state_comes() -> None:
    pairer, counters = _pairer()
    assert pairer.add_input(20 * MS, "input20") is None
    assert len(pairer.pending) == 1
    assert pairer.add_state(10 * MS, "state10") is None  # an older state: still waiting
    assert pairer.add_state(20 * MS, "state20") == "input20"
    assert len(pairer.pending) == 0 and counters["unpaired"] == 0


def test_a_newer_state_drops_the_inputs_whose_state_never_came_and_counts_them() -> None:
    pairer, counters = _pairer()
    for t in (10, 20, 30):
        pairer.add_input(t * MS, f"input{t}")
    assert pairer.add_state(30 * MS, "state30") == "input30"
    assert counters["unpaired"] == 2 and len(pairer.pending) == 0
    assert pairer.add_input(25 * MS, "input25") is None  # its state can no longer come
    assert counters["unpaired"] == 3 and len(pairer.pending) == 0


def test_a_repeated_input_gets_the_last_answer_only_when_that_was_for_its_stamp() -> None:
    pairer, _ = _pairer()
    pairer.add_state(10 * MS, "state10")
    assert pairer.input_seen(10 * MS, 10 * MS) is False
    assert pairer.add_input(10 * MS, "input10") == "state10"
    pairer.remember(10 * MS, "answer10")
    assert pairer.input_seen(10 * MS, 11 * MS) is True  # re-sent
    assert pairer.answer_for(10 * MS) == "answer10"
    pairer.remember(20 * MS, "answer20")
    assert pairer.answer_for(10 * MS) is None


def test_the_two_streams_have_their_own_guards() -> None:
    pairer, _ = _pairer()
    assert pairer.state_seen(20 * MS, 20 * MS) is False
    assert pairer.input_seen(10 * MS, 20 * MS) is False  # the input stream is its own
    with pytest.raises(StampError) as err:
        pairer.state_seen(10 * MS, 20 * MS)
    assert err.value.reason == "stamp_past"
    with pytest.raises(StampError) as err:
        pairer.input_seen(30 * MS + 600 * MS, 20 * MS)
    assert err.value.reason == "stamp_future"


def test_a_stamp_error_is_a_rejected_input_under_the_root_but_not_a_conversion_error() -> None:
    pairer, _ = _pairer()
    pairer.state_seen(20 * MS, 20 * MS)
    with pytest.raises(InputRejected) as err:  # what the cores and the receipt catch
        pairer.state_seen(10 * MS, 20 * MS)
    assert isinstance(err.value, StampError) and isinstance(err.value, HydroarmError)
    assert not isinstance(err.value, ConversionError)  # the message kept the contract
