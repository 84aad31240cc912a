"""sim_plant node: the simulated hydraulic arm (hydroarm_sim.plant) on the topic contract.

Subscribes valve_command; publishes /clock, joint_states, hps_state and chamber_pressures, all
stamped with the plant's sim time. In lock-step (default) the plant owns time and steps only when
the valve command of the current step arrives (hydroarm_sim.lockstep, docs/lockstep.md), so runs
are deterministic and faster than real time; `real_time_factor` > 0 paces it to a multiple of
real time (1: real time, for teleop and watching). `lockstep:=false` free-runs on a wall timer
at the control rate with the newest command instead.

    ros2 run hydroarm sim_plant --ros-args -p use_sim_time:=true
    ros2 run hydroarm sim_plant --ros-args -p duration_s:=40.5 -p wait_for_subscribers:=4

`duration_s` > 0 makes it exit cleanly (code 0) after that sim time; `wait_for_subscribers`
(N, or true = 4: the three chain nodes and a recorder) holds step 0 until N subscriptions match
joint_states, so a recorder started first misses nothing.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from hydroarm_base.errors import HydroarmError, InputRejected
from hydroarm_base.units import LPM, MPA
from hydroarm_control.model import HydroarmConfig, load_config
from hydroarm_control.nodes.common import (
    Health,
    ParameterError,
    declare_parameters,
    in_default_namespace,
    log_events,
    receive,
    run_node,
    steady_now,
    steady_timer,
)
from hydroarm_control.nodes.parameters import ParamSpec, node_specs
from hydroarm_msgs_py import qos, topics
from hydroarm_msgs_py.convert import ValveCommand, clock_msg, seconds_to_ns
from hydroarm_sim.lockstep import LockstepSettings, PlantStepper, StepOutputs
from hydroarm_sim.pacing import RealTimePacer

NOBODY_STEPPING_S = 3.0  # [s] wall time waiting for the chain's first command before saying so
NOBODY_STEPPING_REPEAT_S = 30.0  # [s] and again this often while nobody answers


def parameter_specs(cfg: HydroarmConfig | None = None) -> list[ParamSpec]:
    """The node's parameters (config/parameters.yaml, `sim_plant`), defaults from `cfg`
    (default: the shipped config/hydroarm.yaml)."""
    return node_specs("sim_plant", cfg if cfg is not None else load_config())


class SimPlantNode(Node):
    finished = False
    exit_code = 0

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("sim_plant", **in_default_namespace(node_kwargs))
        cfg = load_config()
        p = declare_parameters(self, parameter_specs(cfg))
        from hydroarm_sim.plant import HydraulicArmPlant

        try:
            self.plant = HydraulicArmPlant.from_config(p["sim_config"] or None)
            self.plant.set_supply(q_max=p["q_max_lpm"] * LPM,
                                  pressure=p["supply_pressure_mpa"] * MPA)
        except HydroarmError as err:
            raise ParameterError(self.get_name(), "q_max_lpm/supply_pressure_mpa/sim_config",
                                 (p["q_max_lpm"], p["supply_pressure_mpa"], p["sim_config"]),
                                 str(err)) from None
        model = self.plant.model
        self.names = model.joint_names
        q0 = [math.radians(v) for v in p["start_joints_deg"]]
        if not model.within_limits(q0):
            raise ParameterError(self.get_name(), "start_joints_deg", p["start_joints_deg"],
                                 "joint positions inside the joint limits "
                                 f"{[round(math.degrees(v), 3) for v in model.lower]} .. "
                                 f"{[round(math.degrees(v), 3) for v in model.upper]} deg")
        self.period = p["control_period_s"]
        duration = p["duration_s"]
        self.stepper = PlantStepper(
            self.plant, self.names,
            LockstepSettings(seconds_to_ns(self.period),
                             seconds_to_ns(duration) if duration > 0.0 else None,
                             max_resends=p["max_resends"],
                             command_timeout_ns=seconds_to_ns(p["command_timeout_s"]),
                             valve_rate=cfg.safety.valve_rate),
            q0, pressure_setpoint=self.plant.pressure_setpoint, q_max=self.plant.q_max)
        self.lockstep: bool = p["lockstep"]
        self.rtf: float = p["real_time_factor"]
        self.pacer = RealTimePacer(self.rtf)
        self.need_subscribers: int = p["wait_for_subscribers"]
        self.clock_pub = self.create_publisher(Clock, topics.CLOCK.name, qos.profile(topics.CLOCK))
        self.js_pub = self.create_publisher(JointState, topics.JOINT_STATES.name,
                                            qos.profile(topics.JOINT_STATES))
        self.hps_pub = self.create_publisher(DiagnosticArray, topics.HPS_STATE.name,
                                             qos.profile(topics.HPS_STATE))
        self.hps_values_pub = self.create_publisher(  # plottable twin of hps_state
            Float64MultiArray, topics.HPS_VALUES.name, qos.profile(topics.HPS_VALUES))
        self.chamber_pub = self.create_publisher(
            JointState, topics.CHAMBER_PRESSURES.name,
            qos.profile(topics.CHAMBER_PRESSURES))
        self.valve_sub = self.create_subscription(JointState, topics.VALVE_COMMAND.name,
                                                  self.on_valve_command,
                                                  qos.profile(topics.VALVE_COMMAND))
        self._next_nobody_warning = NOBODY_STEPPING_S
        self.started = False
        self.wall_start = 0.0
        self.sim_start_ns = 0
        self.start_timer = steady_timer(self, 0.02, self.on_start_check)
        self.timeout_timer = steady_timer(self, p["step_timeout_s"], self.on_step_timeout)
        self.timeout_timer.cancel()
        self.run_timer = None
        if not self.lockstep:
            self.run_timer = steady_timer(self, self.period, self.on_free_run_tick)
            self.run_timer.cancel()
        self.health = Health(self, self.health_values, self.health_level)
        mode = "lock-step" if self.lockstep else "free-run"
        end = f"{duration} s" if duration > 0.0 else "forever"
        self.get_logger().info(
            f"sim_plant up: {mode}, T {self.period} s, Q_max {p['q_max_lpm']} L/min, "
            f"{p['supply_pressure_mpa']} MPa, run {end}; waiting for "
            f"{self.need_subscribers} joint_states subscribers")

    # ---- start-up -------------------------------------------------------------------------

    def on_start_check(self) -> None:
        if self.started:
            return
        if self.js_pub.get_subscription_count() < self.need_subscribers:
            return
        self.started = True
        self.start_timer.cancel()
        self.wall_start = steady_now()
        self.get_logger().info("stepping")
        self.publish_step(self.stepper.current)
        if self.lockstep:
            self.timeout_timer.reset()
        elif self.run_timer is not None:
            self.run_timer.reset()

    # ---- lock-step ------------------------------------------------------------------------

    def reject(self, topic: str, err: InputRejected) -> None:
        self.stepper.counters.reject(topic, err.reason)

    def on_valve_command(self, msg: JointState) -> None:
        command = receive(self.reject, "valve_command", ValveCommand.from_msg, msg, self.names)
        if command is None:
            return
        if not self.started:
            return
        if not self.lockstep:
            self.stepper.offer(command)
            return
        first = not self.stepper.chain_seen
        outcome = self.stepper.on_command(command)
        if self.stepper.events:  # the input check's one line (valve_rate_limited)
            log_events(self, self.stepper.events, warn=True)
        if first and self.stepper.chain_seen:
            self.get_logger().info(
                f"the chain answered after {steady_now() - self.wall_start:.1f} s: stepping"
                + (f" at {self.rtf:g}x real time from now" if self.rtf > 0.0 else ""))
        if outcome == "stepped":
            self.pace()
            self.publish_step(self.stepper.current)
            self.timeout_timer.reset()
        elif outcome == "finished":
            self.finish()

    def on_step_timeout(self) -> None:
        if not self.started or self.finished:
            return
        outcome = self.stepper.on_timeout()
        log_events(self, self.stepper.events, warn=True)
        if outcome == "waiting_for_chain":
            self.warn_nobody_stepping()
        if outcome == "finished":
            self.finish()
            return
        self.publish_step(self.stepper.current)  # a re-send, or the step after a null step
        self.timeout_timer.reset()

    def warn_nobody_stepping(self) -> None:
        """Lock-step before the first valve command: the plant does not move until the chain
        answers; say why it might not (once after a few seconds, then every 30 s)."""
        waited = steady_now() - self.wall_start
        if waited < self._next_nobody_warning:
            return
        self._next_nobody_warning = waited + NOBODY_STEPPING_REPEAT_S
        topic = self.valve_sub.topic_name
        n = self.count_publishers(topic)
        if n == 0:
            why = (f"nothing publishes {topic}: start valve_controller (and the chain) in this "
                   f"namespace ({self.get_namespace()}) and ROS_DOMAIN_ID, with "
                   "use_sim_time:=true")
        else:
            why = (f"{topic} has {n} publisher(s) but none answered step 0: the chain is still "
                   "starting, or runs without use_sim_time:=true (this plant's /clock is its "
                   "time; on the wall clock it rejects the plant's stamps)")
        self.get_logger().warning(
            f"nobody is stepping the plant: no valve command for t = 0 after {waited:.0f} s, "
            f"sim time stays at 0 ({why}); re-sending step 0 until then")

    def pace(self) -> None:
        """real_time_factor > 0: wait until the next step is due (hydroarm_sim.pacing; a stall
        re-anchors the schedule instead of racing to catch up)."""
        delay = self.pacer.delay(self.stepper.stamp_ns * 1e-9, steady_now())
        if delay > 0.0:
            time.sleep(delay)

    # ---- free-run -------------------------------------------------------------------------

    def on_free_run_tick(self) -> None:
        if not self.stepper.tick():
            self.finish()
            return
        self.publish_step(self.stepper.current)

    # ---- helpers --------------------------------------------------------------------------

    def publish_step(self, out: StepOutputs) -> None:
        self.clock_pub.publish(clock_msg(out.stamp_ns))
        self.js_pub.publish(out.joint_state.to_msg())
        self.hps_pub.publish(out.hps.to_msg())
        self.hps_values_pub.publish(out.hps.to_values_msg())
        self.chamber_pub.publish(out.chambers.to_msg())

    def finish(self) -> None:
        if self.finished:
            return
        self.finished = True
        self.timeout_timer.cancel()
        if self.run_timer is not None:
            self.run_timer.cancel()
        c = self.stepper.counters
        wall = steady_now() - self.wall_start
        sim = self.stepper.stamp_ns * 1e-9
        self.get_logger().info(
            f"finished at t = {sim:.3f} s sim after {wall:.1f} s wall "
            f"({sim / wall if wall > 0 else 0.0:.1f}x real time); steps {c['steps']}, "
            f"re-sends {c['resends']}, timeouts {c['timeouts']}, rejected {c['rejected']}")
        self.health.publish()

    def close(self) -> None:
        """Before the node goes (run_node calls this): let every subscriber acknowledge what was
        published, so a recorder or a lagging node gets the last steps too."""
        from rclpy.duration import Duration

        if not self.context.ok():
            return
        # At the end of the run wait up to 2 s in all; stopped by a signal, the subscribers
        # are stopping too: 0.5 s, so a launcher's SIGTERM timeout is never reached.
        budget = 2.0 if self.finished else 0.5
        deadline = steady_now() + budget
        for pub in (self.clock_pub, self.js_pub, self.hps_pub, self.chamber_pub,
                    self.hps_values_pub):
            left = max(0.0, deadline - steady_now())
            if not pub.wait_for_all_acked(Duration(seconds=left)) and self.finished:
                self.get_logger().warning(f"{pub.topic_name}: not every subscriber acknowledged "
                                          f"the last messages within {budget:g} s")

    def health_values(self) -> dict[str, object]:
        values: dict[str, object] = dict(self.stepper.counters.snapshot())
        values["sim_time"] = self.stepper.stamp_ns * 1e-9
        values["mode"] = "lockstep" if self.lockstep else "free_run"
        values["pace_re_anchors"] = self.pacer.re_anchors
        values["faults"] = ",".join(self.stepper.current.faults)
        values["plant_rejected_commands"] = getattr(self.plant, "rejected_commands", 0)
        return values

    def health_level(self) -> tuple[str, str]:
        c = self.stepper.counters
        if not self.started:
            return "ok", f"waiting for {self.need_subscribers} joint_states subscribers"
        if not self.stepper.chain_seen:
            return "warn", ("waiting for the first valve command: nobody is stepping the plant "
                            "(valve_controller and the chain running, with use_sim_time:=true?)")
        if c["timeouts"] or c["rejected"]:
            return "warn", f"{c['timeouts']} step timeouts, {c['rejected']} commands rejected"
        return "ok", f"t = {self.stepper.stamp_ns * 1e-9:.2f} s"


def main(args: Sequence[str] | None = None) -> int:
    return run_node(SimPlantNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
