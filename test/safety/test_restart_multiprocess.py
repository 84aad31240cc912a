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
  does not apply, and a new planner ramping from rest stopped the arm in one step (9.18x the
  acceleration limit).

In the first two the plant is frozen (SIGSTOP) from 0.6 s / 0.3 s of sim time after the stop
until the new node is up, so the outage is the same however long a start takes on a busy
machine.

Measured independently of the chain: joint velocities and accelerations are finite differences of
the plant's joint_states positions over their stamps. After the restart every joint stays within
its configured acceleration limit (arm.acceleration_limits_deg_s2) and velocity limit, while the
arm does move back to the circle; after the target_generator stop the arm comes to rest within
the acceleration limits too (a ramp, not a step). The slow planner crash itself is a null-valve
stop (the fail-safe action, not a ramp), so its window starts after the arm has settled; the fast
one's window spans the crash. No step of a window may have been nulled by the plant after the
restarted node's first answer: a null-valve stop mid-motion is itself a step in the acceleration.

These failed 2 of 4 runs (opt-in since 7fa9196) while the chain stalled for more than the 0.4 s
re-send budget after a restart: Fast DDS's reliable writers heartbeat every 3 s, and a restarted
node's first samples, dropped because its reader matched after the writer did, held every later
sample back until the next heartbeat (3.0-3.7 s measured: docs/lockstep.md, "When a node
(re)starts"). The shipped profile config/fastdds.xml (heartbeat 50 ms, set by run_node) is the
fix; with an empty profile instead (the ablation) this test failed 2 of 2 runs (2.05x and 1.08x
the acceleration limit after a restart).
"""

from __future__ import annotations

import math
import signal
import time
from collections import Counter
from dataclasses import dataclass, replace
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
STOP = 3 * S  # sim time of the first stop: the arm is on its way round the circle
# a stopped node is started again this long (sim time) after its stop: the arm has come to
# rest by then (the planner's ramp to rest after a lost stream takes 0.5 s from the circle's
# speed; the null-valve stop of a crash settles in 0.1 s)
DOWN = {"target_generator": 6 * S // 10, "planner": 3 * S // 10}
AFTER = 2 * S  # measured this long after the restarted node's first effect
END = 120 * S  # the plant runs until the test stops it
SHORT = {"step_timeout_s": 0.1, "max_resends": 3}  # null after 0.4 s wall: sim time goes on
LONG = {"step_timeout_s": 1.0, "max_resends": 11}  # null after 12 s: the plant waits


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


@dataclass(frozen=True)
class Phase:
    """One stop and restart: sim times [ns] of the stop, the restart and the restarted
    stream's first non-zero command the probe saw (it may discover the new publisher late)."""

    node: str
    fast: bool
    stopped: int
    restarted: int
    first: int
    log: str  # the planner's log after this phase (the restarted one's for a planner restart)


@dataclass(frozen=True)
class Run:
    states: dict[int, np.ndarray]  # joint positions by stamp
    answered: set[int]  # stamps of the valve commands (answered steps)
    nulled: list[int]  # steps the plant stepped with null valves (no command in time)
    driven: list[int]  # stamps of valve commands with a valve opened
    phases: list[Phase]
    logs: str


def _run(arm: ArmModel, log_dir: Path, budget: dict[str, float], restarts: list[tuple[str, bool]]
         ) -> Run:
    """The chain in lock-step at real time, the plant with `budget`; then each (node, fast) of
    `restarts` stopped and started again in turn, each after the previous one was measured."""
    sim = {"use_sim_time": True}
    target = {**sim, "start_time_s": 1.0}
    # a restarted planner in a lock-step run with a target generator expects its schedule
    # (docs/lockstep.md), so its first step is the target's whichever node it discovers first
    again = {"target_generator": target, "planner": {**sim, "expect_targets": True}}
    phases: list[Phase] = []
    with chain(log_dir) as procs, ros_session(procs.domain) as ros:
        probe = ros.probe()
        js = probe.subscribe(topics.JOINT_STATES, JointState)
        vc = probe.subscribe(topics.VALVE_COMMAND, JointState)
        ee = probe.subscribe(topics.EE_VELOCITY_CMD, TwistStamped)
        clock = probe.subscribe(topics.CLOCK, Clock)
        procs.start("target_generator", target)
        procs.start("planner", sim)
        procs.start("flow_optimizer", sim)
        procs.start("valve_controller", sim)
        procs.start("sim_plant", {**sim, "duration_s": END / S, "wait_for_subscribers": 4,
                                  "real_time_factor": 1.0, **budget})

        def sim_now() -> int:
            msgs = probe.get(clock)
            return clock_from_msg(msgs[-1]) if msgs else -1

        def wait_sim(t: int, what: str) -> None:
            probe.wait_until(lambda: sim_now() >= t, 120.0, f"sim time {t / S} s ({what})")

        def moving_after(t: int) -> list[int]:  # non-zero commands stamped after t
            return [_stamp(m) for m in probe.get(ee) if _stamp(m) > t and
                    math.hypot(m.twist.linear.x, m.twist.linear.y, m.twist.linear.z) > 1e-3]

        try:
            stop_at = STOP
            for node, fast in restarts:
                wait_sim(stop_at, f"the {node} stop")
                stopped = sim_now()
                if node == "planner":  # a crash
                    procs.procs[node].send_signal(signal.SIGKILL)
                    procs.procs[node].wait(timeout=10.0)
                else:  # as an operator stops it
                    procs.stop(node)
                name = f"{node}{len(phases) + 2}"
                topic = probe.node.resolve_topic_name(
                    (topics.EE_VELOCITY_CMD if node == "planner" else topics.TARGET_POINT)
                    .resolve())
                known = probe.node.count_publishers(topic)  # a killed planner stays a while
                if fast:
                    restarted = sim_now()
                    procs.start(node, again[node], name=name)
                else:
                    # the plant is frozen from DOWN until the new node is up, so the restart
                    # comes DOWN after the stop however long a node takes to start on a busy
                    # machine (2-9 s seen): a longer outage takes the target further round the
                    # circle, and the way back then saturates the pump (the paper's Section
                    # 4.3 behaviour, docs/nodes.md), which is not what this test measures
                    wait_sim(stopped + DOWN[node], f"the {node} restart")
                    plant = procs.procs["sim_plant"]
                    plant.send_signal(signal.SIGSTOP)
                    try:
                        restarted = sim_now()
                        procs.start(node, again[node], name=name)
                        probe.wait_until(
                            lambda t=topic, n=known: probe.node.count_publishers(t) > n, 60.0,
                            f"the new {node}")
                    finally:
                        plant.send_signal(signal.SIGCONT)
                probe.wait_until(lambda r=restarted: bool(moving_after(r)), 120.0,
                                 f"the restarted {node}'s commands")
                first = min(moving_after(restarted))
                wait_sim(first + AFTER, "the measurement")
                procs.procs[node] = procs.procs.pop(name)  # the next phase stops this one
                phases.append(Phase(node, fast, stopped, restarted, first, ""))
                stop_at = sim_now()
            procs.stop("sim_plant")
            time.sleep(0.5)
        except AssertionError as err:
            raise AssertionError(f"{err}\n{procs.logs()}") from None
        states = {}
        for m in probe.get(js):
            sample = JointSample.from_msg(m, arm.joint_names)
            states[sample.stamp_ns] = np.array(sample.position)
        # the plant publishes a step once and re-sends it while no valve command comes; after
        # max_resends re-sends it steps with null valves and publishes the next step. Nulled:
        # sent 1 + max_resends times, and the next step was here before its valve command.
        copies = Counter(_stamp(m) for m in probe.get(js))
        state_at: dict[int, float] = {}
        for w, m in probe.timed(js):
            state_at.setdefault(_stamp(m), w)
        command_at: dict[int, float] = {}
        for w, m in probe.timed(vc):
            command_at.setdefault(_stamp(m), w)
        nulled = sorted(k for k, n in copies.items() if n >= 1 + budget["max_resends"] and
                        k + T in state_at and command_at.get(k, math.inf) > state_at[k + T])
        driven = sorted(_stamp(m) for m in probe.get(vc) if any(abs(u) > 1e-3 for u in m.effort))
        planner_logs = {p: procs.log(f"planner{i + 2}") if p.node == "planner" else
                        procs.log("planner") for i, p in enumerate(phases)}
        phases = [replace(p, log=planner_logs[p]) for p in phases]
        return Run(states, {_stamp(m) for m in probe.get(vc)}, nulled, driven, phases,
                   "\n".join(f"--- {f.stem} ---\n{f.read_text(errors='replace')[-3000:]}"
                             for f in sorted(log_dir.glob("*.log"))))


def _measure(run: Run, phase: Phase, arm: ArmModel) -> tuple[float, float, np.ndarray]:
    """The window of a restart checked and measured: (peak |v| / limit, peak |a| / limit, per
    joint |a| / limit)."""
    nulled = [k for k in run.nulled if phase.stopped <= k <= phase.first]
    if phase.fast:
        # from before the crash (the arm on the circle) through the new planner's first
        # steps; the restart was fast: at most 4 steps nulled (else the optimizer's gap rule,
        # which the slow case checks, restarts the command stream from the measurement)
        assert len(nulled) <= 4, f"{len(nulled)} steps nulled: not a fast restart\n{run.logs}"
        window = (phase.stopped - 2 * T, phase.first + AFTER)
        start = phase.first
    else:
        if phase.node == "planner":  # the slow case: the optimizer's gap rule applies
            assert len(nulled) > 4, f"{len(nulled)} steps nulled: not a slow restart\n{run.logs}"
        # from the first valve opening after the restart (the arm at rest after the stop) to
        # AFTER past the first command the probe saw from the restarted stream
        window = (min(k for k in run.driven if k > phase.restarted), phase.first + AFTER)
        start = window[0]
    # every step of the window was answered by the chain, and in time after the restarted
    # node's first answer (a step the plant nulled for lack of an answer, a chain stall of more
    # than its 0.4 s re-send budget, is a null-valve stop in the middle of the motion)
    missing = [k for k in run.states if window[0] <= k <= window[1] and k not in run.answered]
    assert not missing, (f"{len(missing)} steps not answered, first at {missing[0] / S} s\n"
                         f"{run.logs}")
    stalled = [k for k in run.nulled if start < k <= window[1]]
    assert not stalled, (f"{len(stalled)} steps nulled by the plant, first at "
                         f"{stalled[0] / S} s\n{run.logs}")
    v_ratio, a_ratio, per_joint = _ratios(run.states, arm, *window)
    print(f"\n{phase.node}{' (fast)' if phase.fast else ''} restart: peak joint speed "
          f"{v_ratio:.2f} x its limit, peak joint acceleration {a_ratio:.2f} x its limit (per "
          f"joint {np.round(per_joint, 2)})")
    # the arm did move back towards the circle (not a trivially still window)
    tv, v, _, _ = finite_differences(run.states)
    inside = (tv >= window[0]) & (tv < window[1])
    assert float(np.max(np.abs(v[inside]))) > math.radians(10.0)
    return v_ratio, a_ratio, per_joint


@pytest.mark.parametrize("case", ["target_generator", "planner", "planner_fast"])
def test_after_a_restart_every_joint_ramps_within_its_acceleration_limit(
        arm: ArmModel, tmp_path: Path, case: str) -> None:
    node, fast = case.removesuffix("_fast"), case.endswith("_fast")
    run = _run(arm, tmp_path, LONG if fast else SHORT, [(node, fast)])
    phase = run.phases[0]
    v_ratio, a_ratio, per_joint = _measure(run, phase, arm)
    assert a_ratio <= 1.0, (a_ratio, per_joint, run.logs)
    assert v_ratio <= 1.0, v_ratio
    if node == "target_generator":
        # the stop (target stream lost inside its schedule) is a ramp within the limits too
        _, stop_ratio, stop_joints = _ratios(run.states, arm, phase.stopped - 2 * T,
                                             phase.restarted)
        print(f"target_generator stop: peak joint acceleration {stop_ratio:.2f} x its limit")
        assert stop_ratio <= 1.0, (stop_ratio, stop_joints)
        assert "target stream lost" in phase.log and "target stream resumed" in phase.log
