"""Bad input on every subscribed topic while the lock-step loop runs (in-process, sim time):
rejected and counted on /diagnostics, nothing non-finite reaches a valve, no node dies."""

from __future__ import annotations

import array
import math
import time
from collections.abc import Callable

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, Twist, TwistStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from hydroarm_control.model import ArmModel
from hydroarm_control.nodes.flow_optimizer import FlowOptimizerNode
from hydroarm_control.nodes.planner import PlannerNode
from hydroarm_control.nodes.sim_plant import SimPlantNode
from hydroarm_control.nodes.target_generator import TargetGeneratorNode
from hydroarm_control.nodes.valve_controller import ValveControllerNode
from hydroarm_msgs_py import topics
from hydroarm_msgs_py.convert import clock_from_msg, health_values, ns_to_stamp
from test.nodes.harness import ros_session

pytestmark = pytest.mark.ros

NAMES = [f"joint{i}" for i in range(1, 8)]
S = 1_000_000_000


def _js(stamp: int,
        names: list[str] | None = None,
        pos: list[float] | None = None,
        vel: list[float] | None = None,
        eff: list[float] | None = None) -> JointState:
    msg = JointState()
    msg.header.stamp = ns_to_stamp(stamp)
    msg.name = list(NAMES if names is None else names)
    msg.position = array.array("d", [0.0] * 7 if pos is None else pos)
    msg.velocity = array.array("d", [0.0] * 7 if vel is None else vel)
    msg.effort = array.array("d", [] if eff is None else eff)
    return msg


def _point(stamp: int, xyz: tuple[float, float, float], frame: str = "base_link") -> PointStamped:
    msg = PointStamped()
    msg.header.stamp = ns_to_stamp(stamp)
    msg.header.frame_id = frame
    msg.point.x, msg.point.y, msg.point.z = xyz
    return msg


def _twist_stamped(stamp: int, vx: float) -> TwistStamped:
    msg = TwistStamped()
    msg.header.stamp = ns_to_stamp(stamp)
    msg.header.frame_id = "base_link"
    msg.twist.linear.x = vx
    return msg


# (topic, message factory of the current sim time [ns], node, counter key)
Case = tuple[topics.Topic, type, Callable[[int], object], str, str]
NAN, INF = math.nan, math.inf
CASES: list[Case] = []
for node in ("planner", "flow_optimizer", "valve_controller"):
    CASES += [
        (topics.JOINT_STATES, JointState, lambda t: _js(t, pos=[NAN] + [0.0] * 6), node,
         "rejected/joint_states/non_finite"),
        (topics.JOINT_STATES, JointState, lambda t: _js(t, vel=[INF] + [0.0] * 6), node,
         "rejected/joint_states/non_finite"),
        (topics.JOINT_STATES, JointState, lambda t: _js(t, pos=[0.0] * 5), node,
         "rejected/joint_states/wrong_length"),
        (topics.JOINT_STATES, JointState, lambda t: _js(t, names=NAMES[:6] + ["gripper"]),
         node, "rejected/joint_states/unknown_joint"),
        (topics.JOINT_STATES, JointState, lambda t: _js(t, names=NAMES[:6],
                                                        pos=[0.0] * 6, vel=[0.0] * 6),
         node, "rejected/joint_states/missing_joint"),
        (topics.JOINT_STATES, JointState, lambda t: _js(0), node,
         "rejected/joint_states/stamp_past"),
        (topics.JOINT_STATES, JointState, lambda t: _js(t + 1000 * S), node,
         "rejected/joint_states/stamp_future"),
    ]
CASES += [
    (topics.TARGET_POINT, PointStamped, lambda t: _point(t, (NAN, 1.4, 1.4)), "planner",
     "rejected/target_point/non_finite"),
    (topics.TARGET_POINT, PointStamped, lambda t: _point(t, (0.0, 1.4, 1.4), "tool0"),
     "planner", "rejected/target_point/wrong_frame"),
    (topics.TARGET_POINT, PointStamped, lambda t: _point(t + 1000 * S, (0.0, 1.4, 1.4)),
     "planner", "rejected/target_point/stamp_future"),
    (topics.TARGET_POINT, PointStamped, lambda t: _point(0, (0.0, 1.4, 1.4)),
     "planner", "rejected/target_point/stamp_past"),
    (topics.TARGET_SCHEDULE, DiagnosticArray,
     lambda t: DiagnosticArray(status=[DiagnosticStatus(values=[KeyValue(key="x", value="1")])]),
     "planner", "rejected/target_schedule/missing_key"),
    (topics.CMD_TWIST, TwistStamped, lambda t: _twist_stamped(t, NAN), "planner",
     "rejected/cmd_twist/non_finite"),
    # (stamp 0 is "now" on teleop; 1 ns is a real stamp, far in the past)
    (topics.CMD_TWIST, TwistStamped, lambda t: _twist_stamped(1, 0.1), "planner",
     "rejected/cmd_twist/stamp_past"),
    (topics.CMD_TWIST, TwistStamped, lambda t: _twist_stamped(t + 1000 * S, 0.1), "planner",
     "rejected/cmd_twist/stamp_future"),
    (topics.CMD_VEL, Twist, lambda t: Twist(), "planner", ""),  # placeholder, replaced below
    (topics.EE_VELOCITY_CMD, TwistStamped, lambda t: _twist_stamped(t, INF), "flow_optimizer",
     "rejected/ee_velocity_cmd/non_finite"),
    (topics.EE_VELOCITY_CMD, TwistStamped, lambda t: _twist_stamped(t + 1000 * S, 0.1),
     "flow_optimizer", "rejected/ee_velocity_cmd/stamp_future"),
    (topics.JOINT_SETPOINT, JointState, lambda t: _js(t, pos=[0.0] * 3, vel=[0.0] * 7),
     "valve_controller", "rejected/joint_setpoint/wrong_length"),
    (topics.JOINT_SETPOINT, JointState, lambda t: _js(t, pos=[NAN] * 7), "valve_controller",
     "rejected/joint_setpoint/non_finite"),
    (topics.JOINT_SETPOINT, JointState, lambda t: _js(t, names=["j"] + NAMES[1:]),
     "valve_controller", "rejected/joint_setpoint/unknown_joint"),
    (topics.JOINT_SETPOINT, JointState, lambda t: _js(t + 1000 * S), "valve_controller",
     "rejected/joint_setpoint/stamp_future"),
    (topics.VALVE_COMMAND, JointState, lambda t: _js(t, pos=[], vel=[], eff=[NAN] * 7),
     "sim_plant", "rejected/valve_command/non_finite"),
    (topics.VALVE_COMMAND, JointState, lambda t: _js(t, pos=[], vel=[], eff=[2.0] * 7),
     "sim_plant", "rejected/valve_command/out_of_range"),
    (topics.VALVE_COMMAND, JointState, lambda t: _js(t, pos=[], vel=[], eff=[0.1] * 6),
     "sim_plant", "rejected/valve_command/wrong_length"),
    (topics.VALVE_COMMAND, JointState, lambda t: _js(t + 1000 * S, pos=[], vel=[],
                                                     eff=[0.1] * 7),
     "sim_plant", "rejected/valve_command/stamp_future"),
]


def _cmd_vel_inf(t: int) -> Twist:
    msg = Twist()
    msg.linear.y = INF
    return msg


CASES[CASES.index(next(c for c in CASES if c[0] is topics.CMD_VEL))] = (
    topics.CMD_VEL, Twist, _cmd_vel_inf, "planner", "rejected/cmd_vel/non_finite")


def test_bad_input_on_every_topic_is_rejected_counted_and_never_reaches_a_valve(
        arm: ArmModel) -> None:
    sim = {"use_sim_time": True}
    with ros_session() as ros:
        plant = ros.add(SimPlantNode(**ros.kwargs(**sim, wait_for_subscribers=3)))
        applied: list[np.ndarray] = []
        step = plant.plant.step

        def recording_step(u, dt):
            applied.append(np.array(u, dtype=float))
            return step(u, dt)

        plant.plant.step = recording_step
        ros.add(TargetGeneratorNode(**ros.kwargs(**sim, start_time_s=0.2)))
        ros.add(PlannerNode(**ros.kwargs(**sim)))
        ros.add(FlowOptimizerNode(**ros.kwargs(**sim)))
        ros.add(ValveControllerNode(**ros.kwargs(**sim)))
        probe = ros.probe()
        clock = probe.subscribe(topics.CLOCK, Clock)
        probe.subscribe(topics.DIAGNOSTICS, DiagnosticArray)

        def sim_now() -> int:
            msgs = probe.get(clock)
            return clock_from_msg(msgs[-1]) if msgs else 0

        # Past the stamp age limit (1 s), so stamp 0 is "from the past" for every stream.
        probe.wait_until(lambda: sim_now() > 2 * S, 60.0, "the loop to run 2 s of sim time")
        pubs = {t.name: probe.publisher(t, kind) for t, kind, *_ in CASES}
        for pub in pubs.values():
            probe.wait_until(lambda pub=pub: pub.get_subscription_count() >= 1, 10.0,
                             f"a subscriber on {pub.topic_name}")
        for topic, _, make, _, _ in CASES:
            pubs[topic.name].publish(make(sim_now()))
            time.sleep(0.005)
        t_after = sim_now()

        expected: dict[str, set[str]] = {}
        for _, _, _, node, key in CASES:
            expected.setdefault(node, set()).add(key)

        missing: list[str] = []

        def counted() -> bool:
            latest: dict[str, dict[str, str]] = {}
            for m in probe.get("/diagnostics"):
                for st in m.status:
                    # status name = full node name: hydroarm/<node>
                    latest[st.name.rsplit("/", 1)[-1]] = health_values(m, st.name) or {}
            missing[:] = [f"{node}: {k}" for node, keys in expected.items() for k in sorted(keys)
                          if int(latest.get(node, {}).get(k, "0")) < 1]
            return not missing

        try:
            probe.wait_until(counted, 10.0, "every rejection counted on /diagnostics")
        except AssertionError as err:
            raise AssertionError(f"{err}; not counted: {missing}") from None
        # No node died: the loop keeps stepping after the barrage.
        probe.wait_until(lambda: sim_now() > t_after + S // 2, 60.0,
                         "the loop to keep running after the bad input")
        applied_now = list(applied)
    assert applied_now, "the plant never stepped"
    u = np.array(applied_now)
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= 1.0)
    assert plant.plant.nonfinite_commands == 0 and plant.plant.rejected_commands == 0
