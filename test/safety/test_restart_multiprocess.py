"""Ramped resume after a node restart, through the installed executables (issue 12 items 6, 8).

target_generator, planner, flow_optimizer, valve_controller and sim_plant run as processes in
lock-step at real time, the arm on the eq 36 circle. Then one node is stopped and started again:

- target_generator (stopped with SIGINT, as an operator restarts it): the planner loses the
  target stream inside its schedule, then gets it back with the target far along the circle
  (the issue: joint 2 at 60.5 deg/s, its limit, at once);
- planner (killed with SIGKILL, a crash): the valves go to null (the plant's step timeout rule,
  here 0.1 s wall per step so that sim time goes on), then a new planner starts into the running
  schedule (the issue: some joint at 77 deg/s);
- planner_fast (killed with SIGKILL and started again at once, the plant re-sending each step
  for 12 s): the new planner answers within a few lock-step steps, so the plant has not nulled
  the valves and the arm is still moving; the optimizer's gap rule (more than 4 missed steps)
  does not apply, and a new planner ramping from rest would stop the arm in one step.

Measured independently of the chain: joint velocities and accelerations are finite differences of
the plant's joint_states positions over their stamps. After the restart every joint stays within
its configured acceleration limit (arm.acceleration_limits_deg_s2) and velocity limit, while the
arm does move back to the circle; after the target_generator stop the arm comes to rest within
the acceleration limits too (a ramp, not a step). The slow planner crash itself is a null-valve
stop (the fail-safe action, not a ramp), so its window starts after the arm has settled; the fast
one's window spans the crash. Every step of a window must have been answered by the chain: a
step the plant nulled for lack of an answer mid-motion is itself a step in the acceleration.

These failed 2 of 4 runs (and 4 of 6 here) while the chain stalled for 0.4 s or more after a
restart: Fast DDS's reliable writers heartbeat every 3 s, and a restarted node's first samples,
dropped because its reader matched after the writer did, held every later sample back until
the next heartbeat (3.0-3.7 s measured: docs/lockstep.md, "When a node (re)starts"). The
shipped profile config/fastdds.xml (heartbeat 50 ms, set by run_node) is the fix; with an
empty profile instead (the ablation) the planner case failed 1 of 2 runs (3 steps re-sent to the
limit after the restart). The planner's ramp from the measured velocity is what the fast case
checks (ablation: 9.18x the acceleration limit).
"""

from __future__ import annotations

import math
import signal
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from hydroarm_control.model import ArmModel
from hydroarm_msgs_py import topics
from hydroarm_msgs_py.convert import JointSample, clock_from_msg
from test.nodes.harness import chain, ros_session

pytestmark = [pytest.mark.ros, pytest.mark.slow]

S = 1_000_000_000
MS = 1_000_000
T = 10 * MS
STOP = 3 * S  # sim time of the stop: the arm is on its way round the circle
DOWN = 3 * S // 10  # the node is restarted this long (sim time) after it was stopped
AFTER = 3 * S  # measured this long after the restarted node's first effect
END = 60 * S  # the plant runs until the test stops it


def _stamp(msg) -> int:
    return msg.header.stamp.sec * S + msg.header.stamp.nanosec


def finite_differences(states: dict[int, np.ndarray]) -> tuple[np.ndarray, ...]:
    """(stamps of v, v, stamps of a, a) from positions by stamp [ns, rad/s, rad/s^2]."""
    t = np.array(sorted(states))
    q = np.array([states[k] for k in t])
    dt = np.diff(t) * 1e-9
    v = np.diff(q, axis=0) / dt[:, None]
    tv = 0.5 * (t[1:] + t[:-1])
    a = np.diff(v, axis=0) / (np.diff(tv) * 1e-9)[:, None]
    return tv, v, 0.5 * (tv[1:] + tv[:-1]), a


def _ratios(states: dict[int, np.ndarray], arm: ArmModel, t0: int, t1: int
            ) -> tuple[float, float, np.ndarray]:
    """Largest |v| / limit and |a| / limit over [t0, t1), and |a| / limit per joint."""
    tv, v, ta, a = finite_differences(states)
    mv, ma = (tv >= t0) & (tv < t1), (ta >= t0) & (ta < t1)
    assert mv.sum() > 10 and ma.sum() > 10
    per_joint = np.max(np.abs(a[ma]), axis=0) / arm.acceleration_limits
    return (float(np.max(np.abs(v[mv]) / arm.velocity_limits)), float(np.max(per_joint)),
            per_joint)


@pytest.mark.parametrize("case", ["target_generator", "planner", "planner_fast"])
def test_after_a_restart_every_joint_ramps_within_its_acceleration_limit(
        arm: ArmModel, tmp_path: Path, case: str) -> None:
    node = "planner" if case.startswith("planner") else case
    fast = case == "planner_fast"
    sim = {"use_sim_time": True}
    target = {**sim, "start_time_s": 1.0}
    # a restarted planner in a lock-step run with a target generator expects its schedule
    # (docs/lockstep.md), so its first step is the target's whichever it discovers first
    again = target if node == "target_generator" else {**sim, "expect_targets": True}
    with chain(tmp_path) as procs, ros_session(procs.domain) as ros:
        probe = ros.probe()
        js = probe.subscribe(topics.JOINT_STATES, JointState)
        vc = probe.subscribe(topics.VALVE_COMMAND, JointState)
        ee = probe.subscribe(topics.EE_VELOCITY_CMD, TwistStamped)
        clock = probe.subscribe(topics.CLOCK, Clock)
        procs.start("target_generator", target)
        procs.start("planner", sim)
        procs.start("flow_optimizer", sim)
        procs.start("valve_controller", sim)
        # step_timeout 0.1 s, three re-sends: while a chain node is down the plant steps with
        # null valves every 0.4 s wall, so sim time goes on and the arm comes to rest. The
        # fast case: the plant re-sends a step for 12 s before it nulls it, longer than a
        # planner takes to start here (2-4 s quiet, 6 s seen at load 10), so the new one
        # answers the step the old one left (or one of the next few).
        budget = {"step_timeout_s": 1.0, "max_resends": 11} if fast else \
            {"step_timeout_s": 0.1, "max_resends": 3}
        procs.start("sim_plant", {**sim, "duration_s": END / S, "wait_for_subscribers": 4,
                                  "real_time_factor": 1.0, **budget})

        def sim_now() -> int:
            msgs = probe.get(clock)
            return clock_from_msg(msgs[-1]) if msgs else -1

        def wait_sim(t: int, what: str) -> None:
            probe.wait_until(lambda: sim_now() >= t, 120.0, f"sim time {t / S} s ({what})")

        try:
            wait_sim(STOP, "the stop")
            stopped = sim_now()
            if node == "planner":
                procs.procs[node].send_signal(signal.SIGKILL)
                procs.procs[node].wait(timeout=10.0)
            else:
                procs.stop(node)
            if not fast:
                wait_sim(stopped + DOWN, "the restart")
            restarted = sim_now()
            procs.start(node, again, name=f"{node}2")

            def moving_again() -> bool:  # the restarted node's first non-zero command
                return any(_stamp(m) > restarted and
                           math.hypot(m.twist.linear.x, m.twist.linear.y, m.twist.linear.z)
                           > 1e-3 for m in probe.get(ee))

            probe.wait_until(moving_again, 120.0, f"the restarted {node}'s commands")
            first = min(_stamp(m) for m in probe.get(ee) if _stamp(m) > restarted and
                        math.hypot(m.twist.linear.x, m.twist.linear.y, m.twist.linear.z) > 1e-3)
            wait_sim(first + AFTER, "the measurement")
            procs.stop("sim_plant")
            time.sleep(0.5)
        except AssertionError as err:
            raise AssertionError(f"{err}\n{procs.logs()}") from None
        states = {}
        for m in probe.get(js):
            s = JointSample.from_msg(m, arm.joint_names)
            states[s.stamp_ns] = np.array(s.position)
        answered = {_stamp(m) for m in probe.get(vc)}
        # the plant publishes a step once and re-sends it while no valve command comes: a step
        # sent 1 + max_resends times was nulled (or answered in its last re-send period)
        copies = Counter(_stamp(m) for m in probe.get(js))
        at_limit = sorted(k for k, n in copies.items() if n >= 1 + budget["max_resends"])
        driven = [_stamp(m) for m in probe.get(vc)
                  if _stamp(m) > restarted and any(abs(u) > 1e-3 for u in m.effort)]
        planner_log = procs.log("planner2" if node == "planner" else "planner")
        logs = procs.logs()

    if fast:
        # from before the crash (the arm on the circle) through the new planner's first steps;
        # the restart was fast: at most 4 steps nulled (else the optimizer's gap rule, which
        # the planner case checks, restarts the command stream from the measurement)
        window = (stopped - 2 * T, first + AFTER)
        nulled = [k for k in at_limit if stopped <= k <= first]
        assert len(nulled) <= 4, f"{len(nulled)} steps nulled: not a fast restart\n{logs}"
        at_limit = [k for k in at_limit if k > first]
    else:
        # from the first valve opening after the restart (the arm at rest after the stop) to
        # AFTER past the first command the probe saw from the restarted stream (the probe may
        # discover the new publisher late)
        window = (min(driven), first + AFTER)
    # every step of the window was answered by the chain in time (a step the plant nulled for
    # lack of an answer would be a null-valve stop in the middle of the motion; a chain stall
    # of 0.3 s or more sends a step to the re-send limit)
    missing = [k for k in states if window[0] <= k <= window[1] and k not in answered]
    assert not missing, (f"{len(missing)} steps not answered, first at {missing[0] / S} s\n"
                         f"{logs}")
    stalled = [k for k in at_limit if window[0] <= k <= window[1]]
    assert not stalled, (f"{len(stalled)} steps re-sent {budget['max_resends']} times, first "
                         f"at {stalled[0] / S} s\n{logs}")
    v_ratio, a_ratio, per_joint = _ratios(states, arm, *window)
    print(f"\n{case} restart: peak joint speed {v_ratio:.2f} x its limit, peak joint "
          f"acceleration {a_ratio:.2f} x its limit (per joint {np.round(per_joint, 2)})")
    assert a_ratio <= 1.0, (a_ratio, per_joint, logs)
    assert v_ratio <= 1.0, v_ratio
    # the arm did move back towards the circle (not a trivially still window)
    tv, v, _, _ = finite_differences(states)
    inside = (tv >= window[0]) & (tv < window[1])
    assert float(np.max(np.abs(v[inside]))) > math.radians(10.0)
    if node == "target_generator":
        # the stop (target stream lost inside its schedule) is a ramp within the limits too
        _, stop_ratio, stop_joints = _ratios(states, arm, stopped - 2 * T, restarted)
        print(f"target_generator stop: peak joint acceleration {stop_ratio:.2f} x its limit")
        assert stop_ratio <= 1.0, (stop_ratio, stop_joints)
        assert "target stream lost" in planner_log and "target stream resumed" in planner_log
    elif not fast:  # (fast: the first step's ramp may be too small to be said)
        assert "planner started into a running target schedule" in planner_log, planner_log
