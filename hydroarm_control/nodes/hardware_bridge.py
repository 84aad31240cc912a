"""`hardware_bridge`: the node graph's plant interface towards a real arm over UDP (issue 8).

It sits exactly where `sim_plant` sits (paper Figure 6: the host sends commands to the real-time
target, the encoders, the flow meter and the pressure sensors come back):

- subscribes `valve_command` (mode `valve`) or `joint_setpoint` (mode `setpoint`, for a target
  that runs its own PID as in the paper), checks every message and forwards it to the target;
- publishes `joint_states` (position, velocity, hydraulic joint torque from the measured chamber
  pressures), `hps_state` (supply pressure, pump flow, relief flow, energy of eq 38, Q_max) and
  `chamber_pressures`, one of each per accepted target state, stamped with this node's clock at
  reception (wall time: there is no /clock from the bridge; the chain runs event-driven off
  joint_states);
- publishes its health on /diagnostics: link freshness, drops by reason, rejected commands.

Safety (docs/hardware_bridge.md): when the target's state is stale this node publishes no
joint_states (the valve controller then nulls the valves itself) and /diagnostics goes ERROR;
it sends null valves to the target whenever the state is stale, no valid command came within
`command_timeout_s`, or a command was rejected (non-finite, out of range, unknown joints, stamp
older than `command_timeout_s` or from the future).

A managed (lifecycle) node, as ROS users expect of a hardware interface (docs/hardware_bridge.md,
"Lifecycle"): it starts unconfigured; `configure` opens the socket and checks that the peer
answers, `activate` starts commanding, `deactivate` puts the valves to null, `cleanup` and
`shutdown` close everything:

    ros2 run hydroarm hardware_bridge
    ros2 lifecycle set /hydroarm/hardware_bridge configure
    ros2 lifecycle set /hydroarm/hardware_bridge activate

`-p autostart:=true` configures and activates at start-up (no lifecycle manager needed).
SIGINT/SIGTERM null the valves before the socket closes.

All link logic is in `hydroarm_control.bridge.BridgeCore`; this module only moves messages.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from hydroarm_base.errors import InputRejected
from hydroarm_control.bridge import (
    BridgeConfig,
    BridgeCore,
    BridgeStatus,
    CommandLimits,
    TimeoutEvents,
    parse_bridge_config,
)
from hydroarm_control.bridge.config import bridge_parameter_defaults
from hydroarm_control.bridge.errors import BridgeError
from hydroarm_control.bridge.measurements import EnergyMeter, hydraulic_torques
from hydroarm_control.chain.stamps import StampGuard, StampPolicy
from hydroarm_control.model.config import Section, load_config
from hydroarm_control.model.cylinders import CylinderGeometry
from hydroarm_control.nodes.common import (
    Health,
    ParameterError,
    declare_parameters,
    in_default_namespace,
    receive,
    run_node,
    steady_timer,
)
from hydroarm_control.nodes.parameters import ParamSpec, node_specs
from hydroarm_link.link import Accepted
from hydroarm_msgs_py import qos, topics
from hydroarm_msgs_py.convert import (
    ChamberPressures,
    ConversionError,
    HpsState,
    JointSample,
    JointSetpoint,
    ValveCommand,
)
from hydroarm_msgs_py.udp_codec import TargetState

NODE_NAME = "hardware_bridge"
RCLError = _rclpy.RCLError

# InputRejected reasons (hydroarm_msgs_py.convert, chain.stamps) -> the core's reject reasons.
_REASON = {
    "non_finite": "non_finite", "wrong_length": "length", "unknown_joint": "names",
    "duplicate_joint": "names", "missing_joint": "names", "out_of_range": "out_of_range",
    "bad_stamp": "stamp", "stamp_past": "stamp", "stamp_future": "stamp",
}
_NODE_ONLY = frozenset({"prefix", "autostart", "peer_check_timeout_s", "arm_config"})


def parameter_specs() -> list[ParamSpec]:
    """The node's parameters (config/parameters.yaml, `hardware_bridge`), defaults from
    config/bridge.yaml (section hardware_bridge)."""
    return node_specs(NODE_NAME, None, bridge_parameter_defaults())


class HardwareBridgeNode(LifecycleNode):
    """The node shell over `BridgeCore` (module docstring), a managed (lifecycle) node:

    - unconfigured (start-up): parameters checked, no socket;
    - configure: bind the socket, start the receive/watchdog thread (null valves go out every
      `null_period_s` from now on), and wait up to `peer_check_timeout_s` for a valid state from
      the configured peer; without one the transition fails and everything is closed again;
    - inactive: the link runs, ROS commands are ignored, the target gets null valves, the data
      topics are silent (lifecycle publishers) and /diagnostics reports the link;
    - activate: commands are forwarded and joint_states, hps_state, chamber_pressures flow;
    - deactivate: null valves at once, then as in inactive;
    - cleanup / shutdown / error: null valves, thread stopped, socket closed.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **in_default_namespace(kwargs))
        params = declare_parameters(self, parameter_specs())
        if self.get_parameter("use_sim_time").value:
            raise ParameterError(NODE_NAME, "use_sim_time", True,
                                 "false: the bridge runs on wall time, it has no /clock to follow "
                                 "(run the chain without use_sim_time against a real arm)")
        link_params = {k: v for k, v in params.items() if k not in _NODE_ONLY}
        self.config: BridgeConfig = parse_bridge_config(
            Section(link_params, NODE_NAME, f"node {NODE_NAME} parameters"))
        arm = load_config(params["arm_config"] or None)
        self.names = arm.joint_names
        self._geometry = CylinderGeometry.from_config(arm)
        self._limits = CommandLimits.from_config(arm, self.config.setpoint_position_margin,
                                                 self.config.setpoint_velocity_scale)
        self._peer_check_s: float = params["peer_check_timeout_s"]
        self._core: BridgeCore | None = None
        self._active = False
        self._energy = EnergyMeter()
        self._guard = StampGuard(StampPolicy(max_future_ns=int(self.config.watchdog_period * 1e9),
                                             max_age_ns=int(self.config.command_timeout * 1e9)))
        self._guard_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._entities: list[Any] = []
        self._health = Health(self, self._health_values, self._health_level,
                              rate=1.0 / self.config.diagnostics_period)
        me = self.get_fully_qualified_name()
        self._autostart_attempts = 0
        self._autostart_timer = None
        if params["autostart"]:
            self.get_logger().info("autostart: configure (until the target answers), then "
                                   "activate")
            self._autostart_timer = steady_timer(self, 0.05, self._autostart)
        else:
            self.get_logger().info(
                f"unconfigured (managed node): `ros2 lifecycle set {me} configure` opens the "
                f"link, `ros2 lifecycle set {me} activate` starts commanding (or -p "
                "autostart:=true)")

    def _autostart(self) -> None:
        """autostart: try configure until the peer answers (a target may come up after the
        host), then activate; each try waits up to peer_check_timeout_s."""
        if self._autostart_timer is None:
            return
        if self.lifecycle_state != "unconfigured":  # someone drove the lifecycle meanwhile
            self._autostart_timer.cancel()
            self._autostart_timer = None
            return
        self._autostart_attempts += 1
        try:
            ok = self.trigger_configure() == TransitionCallbackReturn.SUCCESS
            if ok:
                self._autostart_timer.cancel()
                self._autostart_timer = None
                self.trigger_activate()
        except RCLError:
            if self.context.ok():
                raise
            self._teardown()  # shutting down mid-transition: nothing left to announce
            return
        if not ok and self._autostart_attempts == 1:
            self.get_logger().warning("autostart: configure failed; retrying every second "
                                      "until the target answers")
        if not ok and self._autostart_timer is not None:
            self._autostart_timer.timer_period_ns = 1_000_000_000

    @property
    def core(self) -> BridgeCore:
        """The link (exists from configure to cleanup)."""
        if self._core is None:
            raise RuntimeError(f"{NODE_NAME} is not configured: no link")
        return self._core

    @property
    def lifecycle_state(self) -> str:
        """The current primary state's label (unconfigured, inactive, active, finalized)."""
        return str(self._state_machine.current_state[1])

    # ------------------------------------------------------------ lifecycle

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            core = BridgeCore(self.config, self._limits)
        except BridgeError as err:
            self.get_logger().error(f"configure failed: {err}")
            return TransitionCallbackReturn.FAILURE
        self._core = core
        self._entities = [
            self.create_lifecycle_publisher(JointState, topics.JOINT_STATES.name,
                                            qos.profile(topics.JOINT_STATES)),
            self.create_lifecycle_publisher(DiagnosticArray, topics.HPS_STATE.name,
                                            qos.profile(topics.HPS_STATE)),
            self.create_lifecycle_publisher(  # plottable twin of hps_state
                Float64MultiArray, topics.HPS_VALUES.name, qos.profile(topics.HPS_VALUES)),
            self.create_lifecycle_publisher(JointState, topics.CHAMBER_PRESSURES.name,
                                            qos.profile(topics.CHAMBER_PRESSURES)),
        ]
        self._pub_js, self._pub_hps, self._pub_hps_values, self._pub_cp = self._entities
        if self.config.mode == "valve":
            sub = self.create_subscription(JointState, topics.VALVE_COMMAND.name,
                                           self._on_valve_command,
                                           qos.profile(topics.VALVE_COMMAND))
        else:
            sub = self.create_subscription(JointState, topics.JOINT_SETPOINT.name,
                                           self._on_setpoint, qos.profile(topics.JOINT_SETPOINT))
        self._entities.append(sub)
        self._stop.clear()
        self._thread = threading.Thread(target=core.run, name="hardware_bridge_udp",
                                        args=(self._stop, self._on_state, self._on_events),
                                        daemon=True)
        self._thread.start()
        local = core.local
        peer = f"{self.config.link.peer_address}:{self.config.link.peer_port}"
        self.get_logger().info(
            f"{self.config.mode} mode: UDP {local[0]}:{local[1]} <-> target {peer}; state timeout "
            f"{self.config.state_timeout * 1e3:g} ms, command timeout "
            f"{self.config.command_timeout * 1e3:g} ms")
        if self._peer_check_s > 0.0:
            deadline = time.monotonic() + self._peer_check_s
            while not core.state_fresh and time.monotonic() < deadline and self.context.ok():
                self._stop.wait(0.005)
            if not self.context.ok():  # stopped by a signal while waiting
                self._teardown()
                return TransitionCallbackReturn.FAILURE
            if not core.state_fresh:
                drops = {k: v for k, v in core.status().drops.items() if v}
                # autostart retries every second: say it the first time and every 30th
                if self._autostart_attempts % 30 <= 1:
                    self.get_logger().error(
                        f"configure failed: no valid state from the target {peer} within "
                        f"{self._peer_check_s:g} s (drops: {drops or 'none'}); link closed")
                self._teardown()
                return TransitionCallbackReturn.FAILURE
        self.get_logger().info("configured (inactive): the target gets null valves until "
                               "activate")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        ret = super().on_activate(state)  # enables the lifecycle publishers
        if ret != TransitionCallbackReturn.SUCCESS:
            return ret
        self._active = True
        what = "valve_command" if self.config.mode == "valve" else "joint_setpoint"
        fresh = "" if self.core.state_fresh else " (no fresh target state: held at null)"
        self.get_logger().info(f"active: forwarding {what} to the target{fresh}")
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self.core.stop_commanding()
        self.get_logger().info("inactive: null valves")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        self.get_logger().info("cleaned up: link closed")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.get_logger().error("error in a transition: null valves, link closed")
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def _stop_link(self) -> None:
        """Null valves, stop the UDP thread, close the socket (safe to call in any state)."""
        self._active = False
        core, self._core = self._core, None
        if core is None:
            return
        core.stop_commanding()
        self._stop.set()
        if self._thread is not None and self._thread.is_alive():
            self._thread.join(2.0)
        self._thread = None
        core.close()

    def _teardown(self) -> None:
        """Back to unconfigured: the link stopped and the topics' entities destroyed."""
        self._stop_link()
        for entity in self._entities:
            if hasattr(entity, "on_activate"):  # a lifecycle publisher
                self.destroy_lifecycle_publisher(entity)
            else:
                self.destroy_subscription(entity)
        self._entities = []

    # ------------------------------------------------------------ ROS -> target

    def _now_ns(self) -> int:
        return int(self.get_clock().now().nanoseconds)

    def _check_stamp(self, stamp_ns: int) -> None:
        with self._guard_lock:
            self._guard.check(stamp_ns, self._now_ns())

    def _reject(self, topic: str, err: InputRejected) -> None:
        self.core.reject(_REASON.get(err.reason, "malformed"))

    def _checked(self, record: Any) -> Any:
        """A command record whose stamp passed the check (a receipt's `convert`)."""
        self._check_stamp(record.stamp_ns)
        return record

    def _stamped(self, convert: Any, msg: JointState) -> Any:
        """A command message converted and its stamp checked (the receipt's `convert`)."""
        return self._checked(convert(msg, self.names))

    def _on_valve_command(self, msg: JointState) -> None:
        if not self._active:  # inactive: the target keeps getting null valves
            return
        cmd = receive(self._reject, "valve_command", self._stamped, ValveCommand.from_msg, msg)
        if cmd is None:
            return
        self.core.submit_valves(cmd.opening.tolist())

    def _on_setpoint(self, msg: JointState) -> None:
        if not self._active:
            return
        sp = receive(self._reject, "joint_setpoint", self._stamped, JointSetpoint.from_msg, msg)
        if sp is None:
            return
        if sp.position is None:
            self.core.submit_hold()
        else:
            self.core.submit_setpoint(sp.position.tolist(), sp.velocity.tolist())

    # ------------------------------------------------------------ target -> ROS

    def _on_state(self, accepted: Accepted) -> None:
        state = accepted.message
        assert isinstance(state, TargetState)
        stamp = self._now_ns()
        q = np.array(state.positions)
        chambers = np.array(state.chamber_pressures)
        energy = self._energy.add(state.stamp_ns, state.supply_pressure, state.pump_flow)
        try:
            torque = hydraulic_torques(self._geometry, q, chambers)
            js = JointSample(stamp, self.names, q, np.array(state.velocities), torque)
            cp = ChamberPressures(stamp, self.names, chambers)
            hps = HpsState(stamp_ns=stamp, supply_pressure=state.supply_pressure,
                           pressure_setpoint=state.pressure_setpoint, pump_flow=state.pump_flow,
                           relief_flow=state.relief_flow, energy=energy, q_max=state.q_max)
        except ConversionError as err:  # cannot happen for a decoded state; never crash on it
            self.get_logger().error(f"target state not publishable: {err}")
            return
        if not self._active or not self.context.ok():  # inactive, or shutting down (SIGINT)
            return
        self._pub_js.publish(js.to_msg())
        self._pub_cp.publish(cp.to_msg())
        self._pub_hps.publish(hps.to_msg())
        self._pub_hps_values.publish(hps.to_values_msg())

    def _on_events(self, events: TimeoutEvents) -> None:
        """Runs in the UDP thread: say it once, and publish the health at once."""
        if not self.context.ok():
            return
        if events.state_went_stale:
            self.get_logger().error(self.core.status().message)
        elif events.commands_went_stale and self._active:
            self.get_logger().warning(
                f"no valid command for {self.config.command_timeout * 1e3:g} ms: null valves")
        self._health.publish()

    # ------------------------------------------------------------ health

    def _health_level(self) -> tuple[str, str]:
        state = self.lifecycle_state
        if self._core is None:
            return "warn", f"{state}: no link (configure opens it)"
        err = self._core.take_implausible()
        if err is not None:
            self.get_logger().error(
                f"target state refused by the safety envelope ({err.reason}): {err.detail}; "
                "dropped as implausible, never published (logged once, counted)")
        s = self._core.status()
        if not self._active:
            level = "error" if not s.state_fresh else "warn"
            return level, f"{state}: null valves ({s.message})"
        return s.level.lower(), s.message

    def _health_values(self) -> Mapping[str, object]:
        values: dict[str, object] = {"lifecycle": self.lifecycle_state}
        if self._core is not None:
            values.update(diagnostic_values(self._core.status(), self._energy.gaps))
        return values

    def close(self) -> None:
        """Null valves, stop the UDP thread and close the socket (run_node calls it before
        destroy_node, also after SIGINT/SIGTERM when ROS is already down)."""
        self._stop_link()

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def diagnostic_values(s: BridgeStatus, energy_gaps: int = 0) -> Mapping[str, object]:
    """The /diagnostics KeyValues of the bridge (SI; "nan" stands for "not yet")."""

    def opt(x: float | None) -> float:
        return math.nan if x is None else float(x)

    out: dict[str, object] = {
        "mode": s.mode, "local": f"{s.local[0]}:{s.local[1]}", "peer": f"{s.peer[0]}:{s.peer[1]}",
        "state_fresh": s.state_fresh, "commands_fresh": s.commands_fresh,
        "state_age": opt(s.state_age), "command_age": opt(s.command_age),
        "target_status": -1 if s.target_status is None else int(s.target_status),
        "states_accepted": s.states_accepted, "commands_forwarded": s.commands_forwarded,
        "nulls_sent": s.nulls_sent, "held_for_stale_state": s.held_for_stale_state,
        "state_timeouts": s.state_timeouts, "command_timeouts": s.command_timeouts,
        "send_errors": s.send_errors, "resyncs": s.resyncs,
        "missed_commands": s.missed_commands, "valve_rate_limited": s.valve_rate_limited,
        "callback_errors": s.callback_errors,
        "round_trip": opt(s.last_round_trip), "energy_gaps": energy_gaps,
        "dropped": sum(s.drops.values()), "rejected": sum(s.rejected.values()),
    }
    out.update({f"dropped/{k}": v for k, v in s.drops.items()})
    out.update({f"rejected/{k}": v for k, v in s.rejected.items()})
    return out


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of `hardware_bridge` (`ros2 run hydroarm hardware_bridge`)."""
    return run_node(HardwareBridgeNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
