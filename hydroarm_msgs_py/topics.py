"""The topic contract: every topic's name, standard message type, QoS class, frame and units.

Only standard common_interfaces types are used, so bags open in `ros2 bag`, Foxglove and the
`mcap` readers without custom message packages. Names are relative ROS names, resolved in the
node's namespace: the nodes' default namespace is `/hydroarm` (so `ros2 run hydroarm planner`
uses `/hydroarm/joint_states`), and `--ros-args -r __ns:=/arm2` (or a launch file's namespace)
moves every topic and service. `/clock` and `/diagnostics` are global, as ROS tools expect.
`Topic.resolve(namespace)` gives the full name a node in that namespace uses (bags, probes).

Time-series topics carry a header stamp: the sim plant runs in lock-step with the control chain,
and each message of a step is stamped with that step's sim time (see docs/lockstep.md).

This module imports no ROS package; `hydroarm_msgs_py.qos` turns the QoS classes into rclpy
profiles and `hydroarm_msgs_py.convert` holds the typed message converters.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

DEFAULT_NAMESPACE = "/hydroarm"  # the nodes' namespace unless __ns says otherwise
DEFAULT_PREFIX = DEFAULT_NAMESPACE  # the former `prefix` parameter's name for it (bags use it)
BASE_FRAME = "base_link"
TOOL_FRAME = "tool0"

QosClass = Literal["reliable", "sensor", "latched"]


@dataclass(frozen=True)
class Topic:
    """One entry of the contract. `name` is relative (resolved in the node's namespace) unless it
    starts with '/'."""

    name: str
    msg_type: str  # ROS 2 type name, e.g. "sensor_msgs/msg/JointState"
    qos: QosClass
    units: str
    description: str

    def resolve(self, prefix: str = DEFAULT_NAMESPACE) -> str:
        """Full topic name in namespace `prefix` (global names are returned unchanged)."""
        if self.name.startswith("/"):
            return self.name
        return f"{prefix.rstrip('/')}/{self.name}" if prefix.strip("/") else f"/{self.name}"


TARGET_POINT = Topic(
    "target_point", "geometry_msgs/msg/PointStamped", "reliable", "m, frame base_link",
    "Target point x_t of eq 36, from target_generator.")
CMD_TWIST = Topic(
    "cmd_twist", "geometry_msgs/msg/TwistStamped", "reliable", "m/s, frame base_link",
    "Teleop endpoint velocity (MoveIt Servo convention); linear part used, angular ignored.")
CMD_VEL = Topic(
    "cmd_vel", "geometry_msgs/msg/Twist", "reliable", "m/s, base frame",
    "Teleop endpoint velocity as teleop_twist_keyboard sends it: Twist, or TwistStamped with "
    "stamped:=true (the planner follows the publishers' type; msg_type is the default).")
EE_VELOCITY_CMD = Topic(
    "ee_velocity_cmd", "geometry_msgs/msg/TwistStamped", "reliable", "m/s, frame base_link",
    "Desired endpoint velocity xdot (eq 37 or teleop), from planner.")
JOINT_STATES = Topic(
    "joint_states", "sensor_msgs/msg/JointState", "reliable", "rad, rad/s, N*m",
    "Measured joint positions, velocities and joint torques, from sim_plant or hardware_bridge.")
JOINT_SETPOINT = Topic(
    "joint_setpoint", "sensor_msgs/msg/JointState", "reliable", "rad, rad/s",
    "Joint position setpoints (integrated over one step) and velocities, from flow_optimizer.")
FLOW_ESTIMATE = Topic(
    "flow_estimate", "diagnostic_msgs/msg/DiagnosticArray", "reliable", "m^3/s, s (keys say)",
    "Per-joint flows, demand flow before/after correction, Q_f, Q_max, k_n, saturated, method, "
    "compute time, from flow_optimizer.")
STATUS = Topic(
    "status", "std_msgs/msg/Int8", "reliable", "status code (hydroarm_msgs_py.status)",
    "Compact flow_optimizer status a client can act on (MoveIt Servo style).")
VALVE_COMMAND = Topic(
    "valve_command", "sensor_msgs/msg/JointState", "reliable", "effort = valve opening in [-1, 1]",
    "Servo valve commands per joint in `effort`, from valve_controller (or a hardware PID).")
HPS_STATE = Topic(
    "hps_state", "diagnostic_msgs/msg/DiagnosticArray", "reliable", "Pa, m^3/s, J (keys say)",
    "Pump station: supply pressure, pump flow, relief flow, energy (eq 38), Q_max setting.")
# Plottable twins of flow_estimate and hps_state (PlotJuggler and Foxglove cannot plot the
# DiagnosticArray's value strings). Same stamps and numbers; the DiagnosticArrays stay for
# compatibility. Layouts: FLOW_VALUES_LAYOUT, HPS_VALUES_LAYOUT below.
JOINT_FLOWS = Topic(
    "joint_flows", "sensor_msgs/msg/JointState", "reliable",
    "velocity = commanded q_dot [rad/s], effort = flow [m^3/s]",
    "Per joint: the commanded joint velocity of the step and its cylinder flow (eq 19), from "
    "flow_optimizer (the joint_flow/<joint> values of flow_estimate).")
FLOW_VALUES = Topic(
    "flow_values", "std_msgs/msg/Float64MultiArray", "reliable", "s, m^3/s, 1 (layout says)",
    "The numbers of flow_estimate as one float64 array (FLOW_VALUES_LAYOUT), from "
    "flow_optimizer.")
HPS_VALUES = Topic(
    "hps_values", "std_msgs/msg/Float64MultiArray", "reliable", "s, Pa, m^3/s, J (layout says)",
    "The numbers of hps_state as one float64 array (HPS_VALUES_LAYOUT), from sim_plant or "
    "hardware_bridge.")
CHAMBER_PRESSURES = Topic(
    "chamber_pressures", "sensor_msgs/msg/JointState", "reliable", "effort = Pa",
    "Cylinder chamber pressures: names <joint>/a (rodless) and <joint>/b (rod side), in effort.")
TARGET_SCHEDULE = Topic(
    "target_schedule", "diagnostic_msgs/msg/DiagnosticArray", "latched", "s (keys say)",
    "When target_generator publishes target_point (sim/ROS time window), so the planner knows "
    "in lock-step which steps have a target and waits for it (docs/lockstep.md).")
# Not in ALL_TOPICS (not recorded: a few hundred poses per step, and reproducible from the
# target_generator's parameters in the bag's metadata): published only with preview_s > 0.
TARGET_PREVIEW = Topic(
    "target_preview", "nav_msgs/msg/Path", "reliable", "m, s (each pose's stamp)",
    "The target points of the next preview_s seconds, one pose per tick, from target_generator "
    "for flow_optimizer's preview method (issue 17, docs/preview.md).")
# Not in ALL_TOPICS either (a state said on change, so nothing in a run without teleop; the
# flow optimizer's input; the recorded ee_velocity_cmd and flow_estimate show its effect).
TELEOP_ACTIVE = Topic(
    "teleop_active", "std_msgs/msg/Bool", "latched", "-",
    "True from the planner's first teleop step until its acceleration ramp after teleop has "
    "ended, from planner (sent on change): flow_optimizer's teleop pump pace (issue 11).")
CLOCK = Topic("/clock", "rosgraph_msgs/msg/Clock", "reliable", "s",
              "Sim time, from sim_plant (use_sim_time).")
DIAGNOSTICS = Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "reliable", "-",
                    "Node health (every node).")

ALL_TOPICS: tuple[Topic, ...] = (
    TARGET_POINT, CMD_TWIST, CMD_VEL, EE_VELOCITY_CMD, JOINT_STATES, JOINT_SETPOINT,
    FLOW_ESTIMATE, STATUS, VALVE_COMMAND, HPS_STATE, CHAMBER_PRESSURES, TARGET_SCHEDULE, CLOCK,
    DIAGNOSTICS, JOINT_FLOWS, FLOW_VALUES, HPS_VALUES,
)

# Keys of the DiagnosticArray-based topics (one DiagnosticStatus each; values are repr(float)
# strings, booleans "true"/"false"). SI units unless the key says otherwise.
FLOW_ESTIMATE_KEYS = (
    "method",  # resolution method name
    "demand_flow_before",  # Q_d of eq 17 before eqs 20-21 (optimal: eq 14's) [m^3/s]
    "demand_flow_after",  # Q_kn of eq 22 [m^3/s]
    "q_f", "q_max", "q_leak",  # eq 20 threshold, pump maximum, leakage [m^3/s]
    "k_n",  # Resolution.flow_scale: eq 20 correction applied (1 when none); optimal: the QP's s
    "scale",  # achieved / commanded endpoint velocity
    "saturated",  # "true" when the demand before correction exceeded Q_max
    "compute_time",  # wall time of the resolution step [s]
    "manipulability",  # sqrt(det(J J^T)) [m^3]
    "fallback",  # "true" when the method fell back for this step
)  # followed by one "joint_flow/<joint name>" key per joint [m^3/s]
HPS_STATE_KEYS = (
    "supply_pressure",  # pump outlet pressure [Pa]
    "pressure_setpoint",  # [Pa]
    "pump_flow",  # pump outlet flow (flow meter) [m^3/s]
    "relief_flow",  # flow through the relief valve [m^3/s]
    "energy",  # E_c = integral of p Q dt at the pump outlet (eq 38) [J]
    "q_max",  # current maximum pump flow setting [m^3/s]
)

# Layouts of the std_msgs/Float64MultiArray topics: data[i] is the value named LAYOUT[i]. The
# message says so itself: one MultiArrayDimension whose label is the names joined by ","
# (size = stride = len(LAYOUT), data_offset 0), so a reader finds a value by name and a later
# layout can append names without breaking old readers. "stamp_sec" and "stamp_nanosec" are the
# header stamp of the DiagnosticArray twin (builtin_interfaces/Time, both exact in float64, so
# stamps match other topics' exactly); booleans are 1.0 / 0.0; the rest as in the *_KEYS above.
STAMP_VALUES = ("stamp_sec", "stamp_nanosec")
FLOW_VALUES_LAYOUT = (
    *STAMP_VALUES, "demand_flow_before", "demand_flow_after", "q_f", "q_max", "q_leak", "k_n",
    "scale", "saturated", "compute_time", "manipulability", "fallback",
)
HPS_VALUES_LAYOUT = (*STAMP_VALUES, *HPS_STATE_KEYS)
LAYOUT_SEPARATOR = ","

TARGET_SCHEDULE_KEYS = (
    "start_time",  # first stamp that has a target point [s]
    "end_time",  # last stamp that has a target point [s] ("inf": no end)
)

# Services (relative names, resolved in the node's namespace like the topics).
PAUSE_SERVICE = "pause"  # std_srvs/srv/SetBool on flow_optimizer: true holds the arm still
