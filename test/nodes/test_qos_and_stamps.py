"""QoS classes of the contract and the stamp guard/buffer the chain cores pair messages with."""

from __future__ import annotations

import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

from hydroarm_control.chain.counters import Counters
from hydroarm_control.chain.errors import StampError
from hydroarm_control.chain.stamps import StampBuffer, StampGuard, StampPolicy
from hydroarm_msgs_py import qos, topics

MS = 1_000_000


def test_every_contract_topic_has_a_profile_and_commands_are_reliable_and_deep() -> None:
    for topic in topics.ALL_TOPICS:
        profile = qos.profile(topic)
        assert profile is qos.PROFILES[topic.qos]
    for topic in (topics.JOINT_STATES, topics.JOINT_SETPOINT, topics.VALVE_COMMAND,
                  topics.EE_VELOCITY_CMD, topics.FLOW_ESTIMATE, topics.HPS_STATE):
        p = qos.profile(topic)
        assert p.reliability == ReliabilityPolicy.RELIABLE
        assert p.history == HistoryPolicy.KEEP_LAST and p.depth >= 100
    latched = qos.profile(topics.TARGET_SCHEDULE)
    assert latched.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert qos.profile("sensor").reliability == ReliabilityPolicy.BEST_EFFORT
    with pytest.raises(ValueError, match="unknown QoS class"):
        qos.profile("fast")  # type: ignore[arg-type]


def test_topic_names_resolve_under_the_prefix_and_globals_stay_global() -> None:
    assert topics.JOINT_STATES.resolve("/hydroarm") == "/hydroarm/joint_states"
    assert topics.JOINT_STATES.resolve("/robot2/") == "/robot2/joint_states"
    assert topics.JOINT_STATES.resolve("/") == "/joint_states"
    assert topics.CLOCK.resolve("/robot2") == "/clock"
    assert topics.DIAGNOSTICS.resolve("/robot2") == "/diagnostics"


def _guard(future_ms: int = 500, age_ms: int = 1000) -> StampGuard:
    return StampGuard(StampPolicy(future_ms * MS, age_ms * MS))


def test_stamp_guard_accepts_new_and_repeated_stamps_and_rejects_older_ones() -> None:
    g = _guard()
    assert g.check(10 * MS, 10 * MS) is False
    assert g.check(10 * MS, 11 * MS) is True  # a re-sent step
    assert g.check(20 * MS, 20 * MS) is False
    with pytest.raises(StampError) as e:
        g.check(15 * MS, 21 * MS)
    assert e.value.reason == "stamp_past"
    assert g.last_ns == 20 * MS  # a rejected stamp changes nothing


def test_stamp_guard_rejects_stamps_too_far_in_the_future_or_too_old_by_the_clock() -> None:
    g = _guard(future_ms=500, age_ms=1000)
    with pytest.raises(StampError) as e:
        g.check(2000 * MS, 1000 * MS)
    assert e.value.reason == "stamp_future"
    assert g.check(1499 * MS, 1000 * MS) is False  # inside the tolerance
    g2 = _guard()
    with pytest.raises(StampError) as e:
        g2.check(100 * MS, 5000 * MS)
    assert e.value.reason == "stamp_past"
    off = StampGuard(StampPolicy(500 * MS, 0))  # age check off
    assert off.check(100 * MS, 5000 * MS) is False


def test_stamp_guard_without_a_clock_only_orders_and_forgets_after_a_clock_rewind() -> None:
    g = _guard()
    assert g.check(10**12, None) is False  # no time yet: no future/age judgement
    with pytest.raises(StampError):
        g.check(10**11, None)
    g2 = _guard()
    g2.check(30_000 * MS, 30_000 * MS)
    # The sim restarted: the clock goes back; the stream starts over.
    assert g2.check(10 * MS, 10 * MS) is False


def test_stamp_buffer_keeps_the_newest_items_and_finds_by_stamp() -> None:
    b: StampBuffer[str] = StampBuffer(3)
    for t in (1, 2, 3, 4):
        b.put(t, f"s{t}")
    assert len(b) == 3 and b.get(1) is None and b.get(4) == "s4"
    assert b.latest() == (4, "s4")
    assert b.latest_at_or_before(3) == (3, "s3")
    assert b.latest_at_or_before(1) is None
    b.clear()
    assert b.latest() is None
    with pytest.raises(ValueError):
        StampBuffer(0)


def test_counters_count_rejections_by_topic_and_reason() -> None:
    c = Counters("steps")
    assert c.snapshot() == {"steps": 0}
    c.reject("joint_states", "non_finite")
    c.reject("joint_states", "non_finite")
    c.reject("cmd_vel", "non_finite")
    assert c["rejected"] == 3 and c["rejected/joint_states/non_finite"] == 2
    assert c["never"] == 0


def test_stamp_buffer_pops_and_drops_older_items() -> None:
    b: StampBuffer[str] = StampBuffer(8)
    for t in (1, 2, 3, 5):
        b.put(t, f"s{t}")
    assert b.pop(2) == "s2" and b.pop(2) is None
    assert b.drop_older_than(4) == 2  # 1 and 3
    assert b.latest() == (5, "s5") and len(b) == 1
