"""control_chain: planner, flow_optimizer and valve_controller in one process, no DDS between.

    ros2 run hydroarm control_chain --ros-args -p use_sim_time:=true \
        -p flow_optimizer:method:=anti_saturation_flow_optimization
    ros2 run hydroarm control_chain --realtime      # SCHED_FIFO + CPU affinity where permitted
    ros2 run hydroarm control_chain --bridge --ros-args --params-file config/bridge.yaml \
        -p hardware_bridge:autostart:=true         # the hardware bridge in the same process

The three nodes keep their names, parameters, services and topics (`ros2 param set
/hydroarm/flow_optimizer method optimal`, `/hydroarm/pause`, /diagnostics per node; `-r
__ns:=/arm2` moves all three, and `-p flow_optimizer:method:=...` still reaches the node in a
namespace: hydroarm_control.nodes.common.node_targeted_params): they are the node
classes of planner.py, flow_optimizer.py and valve_controller.py, built in one process and spun
by one executor. What changes is the hand-off. Only the planner subscribes to joint_states;
one joint state goes, in that one callback, through the three cores by direct calls
(`hydroarm_control.chain.composed.ComposedChain`: joint state to the optimizer and controller
cores, the planner's step, the optimizer's step on its command, the controller's step on the
setpoint), and the valve command is published first, then ee_velocity_cmd, joint_setpoint,
flow_estimate and status for observers and bags (a step the plant re-sent gets its valve
command again, but the observers' topics only once). The optimizer and controller do not subscribe
to joint_states, ee_velocity_cmd or joint_setpoint. A step that waits for its target point
(lock-step) completes in the target's callback the same way.

Node-specific parameters take the node's name on the command line (`-p planner:k_v:=2.0`) or
a parameter file with one section per node; global ones (`-p use_sim_time:=true`) reach all
three.

Observers (`wait_for_observers`, N, default 0 = off; on the planner node, `-p
wait_for_observers:=1`): the first answer (the first valve command and the step's other
outputs) is held until every topic this process publishes is matched to N subscriptions, and
valve_command to one more, its consumer (the plant or hardware_bridge; not counted with
`--bridge`, whose valves go out by a direct call). A subscription matched after a message went
out never gets it (volatile QoS), and in lock-step the composed chain runs so fast that a
recorder whose discovery of this process ends late misses the start of the run; the plant does
not step until the chain answers, so holding the first answer loses nothing. The experiments
set N = 1 (the recorder). Polled every 10 ms of wall time; said on stderr after 3 s of waiting,
with the topics still short.

Deadline: each valve command's latency (from the joint state's arrival in the process, and in
real time also from its stamp by the node clock, whichever is later) is checked against the
control period; one later than the period counts as a deadline miss on valve_controller's
/diagnostics (`deadline_misses`, with `latency_max_us` and `steps_timed`).
"""

from __future__ import annotations

import array
import gc
import os
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from geometry_msgs.msg import TwistStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState

from hydroarm_base.errors import InputRejected
from hydroarm_control.chain.composed import ComposedChain
from hydroarm_control.chain.controller_core import ControllerOutput
from hydroarm_control.chain.optimizer_core import OptimizerOutput
from hydroarm_control.chain.planner_core import PlannerOutput
from hydroarm_control.nodes.common import (
    JointStateReceipt,
    declare_parameters,
    log_events,
    receive,
    ros_now_ns,
    run_node,
    steady_now,
    steady_timer,
)
from hydroarm_control.nodes.flow_optimizer import FlowOptimizerNode
from hydroarm_control.nodes.parameters import ParamSpec, load_schema
from hydroarm_control.nodes.planner import PlannerNode
from hydroarm_control.nodes.valve_controller import ValveControllerNode
from hydroarm_msgs_py import topics
from hydroarm_msgs_py.convert import (
    ConversionError,
    EndpointVelocity,
    JointSample,
    ValveCommand,
    seconds_to_ns,
)

# Topics a node of the composed chain does not subscribe to (the hand-off is a direct call).
_HANDOFF = {
    "planner": (),
    "hardware_bridge": (topics.VALVE_COMMAND.name,),
    "flow_optimizer": (topics.JOINT_STATES.name, topics.EE_VELOCITY_CMD.name,
                       topics.TELEOP_ACTIVE.name),
    "valve_controller": (topics.JOINT_STATES.name, topics.JOINT_SETPOINT.name),
}


OBSERVER_CHECK_S = 0.01  # [s] wall time between checks while the first answer is held
OBSERVER_WARN_S = 3.0  # [s] held this long: say which topics still lack observers
OBSERVER_WARN_REPEAT_S = 30.0  # [s] and again this often
OBSERVER_ACK_S = 0.5  # [s] at close: wait this long for the observers to acknowledge
_NOT_OBSERVED = ("/parameter_events",)  # rclpy's own publisher: nobody records it


def chain_parameter_specs() -> list[ParamSpec]:
    """control_chain's own parameters (config/parameters.yaml, `shared`), declared on its
    planner node beside the planner's."""
    return [load_schema().shared_spec("wait_for_observers")]


class ObserverGate:
    """Holds the chain's first answer until its observers are matched (`wait_for_observers`).

    `needs` gives, at each check, (publisher, subscriptions needed) for every publisher of the
    process; `ready` compares them with the publishers' matched subscriptions
    (`get_subscription_count`). Once open it stays open: only the first answer waits.
    """

    def __init__(self, observers: int) -> None:
        self.observers = observers
        self.open = observers <= 0
        self.held: tuple[Any, ...] | None = None  # the withheld answer
        self.since: float | None = None  # wall time the first answer was held [s]
        self._next_warning = OBSERVER_WARN_S

    @staticmethod
    def short(needs: Sequence[tuple[Any, int]]) -> list[str]:
        """`topic matched/needed` for every publisher still short of its subscriptions."""
        out = []
        for pub, need in needs:
            got = pub.get_subscription_count()
            if got < need:
                out.append(f"{pub.topic_name} {got}/{need}")
        return out

    def hold(self, answer: tuple[Any, ...], now_s: float) -> None:
        self.held = answer
        if self.since is None:
            self.since = now_s

    def warning(self, short: Sequence[str], now_s: float) -> str | None:
        """The line to say while held (after OBSERVER_WARN_S, then every
        OBSERVER_WARN_REPEAT_S), or None."""
        waited = now_s - (self.since if self.since is not None else now_s)
        if waited < self._next_warning:
            return None
        self._next_warning = waited + OBSERVER_WARN_REPEAT_S
        return (f"control_chain: first answer held {waited:.0f} s for wait_for_observers="
                f"{self.observers}; not yet matched: {', '.join(short)} (is the recorder "
                "running in this namespace and ROS_DOMAIN_ID?)")


class _Composed:
    """Mixin of the composed chain's nodes: no subscription to the topics the chain hands off
    (plus `skip`), and, given a `lock`, every callback of the node (subscriptions, timers,
    services, parameter changes) runs holding it, so a step driven from another thread (the
    composed hardware bridge's UDP thread) never interleaves with them."""

    _handoff_name = ""  # the node's key in _HANDOFF (set by each composed node class)

    def __init__(self, *, lock: threading.RLock | None = None, skip: Sequence[str] = (),
                 **node_kwargs: Any) -> None:
        self._chain_lock = lock
        self._skip = tuple(_HANDOFF.get(self._handoff_name, ())) + tuple(skip)
        super().__init__(**node_kwargs)

    def _locked(self, callback: Any) -> Any:
        lock = self._chain_lock
        if lock is None:
            return callback

        def run(*args: Any, **kwargs: Any) -> Any:
            with lock:
                return callback(*args, **kwargs)
        return run

    def create_subscription(self, msg_type: Any, topic: str, callback: Any, *args: Any,
                            **kwargs: Any) -> Any:
        if topic.rsplit("/", 1)[-1] in self._skip or topic in self._skip:
            return None
        return super().create_subscription(  # type: ignore[misc]
            msg_type, topic, self._locked(callback), *args, **kwargs)

    def create_timer(self, timer_period_sec: float, callback: Any, *args: Any,
                     **kwargs: Any) -> Any:
        return super().create_timer(timer_period_sec,  # type: ignore[misc]
                                    self._locked(callback), *args, **kwargs)

    def create_service(self, srv_type: Any, srv_name: str, callback: Any, *args: Any,
                       **kwargs: Any) -> Any:
        return super().create_service(srv_type, srv_name,  # type: ignore[misc]
                                      self._locked(callback), *args, **kwargs)

    def add_on_set_parameters_callback(self, callback: Any) -> Any:
        return super().add_on_set_parameters_callback(  # type: ignore[misc]
            self._locked(callback))

    def add_post_set_parameters_callback(self, callback: Any) -> Any:
        return super().add_post_set_parameters_callback(  # type: ignore[misc]
            self._locked(callback))


class ChainOptimizerNode(_Composed, FlowOptimizerNode):
    _handoff_name = "flow_optimizer"


class ChainControllerNode(_Composed, ValveControllerNode):
    _handoff_name = "valve_controller"


class _Rejections:
    """Counts a rejected input on every core (what `reject` the receipt helpers call)."""

    def __init__(self, *cores: Any) -> None:
        self.cores = cores

    def reject(self, topic: str, err: InputRejected) -> None:
        for core in self.cores:
            core.reject(topic, err)


class DeadlineMonitor:
    """Counts valve commands later than one control period after their joint state."""

    def __init__(self, counters: Any, period_ns: int) -> None:
        self.counters = counters
        self.period_ns = period_ns
        self.max_ns = 0
        for key in ("deadline_misses", "steps_timed", "latency_max_us"):
            counters.inc(key, 0)

    def observe(self, latency_ns: int) -> None:
        self.counters.inc("steps_timed")
        if latency_ns > self.period_ns:
            self.counters.inc("deadline_misses")
        if latency_ns > self.max_ns:
            self.counters.inc("latency_max_us", latency_ns // 1000 - self.max_ns // 1000)
            self.max_ns = latency_ns


class GcOutsideStep:
    """Keeps the garbage collector out of the step: automatic collection off, the same
    generational schedule run right after a step's outputs are out (the idle part of the
    period). Collections that still happen inside a step (a long burst of callbacks) are
    counted on /diagnostics (`gc_in_step`, with their total time `gc_in_step_us`)."""

    def __init__(self, counters: Any, *, enabled: bool = True) -> None:
        self.counters = counters
        self.enabled = enabled
        self.in_step = False
        self._t0 = 0
        self._threshold = gc.get_threshold()
        counters.inc("gc_in_step", 0)
        counters.inc("gc_in_step_us", 0)
        gc.callbacks.append(self._on_gc)
        if enabled:
            gc.disable()

    def _on_gc(self, phase: str, info: dict[str, int]) -> None:
        if not self.in_step:
            return
        if phase == "start":
            self._t0 = time.perf_counter_ns()
        else:
            self.counters.inc("gc_in_step")
            self.counters.inc("gc_in_step_us", (time.perf_counter_ns() - self._t0) // 1000)

    def after_step(self) -> None:
        """Python's own thresholds (gc.get_threshold), applied between steps."""
        self.in_step = False
        if not self.enabled:
            return
        c0, c1, c2 = gc.get_count()
        t0, t1, t2 = self._threshold
        if c0 < t0:
            return
        gc.collect(2 if c1 >= t1 and c2 >= t2 else 1 if c1 >= t1 else 0)

    def close(self) -> None:
        if self._on_gc in gc.callbacks:
            gc.callbacks.remove(self._on_gc)
        if self.enabled:
            gc.enable()


class _Messages:
    """Preallocated messages of the hot path (rclpy serialises on publish, so one message
    object per topic can be refilled every step): the valve command and ee_velocity_cmd.
    They are field for field what ValveCommand.to_msg / EndpointVelocity.to_msg give."""

    def __init__(self, names: Sequence[str], frame_id: str) -> None:
        self.valve = JointState()
        self.valve.name = list(names)
        self.twist = TwistStamped()
        self.twist.header.frame_id = frame_id

    def valve_command(self, command: ValveCommand) -> JointState:
        m = self.valve
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(command.stamp_ns, 1_000_000_000)
        m.effort = array.array("d", command.opening.tobytes())
        return m

    def ee_velocity(self, command: EndpointVelocity) -> TwistStamped:
        m = self.twist
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(command.stamp_ns, 1_000_000_000)
        m.header.frame_id = command.frame_id
        lin = m.twist.linear
        lin.x, lin.y, lin.z = (float(v) for v in command.linear)
        return m


class ControlChainNode(_Composed, PlannerNode):
    """The planner node, owning the optimizer and controller nodes of the same process.

    `external_states`: joint states come from a node of this process by `on_sample_in`, not
    from the joint_states topic (the composed hardware bridge); then every callback of the
    three nodes holds one lock, and `valve_sink` gets each valve command before it is
    published.
    """

    _handoff_name = "planner"
    says_teleop_active = False  # ComposedChain.hand_off tells the optimizer core directly

    def __init__(self, *, gc_outside_step: bool = True, external_states: bool = False,
                 **node_kwargs: Any) -> None:
        lock = threading.RLock() if external_states else None
        skip = (topics.JOINT_STATES.name,) if external_states else ()
        super().__init__(lock=lock, skip=skip, **node_kwargs)
        self.valve_sink: Callable[[ValveCommand], None] | None = None
        # The companions follow this node's /clock subscription (one per process, not three).
        share = (topics.CLOCK.name,) if self._time_source_of(self) is not None else ()
        self.optimizer_node = ChainOptimizerNode(lock=lock, skip=share, **node_kwargs)
        self.controller_node = ChainControllerNode(lock=lock, skip=share, **node_kwargs)
        time_source = self._time_source_of(self)
        if time_source is not None:
            for other in (self.optimizer_node, self.controller_node):
                time_source.attach_clock(other.get_clock())
        self.companions: tuple[Node, ...] = (self.optimizer_node, self.controller_node)
        self.bridge_node: Node | None = None  # with_bridge: the composed hardware_bridge
        self.chain = ComposedChain(self.core, self.optimizer_node.core, self.controller_node.core)
        self._all_cores = _Rejections(self.core, self.optimizer_node.core,
                                      self.controller_node.core)
        # The nodes' own joint-state receipt (conversion, checks, clock warning); a rejection
        # is counted by each node, as three subscribers would count it.
        self.receipt = JointStateReceipt(self, self._all_cores.reject,
                                         plausible=self.core.model.config)
        period = float(self.get_parameter("control_period_s").value)
        counters = self.controller_node.core.counters
        self.deadline = DeadlineMonitor(counters, seconds_to_ns(period))
        self.gc = GcOutsideStep(counters, enabled=gc_outside_step)
        self.messages = _Messages(self.names, self.frame_id)
        self._emitted_ns: int | None = None  # stamp of the last step emitted (_emit)
        self._arrived_ns: dict[int, int] = {}  # joint-state stamp -> arrival (perf counter)
        self._now: int | None = None  # the node clock read at this callback's start
        own = declare_parameters(self, chain_parameter_specs())
        self.observers = ObserverGate(own["wait_for_observers"])
        self.observer_timer = steady_timer(self, OBSERVER_CHECK_S, self._on_observer_check)
        self.observer_timer.cancel()
        self.get_logger().info("control_chain: planner, flow_optimizer and valve_controller "
                               "in one process, handing off by direct calls")

    @staticmethod
    def _time_source_of(node: Any) -> Any:
        """rclpy's TimeSource of a node (`Node._time_source`, not public API: without it every
        node keeps its own /clock subscription, which is correct, only dearer)."""
        ts = getattr(node, "_time_source", None)
        return ts if hasattr(ts, "attach_clock") else None

    # ---- the hot path ---------------------------------------------------------------------

    def on_joint_state(self, msg: JointState) -> None:
        arrived = time.perf_counter_ns()
        self.gc.in_step = True
        now = self._now = ros_now_ns(self)
        sample = self.receipt.receive(msg, self.names, now)
        if sample is None:
            self.log_core()  # the planner's first rejection of each reason, said once
            self.gc.after_step()
            return
        self._step(sample, now, arrived)

    def on_sample_in(self, sample: JointSample, arrived_ns: int | None = None) -> None:
        """A joint state handed in by a node of this process (the composed bridge), from any
        thread: the same step as a joint_states message, holding the chain's lock."""
        arrived = time.perf_counter_ns() if arrived_ns is None else arrived_ns
        lock = self._chain_lock
        if lock is None:
            raise RuntimeError("on_sample_in needs ControlChainNode(external_states=True)")
        with lock:
            self.gc.in_step = True
            now = self._now = ros_now_ns(self)
            self.receipt.clock.check("joint_states", sample.stamp_ns, now)
            self._step(sample, now, arrived)

    def _step(self, sample: JointSample, now: int | None, arrived: int) -> None:
        if len(self._arrived_ns) > 16:
            self._arrived_ns.clear()
        self._arrived_ns[sample.stamp_ns] = arrived
        self.chain.on_sample(sample, now)
        self.on_sample(sample, now)  # the planner node's step; its output comes to publish()
        self._now = None
        self.gc.after_step()

    def publish(self, out: PlannerOutput) -> None:
        """The planner's output: down the chain, valve command out first, then the rest."""
        now = self._now if self._now is not None else ros_now_ns(self)
        opt, ctl = self.chain.hand_off(out, now)
        gate = self.observers
        if not gate.open and (gate.held is not None or gate.short(self.observer_needs())):
            # Held for the observers (a re-sent step 0 replaces it: the same answer, from the
            # cores' caches). Not a deadline miss: it waits on purpose.
            self._arrived_ns.pop(out.command.stamp_ns, None)
            self.wait_timer.cancel()
            gate.hold((out, opt, ctl), steady_now())
            self.observer_timer.reset()
            return
        gate.open = True
        self._emit(out, opt, ctl)

    def observer_needs(self) -> list[tuple[Any, int]]:
        """(publisher, subscriptions needed) for every topic this process publishes."""
        n = self.observers.observers
        valve = self.controller_node.pub
        return [(pub, n + 1 if pub is valve and self.valve_sink is None else n)
                for node in (self, *self.companions) for pub in node.publishers
                if pub.topic_name not in _NOT_OBSERVED]

    def _on_observer_check(self) -> None:
        gate = self.observers
        short = gate.short(self.observer_needs())
        now = steady_now()
        if short:
            line = gate.warning(short, now)
            if line is not None:
                self.get_logger().warning(line)
            return
        self.observer_timer.cancel()
        gate.open = True
        held, gate.held = gate.held, None
        waited = now - (gate.since if gate.since is not None else now)
        self.get_logger().info(f"control_chain: every output matched to its "
                               f"{gate.observers} observer(s) after holding the first answer "
                               f"{waited:.2f} s")
        if held is not None:
            self._emit(*held)

    def _emit(self, out: PlannerOutput, opt: OptimizerOutput | None,
              ctl: ControllerOutput | None) -> None:
        if ctl is not None:
            if self.valve_sink is not None:  # the composed bridge: UDP out before anything
                self.valve_sink(ctl.command)
            self.controller_node.pub.publish(self.messages.valve_command(ctl.command))
            self._time(out.command.stamp_ns)
            if self.controller_node.core.events:
                log_events(self.controller_node, self.controller_node.core.events,
                           warn=ctl.reason != "pid")
        self.wait_timer.cancel()
        stamp = out.command.stamp_ns
        if stamp == self._emitted_ns:
            return  # a re-sent step: its valve command again, the observers had the rest
        self._emitted_ns = stamp
        self.pub.publish(self.messages.ee_velocity(out.command))
        if opt is not None:
            self.optimizer_node.publish(opt)

    def _time(self, stamp_ns: int) -> None:
        arrived = self._arrived_ns.pop(stamp_ns, None)
        if arrived is None:
            return
        latency = time.perf_counter_ns() - arrived
        if not self.sim_time:  # real time: also the age of the measurement by the node clock
            now = ros_now_ns(self)
            if now is not None:
                latency = max(latency, now - stamp_ns)
        self.deadline.observe(latency)

    def on_callback_error(self, text: str) -> None:
        """run_node: a callback of this process raised. The controller companion nulls the
        valve_command topic (its own on_callback_error, latched); with the composed bridge the
        null also goes to the arm at once (the bridge's command path)."""
        if self.valve_sink is not None:
            self.valve_sink(ValveCommand.null(ros_now_ns(self) or 0, self.names))

    def close(self) -> None:
        bridge = getattr(self, "bridge_node", None)
        if bridge is not None:  # stop the UDP thread before the chain goes
            bridge.close()
        self.gc.close()
        if self.observers.observers > 0 and self.context.ok():
            # the observers (a recorder) get the last steps too, as sim_plant's close does
            from rclpy.duration import Duration

            deadline = steady_now() + OBSERVER_ACK_S
            for pub, _ in self.observer_needs():
                pub.wait_for_all_acked(Duration(seconds=max(0.0, deadline - steady_now())))


# ---- the hardware bridge in the chain's process ---------------------------------------------


def chain_bridge_node(chain: ControlChainNode, **node_kwargs: Any) -> Any:
    """hardware_bridge composed with the chain (`control_chain --bridge`): a state datagram in
    gives the valve datagram out in the bridge's UDP thread, with no DDS between.

    The bridge node is `hydroarm_control.nodes.hardware_bridge`'s, unchanged but for three
    things: it does not subscribe valve_command; each accepted state, converted as the bridge
    converts it, goes to `chain.on_sample_in` (the chain's step under its lock), whose valve
    command comes back through `forward_valves`, the bridge's own command path (stamp check,
    `BridgeCore.submit_valves`: limits, encode, send); only then are joint_states, hps_state and
    chamber_pressures published for observers. The bridge's timeouts and null-valve rules are
    those of its core, untouched. Valve mode only (a target running its own PID takes
    setpoints: run the separate nodes).
    """
    from hydroarm_control.model.errors import ConfigError
    from hydroarm_control.nodes import hardware_bridge as hb

    class ChainBridgeNode(_Composed, hb.HardwareBridgeNode):
        _handoff_name = "hardware_bridge"

        def __init__(self, **kwargs: Any) -> None:
            self.chain = chain  # before the bridge starts its UDP thread
            super().__init__(**kwargs)
            if self.config.mode != "valve":
                self.close()  # the link was opened: close it before refusing
                raise ConfigError("hardware_bridge:mode", self.config.mode,
                                  "valve with control_chain --bridge (the chain computes valve "
                                  "commands; for setpoint mode run the separate nodes)",
                                  source="control_chain")
            chain.valve_sink = self.forward_valves

        def forward_valves(self, cmd: ValveCommand) -> None:
            if not getattr(self, "_active", True):  # a managed bridge not yet active
                return
            if receive(self._reject, "valve_command", self._checked, cmd) is None:
                return
            self.core.submit_valves(cmd.opening.tolist())

        def _on_state(self, accepted: Any) -> None:
            arrived = time.perf_counter_ns()
            state = accepted.message
            stamp = self._now_ns()
            q = np.array(state.positions)
            chambers = np.array(state.chamber_pressures)
            energy = self._energy.add(state.stamp_ns, state.supply_pressure, state.pump_flow)
            try:
                torque = hb.hydraulic_torques(self._geometry, q, chambers)
                js = JointSample(stamp, self.names, q, np.array(state.velocities), torque)
                cp = hb.ChamberPressures(stamp, self.names, chambers)
                hps = hb.HpsState(
                    stamp_ns=stamp, supply_pressure=state.supply_pressure,
                    pressure_setpoint=state.pressure_setpoint, pump_flow=state.pump_flow,
                    relief_flow=state.relief_flow, energy=energy, q_max=state.q_max)
            except ConversionError as err:  # cannot happen for a decoded state
                self.get_logger().error(f"target state not usable: {err}")
                return
            if not getattr(self, "_active", True) or not self.context.ok():
                return
            self.chain.on_sample_in(js, arrived)  # valve datagram out through forward_valves
            self._pub_js.publish(js.to_msg())
            self._pub_cp.publish(cp.to_msg())
            self._pub_hps.publish(hps.to_msg())
            pub_values = getattr(self, "_pub_hps_values", None)
            if pub_values is not None:
                pub_values.publish(hps.to_values_msg())

    return ChainBridgeNode(**node_kwargs)


# ---- real-time scheduling ----------------------------------------------------------------


def apply_realtime(priority: int = 80, cpu: int | None = None) -> list[str]:
    """SCHED_FIFO at `priority` and pinning to one CPU (default: the last one), where the OS
    permits it; returns what was done and what was not, one line each."""
    lines: list[str] = []
    cpus = sorted(os.sched_getaffinity(0))
    target = cpus[-1] if cpu is None else cpu
    try:
        os.sched_setaffinity(0, {target})
        lines.append(f"pinned to CPU {target}")
    except (OSError, ValueError) as err:
        lines.append(f"CPU affinity {target} not set ({err}); running on CPUs {cpus}")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        lines.append(f"SCHED_FIFO priority {priority}")
    except PermissionError:
        lines.append(f"SCHED_FIFO priority {priority} not permitted for this user (needs "
                     "CAP_SYS_NICE or an rtprio limit in /etc/security/limits.conf); running "
                     "with the normal scheduler")
    except OSError as err:
        lines.append(f"SCHED_FIFO not set ({err}); running with the normal scheduler")
    return lines


def _realtime_options(argv: list[str]) -> tuple[dict[str, int] | None, list[str]]:
    """Strip `--realtime`, `--rt-priority N`, `--cpu N` (before --ros-args) from argv."""
    options: dict[str, int] | None = None
    rest: list[str] = []
    it = iter(argv)
    ros = False
    for arg in it:
        if ros or arg == "--ros-args":
            ros = True
            rest.append(arg)
        elif arg == "--realtime":
            options = options or {}
        elif arg in ("--rt-priority", "--cpu"):
            value = next(it, None)
            if value is None or not value.isdigit():
                raise SystemExit(f"control_chain: {arg} needs a non-negative integer")
            options = options or {}
            options["priority" if arg == "--rt-priority" else "cpu"] = int(value)
        else:
            rest.append(arg)
    return options, rest


def with_bridge(**node_kwargs: Any) -> ControlChainNode:
    """The chain with hardware_bridge composed in (`control_chain --bridge`)."""
    chain = ControlChainNode(external_states=True, **node_kwargs)
    chain.bridge_node = chain_bridge_node(chain, **node_kwargs)
    chain.companions = (*chain.companions, chain.bridge_node)
    return chain


def main(args: Sequence[str] | None = None) -> int:
    argv = list(sys.argv if args is None else args)
    bridge = "--bridge" in argv[: argv.index("--ros-args")] if "--ros-args" in argv else \
        "--bridge" in argv
    if bridge:
        argv.remove("--bridge")
    options, argv = _realtime_options(argv)
    if options is not None:
        for line in apply_realtime(**options):
            print(f"control_chain --realtime: {line}", file=sys.stderr, flush=True)
    return run_node(with_bridge if bridge else ControlChainNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
