"""target_generator against discovery still running (docs/lockstep.md, "The target stream").

Seen in CI and here on a busy machine: the plant stepped for 3 s before the generator's /clock
subscription was matched, so the first target step (t = 0.30 s) had no point and the plant
nulled it; the same run twice then differed from t = 0.31 s. Two rules close that race:

- the latched target_schedule goes out with the first /clock tick the generator hears, so a
  planner that waits for the schedule also waits for the generator to hear the plant;
- a target_point subscription matched after the current step's point went out gets that
  point once more (the point is volatile);
- with `wait_for_subscribers` N the schedule also waits for N target_point subscriptions
  (the experiments: the planner and the recorder), so neither misses a point.

Each test fails with its rule switched off (ablation, tried once: the schedule published at
start-up, and the match check removed).
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rosgraph_msgs.msg import Clock

from hydroarm_control.nodes.target_generator import TargetGeneratorNode
from hydroarm_msgs_py import topics
from hydroarm_msgs_py.convert import TargetSchedule
from test.nodes.harness import Probe, RosSession, ros_session

pytestmark = [pytest.mark.ros]

START_NS = 300_000_000  # start_time_s 0.3
CENTRE = (0.0, 1.4, 1.4)
RADIUS = 0.4


def _generator(ros: RosSession, subscribers: int = 0) -> TargetGeneratorNode:
    node = TargetGeneratorNode(**ros.kwargs(
        use_sim_time=True, start_time_s=START_NS * 1e-9, duration_s=1.0,
        center_m=list(CENTRE), radius_m=RADIUS, wait_for_subscribers=subscribers))
    ros.add(node)
    return node


def _tick(probe: Probe, stamp_ns: int) -> None:
    name = topics.CLOCK.resolve()
    pub = probe.publisher(topics.CLOCK, Clock)
    probe.wait_for_subscribers(name, 1, 20.0)
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = divmod(stamp_ns, 1_000_000_000)
    pub.publish(msg)


def test_the_schedule_goes_out_with_the_first_clock_tick_not_before() -> None:
    with ros_session() as ros:
        probe = ros.probe()
        schedule = probe.subscribe(topics.TARGET_SCHEDULE, DiagnosticArray)
        _generator(ros)
        probe.wait_for_publishers(schedule, 1, 20.0)
        time.sleep(1.0)  # latched: had it been published, it would be here by now
        assert probe.get(schedule) == []
        _tick(probe, 0)
        probe.wait_until(lambda: len(probe.get(schedule)) >= 1, 10.0, "the schedule")
        got = TargetSchedule.from_msg(probe.get(schedule)[0])
        assert (got.start_ns, got.end_ns) == (START_NS, START_NS + 1_000_000_000)


def test_a_subscription_matched_after_the_point_went_out_gets_the_point() -> None:
    with ros_session() as ros:
        probe = ros.probe()
        node = _generator(ros)
        _tick(probe, START_NS)  # the first target step, no target_point subscriber yet
        probe.wait_until(lambda: node.counters["published"] == 1, 10.0, "the point published")
        late = ros.probe("late_planner")
        points = late.subscribe(topics.TARGET_POINT, PointStamped)
        late.wait_until(lambda: len(late.get(points)) >= 1, 10.0, "the point, once more")
        msg = late.get(points)[0]
        assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == START_NS
        # eq 36 at t - t_start = 0: (x0, y0 + R, z0)
        p = msg.point
        np.testing.assert_allclose([p.x, p.y, p.z], [CENTRE[0], CENTRE[1] + RADIUS, CENTRE[2]],
                                   atol=1e-12)
        assert node.counters["resent_on_match"] == 1


def test_the_schedule_waits_for_its_target_point_subscribers() -> None:
    with ros_session() as ros:
        probe = ros.probe()
        schedule = probe.subscribe(topics.TARGET_SCHEDULE, DiagnosticArray)
        _generator(ros, subscribers=1)
        probe.wait_for_publishers(schedule, 1, 20.0)
        _tick(probe, 0)
        time.sleep(1.0)  # heard the tick, but nobody takes target_point yet
        assert probe.get(schedule) == []
        late = ros.probe("planner")
        late.subscribe(topics.TARGET_POINT, PointStamped)
        probe.wait_until(lambda: len(probe.get(schedule)) >= 1, 10.0, "the schedule")
