"""Load and validate `config/hydroarm.yaml` once into frozen, typed, SI objects.

The YAML keeps the paper's units (mm, degrees, cm, cm^2, cm^3/deg, L/min, MPa) with the unit in
every key name; everything here is SI (m, rad, m^2, m^3/rad, m^3/s, Pa). A missing key, a wrong
type or an out-of-range value raises `ConfigError` naming the dotted key, the value and what was
expected.

`Section` is the small reader every other config file of hydroarm (simulator, nodes, bridge,
experiments) uses too, so all of them fail the same clear way.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal, TypeVar, cast

import yaml

from hydroarm_base.units import CM, CM2, CM3_PER_DEG, LPM, MPA
from hydroarm_control.model.circle import CircleTarget
from hydroarm_control.model.errors import ConfigError

N_JOINTS = 7

_MISSING = object()
_S = TypeVar("_S", bound=str)


class Section:
    """Typed, validating access to one mapping of a YAML file; errors carry the dotted key."""

    def __init__(self, data: object, path: str = "", source: str = "") -> None:
        if not isinstance(data, Mapping):
            raise ConfigError(path or "<root>", data, "a mapping", source)
        self.data: Mapping[str, Any] = data
        self.path = path
        self.source = source

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def error(self, name: str, value: object, expected: str) -> ConfigError:
        return ConfigError(self.key(name), value, expected, self.source)

    def raw(self, name: str, default: object = _MISSING) -> Any:
        if name in self.data:
            return self.data[name]
        if default is _MISSING:
            raise self.error(name, "<missing>", "a value (key is required)")
        return default

    def has(self, name: str) -> bool:
        return name in self.data

    def section(self, name: str, default: object = _MISSING) -> Section:
        value = self.raw(name, default)
        return Section(value, self.key(name), self.source)

    def sections(self, name: str, length: int | None = None) -> list[Section]:
        items = self.sequence(name, length)
        return [Section(v, f"{self.key(name)}[{i}]", self.source) for i, v in enumerate(items)]

    def sequence(self, name: str, length: int | None = None) -> list[Any]:
        value = self.raw(name)
        if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
            raise self.error(name, value, "a list")
        if length is not None and len(value) != length:
            raise self.error(name, value, f"a list of {length} items")
        return list(value)

    def number(
        self,
        name: str,
        default: object = _MISSING,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        hi_open: bool = False,
    ) -> float:
        value = self.raw(name, default)
        return _check_number(value, lo, hi, lo_open, hi_open,
                             lambda exp: self.error(name, value, exp))

    def numbers(
        self,
        name: str,
        length: int | None = None,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
    ) -> tuple[float, ...]:
        values = self.sequence(name, length)
        out = []
        for v in values:
            out.append(
                _check_number(v, lo, hi, lo_open, False,
                              lambda exp, v=v: self.error(name, values, exp))
            )
        return tuple(out)

    def integer(self, name: str, default: object = _MISSING, *, lo: int | None = None,
                hi: int | None = None) -> int:
        value = self.raw(name, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(name, value, "an integer")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise self.error(name, value, f"an integer in [{lo}, {hi}]")
        return value

    def string(self, name: str, default: object = _MISSING,
               choices: Sequence[str] | None = None) -> str:
        value = self.raw(name, default)
        if not isinstance(value, str) or not value:
            raise self.error(name, value, "a non-empty string")
        if choices is not None and value not in choices:
            raise self.error(name, value, f"one of {', '.join(choices)}")
        return value

    def choice(self, name: str, choices: tuple[_S, ...], default: object = _MISSING) -> _S:
        """`string` restricted to `choices`, typed as their Literal type where the caller's
        annotation says so (e.g. a `Literal["valve", "setpoint"]` field)."""
        return cast(_S, self.string(name, default, choices))

    def boolean(self, name: str, default: object = _MISSING) -> bool:
        value = self.raw(name, default)
        if not isinstance(value, bool):
            raise self.error(name, value, "true or false")
        return value


def _check_number(value: object, lo: float | None, hi: float | None, lo_open: bool, hi_open: bool,
                  err: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise err("a number")
    x = float(value)
    if not math.isfinite(x):
        raise err("a finite number")
    if lo is not None and (x < lo or (lo_open and x == lo)):
        raise err(f"a number {'>' if lo_open else '>='} {lo}"
                  + (f" and <= {hi}" if hi is not None else ""))
    if hi is not None and (x > hi or (hi_open and x == hi)):
        raise err(f"a number {'<' if hi_open else '<='} {hi}"
                  + (f" and >= {lo}" if lo is not None else ""))
    return x


def read_yaml(path: str | os.PathLike[str]) -> Section:
    """Read a YAML file into a root `Section`; unreadable or non-YAML files raise ConfigError."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError("<file>", str(p), f"a readable YAML file ({err.strerror})") from err
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ConfigError("<file>", str(p), f"valid YAML ({err})") from err
    return Section(data, "", str(p))


def config_dir() -> Path:
    """Directory holding the shipped config files.

    `HYDROARM_CONFIG_DIR` wins; then the source tree (editable and `colcon --symlink-install`
    installs); then `share/hydroarm/config` of an installed package found through the ament index.
    """
    env = os.environ.get("HYDROARM_CONFIG_DIR")
    if env:
        return Path(env)
    here = Path(__file__).resolve().parents[2] / "config"
    if (here / "hydroarm.yaml").is_file():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory

        share = Path(get_package_share_directory("hydroarm")) / "config"
        if (share / "hydroarm.yaml").is_file():
            return share
    except (ImportError, LookupError, ValueError):
        pass
    raise ConfigError("<file>", str(here / "hydroarm.yaml"),
                      "the shipped config (set HYDROARM_CONFIG_DIR to the config directory)")


def default_config_path() -> Path:
    return config_dir() / "hydroarm.yaml"


# --------------------------------------------------------------------------------------------
# Typed records (SI)


@dataclass(frozen=True)
class JointConfig:
    """One row of Table 1, in SI. theta = q + theta_offset (standard DH, eqs 1-2)."""

    name: str
    label: str
    theta_offset: float  # [rad]
    d: float  # [m]
    a: float  # [m]
    alpha: float  # [rad]
    lower: float  # [rad]
    upper: float  # [rad]
    velocity_limit: float  # [rad/s] (assumed, not in the paper)
    acceleration_limit: float = math.inf  # [rad/s^2] (assumed, not in the paper)


CylinderKind = Literal["swing", "linear"]


@dataclass(frozen=True)
class CylinderConfig:
    """One row of Table 2 in SI.

    Linear (eqs 4-7): `b`, `c` [m], `phi` [rad]; `area_extend` = A_i1 (rodless), `area_retract` =
    A_i2 (rod side) [m^2]. Swing (eqs 8-9): f_i = 1 and both areas are the displacement [m^3/rad].
    """

    joint: str
    kind: CylinderKind
    area_extend: float
    area_retract: float
    b: float = 0.0
    c: float = 0.0
    phi: float = 0.0


@dataclass(frozen=True)
class PidGains:
    """Table 3 gains in the config's units (`PidConfig.units`)."""

    joint: str
    p: float
    i: float
    d: float
    source: str
    ff_flow: float = 0.0  # [m^3/s] valve flow at full command the feed-forward assumes (0: off)
    schedule_floor: float = 0.0  # [-] gain schedule floor (valve_control.schedule; 0: off)
    schedule_dead_volume: float = 0.0  # [m^3] rod-side dead volume the schedule assumes


@dataclass(frozen=True)
class PidConfig:
    units: str
    gains: tuple[PidGains, ...]
    feedforward_gain: float = 1.0  # [-] scale of the velocity feed-forward
    integral_limit: float = 0.5  # [-] largest |I term| as a valve command (anti-windup)


@dataclass(frozen=True)
class HydraulicsConfig:
    """Pump station settings (Section 4) in SI."""

    supply_pressure: float  # [Pa]
    q_max: float  # [m^3/s] maximum pump flow
    q_f: float  # [m^3/s] flow threshold of eq 20
    q_leak: float  # [m^3/s] Q_l of eq 17


@dataclass(frozen=True)
class ResolutionConfig:
    method: str
    k: float  # eq 30 [rad/m^3]
    k_m: float  # eq 34 [rad^2/s]
    manipulability_threshold: float  # [m^3]
    max_damping: float  # [m]
    idle_speed: float  # [m/s]
    near_limit_fraction: float = 0.1  # Resolution.near_limit band, fraction of each joint's range
    limit_handling: bool = True  # saturation in the null space after every method (issue 11)
    limit_margin: float = 0.0  # position limits are kept this far inside Table 1's [rad]
    valve_flow_fraction: float = 0.0  # joint flow <= this x its valve's full-command flow
    teleop_pump_pace: bool = False  # teleop: q_dot scaled to the pump's flow (eq 20, issue 11)


CircleConfig = CircleTarget  # the eq 36 circle has one record (hydroarm_control.model.circle)


@dataclass(frozen=True)
class PlannerConfig:
    control_period: float  # [s]
    k_v: float  # [1/s]
    max_speed: float  # [m/s]
    circle: CircleTarget  # eq 36
    start_joints: tuple[float, ...]  # [rad]
    max_acceleration: float  # endpoint limit of teleop ramps and the blend back [m/s^2]


@dataclass(frozen=True)
class DynamicsConfig:
    """ASSUMED mass model (not in the paper): uniform rods joint to joint plus a tool payload."""

    link_masses: tuple[float, ...]  # [kg]
    link_radius: float  # [m]
    payload: float  # [kg]


@dataclass(frozen=True)
class SafetyConfig:
    """The safety envelope before the valves (`safety:`, issue 12, docs/nodes.md), SI."""

    state_position_margin: float  # [rad] joint states beyond the limits +- this: implausible
    state_velocity_scale: float  # [-] |q_dot| beyond this x velocity limit: implausible
    state_jump_margin: float  # [rad] slack of the step-to-step position jump check
    setpoint_position_margin: float  # [rad] setpoints beyond the limits +- this: rejected
    setpoint_velocity_scale: float  # [-] |q_dot_set| beyond this x velocity limit: rejected
    setpoint_rate_scale: float  # [-] |dq_set|/dt beyond this x velocity limit: rejected
    setpoint_rate_margin: float  # [rad] slack of the setpoint rate check per step
    valve_rate: float  # [1/s] largest |du|/dt of a valve command


@dataclass(frozen=True)
class QPSolverChoice:
    """A qpsolvers backend the `optimal` method accepts, with the settings it was checked with."""

    iteration_limit: str  # the backend's keyword for the iteration cap (optimal.max_iterations)
    options: Mapping[str, float]  # further keywords passed to qpsolvers.solve_problem


# The QP backends `optimal.solver` may name (docs/optimal.md, "Solver choice": only DAQP solved
# every QP of the circle tasks). The split Hessian is only semi-definite (rank n), so DAQP's
# automatic proximal regularisation is on (eps_prox < 0); primal_tol is tight so the flow row
# and the boxes hold to ~1e-10 and the equality rows (always active) to round-off.
OPTIMAL_SOLVERS: Mapping[str, QPSolverChoice] = MappingProxyType({
    "daqp": QPSolverChoice("iter_limit", MappingProxyType({"eps_prox": -1.0,
                                                           "primal_tol": 1e-10})),
})


@dataclass(frozen=True)
class OptimalConfig:
    """The `optimal` method's QP (issue 7, docs/optimal.md) in SI."""

    scale_weight: float  # W: weight of -s, dominant so the task scale is maximised first [1]
    smoothness_weight: float  # rho of (rho/2)||q_dot - q_dot_prev||^2 [s^2/rad^2]
    flow_reference: float  # Q_ref dividing the eq 19 flow in the objective [m^3/s]
    joint_limit_margin: float  # joint position limits shrunk by this on each side [rad]
    limit_deceleration: float  # joints brake before a limit at this deceleration [rad/s^2]
    time_budget: float  # a solve using more CPU falls back to the paper's method [s]; 0: off
    solver: str  # qpsolvers backend name, one of OPTIMAL_SOLVERS
    max_iterations: int  # solver iteration cap (a cap hit counts as a failure -> fallback)
    # rho holds at this turning rate of the endpoint velocity and falls as 1/rate^2 above it
    # (resolution.optimal.turn_scaled_smoothness) [rad/s]; 0: rho is constant
    smoothness_turn_rate: float = 0.0
    # the flow cap counts the leakage: sum Q_i + Q_l <= Q_f (issue 7's form); False: eq 23's
    # sum Q_i <= Q_f, the budget of the paper's methods
    cap_includes_leakage: bool = True


@dataclass(frozen=True)
class PreviewConfig:
    """The `preview` method's receding-horizon QP (issue 17, docs/preview.md) in SI."""

    knots: int  # H intervals after the first control step
    knot_spacing: float  # h between knots [s]; the horizon is dt + H h
    smoothness_weight: float  # rho of (rho/2)||q_dot_0 - q_dot_prev||^2 [s^2/rad^2]
    terminal_weight: float  # extra weight of the last interval's flow [1]
    path_weight: float  # mu on the path slack [1/m^2]
    trust_region: float  # |dq| per knot per SQP step [rad]
    step_weight: float  # proximal weight on dq [1/rad^2]
    sqp_iterations: int  # QPs per control step (1: real-time iteration)
    solver: str  # qpsolvers backend
    solver_tolerance: float = 1.0e-6  # the backend's eps_abs = eps_rel
    acceleration_limit: float = 0.0  # on the plan's joint accelerations [rad/s^2] (0: off)
    step_acceleration: float = 0.0  # soft limit on the step now's [rad/s^2] (0: off)
    acceleration_penalty: float = 100.0  # exact penalty on its excess [s/rad]


@dataclass(frozen=True)
class HydroarmConfig:
    """Everything in `config/hydroarm.yaml`, validated and in SI."""

    base_frame: str
    tool_frame: str
    joints: tuple[JointConfig, ...]
    cylinders: tuple[CylinderConfig, ...]
    pid: PidConfig
    hydraulics: HydraulicsConfig
    resolution: ResolutionConfig
    planner: PlannerConfig
    dynamics: DynamicsConfig
    optimal: OptimalConfig
    safety: SafetyConfig
    source: str = field(default="", compare=False)
    preview: PreviewConfig | None = None  # None: resolution.preview's built-in defaults

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def lower_limits(self) -> tuple[float, ...]:
        return tuple(j.lower for j in self.joints)

    @property
    def upper_limits(self) -> tuple[float, ...]:
        return tuple(j.upper for j in self.joints)

    def with_hydraulics(self, **changes: float) -> HydroarmConfig:
        """A copy with some supply settings changed (as the rig does between experiments)."""
        return replace(self, hydraulics=replace(self.hydraulics, **changes))

    def with_resolution(self, **changes: Any) -> HydroarmConfig:
        return replace(self, resolution=replace(self.resolution, **changes))


# --------------------------------------------------------------------------------------------
# Parsing


def load_config(path: str | os.PathLike[str] | None = None) -> HydroarmConfig:
    """Load `config/hydroarm.yaml` (or `path`) and validate every value."""
    root = read_yaml(path if path is not None else default_config_path())
    return parse_config(root)


def parse_config(root: Section) -> HydroarmConfig:
    version = root.integer("schema_version")
    if version != 1:
        raise root.error("schema_version", version, "1")
    arm = root.section("arm")
    joints = _parse_joints(arm)
    names = [j.name for j in joints]
    cylinders = _parse_cylinders(root, names)
    return HydroarmConfig(
        base_frame=arm.string("base_frame"),
        tool_frame=arm.string("tool_frame"),
        joints=joints,
        cylinders=cylinders,
        pid=_parse_pid(root.section("pid"), names),
        hydraulics=_parse_hydraulics(root.section("hydraulics")),
        resolution=_parse_resolution(root.section("resolution")),
        planner=_parse_planner(root.section("planner")),
        dynamics=_parse_dynamics(root.section("dynamics_assumed")),
        optimal=_parse_optimal(root.section("optimal")),
        safety=_parse_safety(root.section("safety")),
        source=root.source,
        preview=_parse_preview(root.section("preview")) if root.has("preview") else None,
    )


def _parse_joints(arm: Section) -> tuple[JointConfig, ...]:
    rows = arm.sections("joints", N_JOINTS)
    vlims = arm.numbers("velocity_limits_deg_s", N_JOINTS, lo=0.0, lo_open=True)
    # Joint acceleration limits (issue 11): every resolution method holds them, and position
    # limits are approached so that each joint can brake within them.
    alims = arm.numbers("acceleration_limits_deg_s2", N_JOINTS, lo=0.0, lo_open=True)
    if not all(math.isfinite(a) for a in alims):
        raise arm.error("acceleration_limits_deg_s2", list(alims), "finite numbers > 0")
    joints = []
    for row, vlim, alim in zip(rows, vlims, alims, strict=True):
        lo, hi = row.numbers("limits_deg", 2, lo=-360.0, hi=360.0)
        if not lo < hi:
            raise row.error("limits_deg", [lo, hi], "[lower, upper] with lower < upper")
        joints.append(
            JointConfig(
                name=row.string("name"),
                label=row.string("label"),
                theta_offset=math.radians(row.number("theta_offset_deg", lo=-360.0, hi=360.0)),
                d=row.number("d_mm") * 1e-3,
                a=row.number("a_mm") * 1e-3,
                alpha=math.radians(row.number("alpha_deg", lo=-360.0, hi=360.0)),
                lower=math.radians(lo),
                upper=math.radians(hi),
                velocity_limit=math.radians(vlim),
                acceleration_limit=math.radians(alim),
            )
        )
    names = [j.name for j in joints]
    if len(set(names)) != len(names):
        raise arm.error("joints", names, "unique joint names")
    return tuple(joints)


def _parse_cylinders(root: Section, names: list[str]) -> tuple[CylinderConfig, ...]:
    rows = root.sections("cylinders", N_JOINTS)
    out = []
    for name, row in zip(names, rows, strict=True):
        joint = row.string("joint")
        if joint != name:
            raise row.error("joint", joint, f"{name} (cylinders are listed in joint order)")
        kind = row.string("kind", choices=("swing", "linear"))
        if kind == "swing":
            disp = row.number("displacement_cm3_per_deg", lo=0.0, lo_open=True) * CM3_PER_DEG
            out.append(CylinderConfig(joint, "swing", disp, disp))
            continue
        b = row.number("b_cm", lo=0.0, lo_open=True) * CM
        c = row.number("c_cm", lo=0.0, lo_open=True) * CM
        a1 = row.number("area_rodless_cm2", lo=0.0, lo_open=True) * CM2
        a2 = row.number("area_rod_cm2", lo=0.0, lo_open=True) * CM2
        if not a2 < a1:
            raise row.error("area_rod_cm2", a2 / CM2, f"less than area_rodless_cm2 ({a1 / CM2})")
        phi = math.radians(row.number("phi_deg", lo=-360.0, hi=360.0))
        out.append(CylinderConfig(joint, "linear", a1, a2, b=b, c=c, phi=phi))
    return tuple(out)


def _parse_pid(sec: Section, names: list[str]) -> PidConfig:
    units = sec.string("units", choices=("percent_per_degree", "per_radian"))
    rows = sec.sections("gains", N_JOINTS)
    gains = []
    for name, row in zip(names, rows, strict=True):
        joint = row.string("joint")
        if joint != name:
            raise row.error("joint", joint, f"{name} (gains are listed in joint order)")
        gains.append(
            PidGains(
                joint=joint,
                p=row.number("p", lo=0.0),
                i=row.number("i", lo=0.0),
                d=row.number("d", lo=0.0),
                source=row.string("source", choices=("table3", "assumed")),
                ff_flow=row.number("ff_flow_lpm", 0.0, lo=0.0) * LPM,
                schedule_floor=row.number("schedule_floor", 0.0, lo=0.0, hi=10.0),
                schedule_dead_volume=row.number("schedule_dead_volume_cm3", 0.0, lo=0.0,
                                                hi=1.0e5) * 1e-6,
            )
        )
    return PidConfig(units=units, gains=tuple(gains),
                     feedforward_gain=sec.number("feedforward_gain", 1.0, lo=0.0, hi=2.0),
                     integral_limit=sec.number("integral_limit", 0.5, lo=0.0, hi=1.0))


def flow_threshold_problem(q_f_lpm: float, q_leak_lpm: float, q_max_lpm: float) -> str | None:
    """What eq 20's threshold must satisfy, or None when it does: Q_f + Q_l <= Q_max [L/min].

    The one check of the supply flows, for hydroarm.yaml and flow_optimizer's parameters alike
    (the flow cap cannot promise a demand the pump cannot deliver)."""
    if q_f_lpm + q_leak_lpm > q_max_lpm:
        return f"q_f_lpm + q_leak_lpm <= q_max_lpm ({q_max_lpm})"
    return None


def _parse_hydraulics(sec: Section) -> HydraulicsConfig:
    q_max = sec.number("q_max_lpm", lo=0.0, lo_open=True)
    q_f = sec.number("q_f_lpm", lo=0.0, lo_open=True)
    q_l = sec.number("q_leak_lpm", lo=0.0)
    problem = flow_threshold_problem(q_f, q_l, q_max)
    if problem is not None:
        raise sec.error("q_f_lpm", q_f, problem)
    return HydraulicsConfig(
        supply_pressure=sec.number("supply_pressure_mpa", lo=0.0, lo_open=True, hi=35.0) * MPA,
        q_max=q_max * LPM,
        q_f=q_f * LPM,
        q_leak=q_l * LPM,
    )


def _parse_resolution(sec: Section) -> ResolutionConfig:
    return ResolutionConfig(
        method=sec.string("method"),
        k=sec.number("k", hi=0.0),
        k_m=sec.number("k_m", lo=0.0),
        manipulability_threshold=sec.number("manipulability_threshold", lo=0.0),
        max_damping=sec.number("max_damping", lo=0.0),
        idle_speed=sec.number("idle_speed", lo=0.0),
        near_limit_fraction=sec.number("near_limit_fraction", 0.1, lo=0.0, hi=0.5),
        limit_handling=sec.boolean("limit_handling", True),
        limit_margin=math.radians(sec.number("limit_margin_deg", 0.5, lo=0.0, hi=10.0)),
        valve_flow_fraction=sec.number("valve_flow_fraction", 0.0, lo=0.0, hi=2.0),
        teleop_pump_pace=sec.boolean("teleop_pump_pace", False),
    )


def _parse_planner(sec: Section) -> PlannerConfig:
    circle = sec.section("circle")
    center = circle.numbers("center_m", 3)
    start = sec.numbers("start_joints_deg", N_JOINTS)
    return PlannerConfig(
        control_period=sec.number("control_period_s", lo=1e-4, hi=1.0),
        k_v=sec.number("k_v", lo=0.0, lo_open=True),
        max_speed=sec.number("max_speed_m_s", lo=0.0, lo_open=True),
        circle=CircleTarget(
            center=(center[0], center[1], center[2]),
            radius=circle.number("radius_m", lo=0.0),
            omega=circle.number("omega_rad_s"),
        ),
        start_joints=tuple(math.radians(v) for v in start),
        max_acceleration=sec.number("max_acceleration_m_s2", lo=0.0, lo_open=True, hi=100.0),
    )


def _parse_optimal(sec: Section) -> OptimalConfig:
    return OptimalConfig(
        scale_weight=sec.number("scale_weight", lo=0.0, lo_open=True),
        smoothness_weight=sec.number("smoothness_weight_s2_rad2", lo=0.0),
        flow_reference=sec.number("flow_reference_lpm", lo=0.0, lo_open=True) * LPM,
        joint_limit_margin=math.radians(sec.number("joint_limit_margin_deg", lo=0.0, hi=10.0)),
        limit_deceleration=math.radians(
            sec.number("limit_deceleration_deg_s2", lo=0.0, lo_open=True)),
        time_budget=sec.number("time_budget_ms", lo=0.0, hi=1000.0) * 1e-3,
        solver=sec.string("solver", choices=tuple(OPTIMAL_SOLVERS)),
        max_iterations=sec.integer("max_iterations", lo=1),
        smoothness_turn_rate=sec.number("smoothness_turn_rate_rad_s", 0.0, lo=0.0),
        cap_includes_leakage=sec.boolean("cap_includes_leakage", True),
    )


PREVIEW_SOLVERS = ("piqp",)  # qpsolvers backends pinned in requirements.txt


def _parse_preview(sec: Section) -> PreviewConfig:
    return PreviewConfig(
        knots=sec.integer("knots", lo=1, hi=200),
        knot_spacing=sec.number("knot_spacing_s", lo=0.0, lo_open=True, hi=10.0),
        smoothness_weight=sec.number("smoothness_weight_s2_rad2", lo=0.0),
        terminal_weight=sec.number("terminal_weight", lo=0.0),
        path_weight=sec.number("path_weight_1_m2", lo=0.0, lo_open=True),
        trust_region=math.radians(sec.number("trust_region_deg", lo=0.0, lo_open=True, hi=90.0)),
        step_weight=sec.number("step_weight_1_rad2", lo=0.0),
        sqp_iterations=sec.integer("sqp_iterations", lo=1, hi=50),
        solver=sec.string("solver", choices=PREVIEW_SOLVERS),
        solver_tolerance=sec.number("solver_tolerance", 1.0e-6, lo=0.0, lo_open=True, hi=1e-2),
        acceleration_limit=math.radians(sec.number("acceleration_limit_deg_s2", 0.0, lo=0.0)),
        step_acceleration=math.radians(sec.number("step_acceleration_deg_s2", 0.0, lo=0.0)),
        acceleration_penalty=sec.number("acceleration_penalty_s_rad", 100.0, lo=0.0,
                                        lo_open=True),
    )


def _parse_dynamics(sec: Section) -> DynamicsConfig:
    return DynamicsConfig(
        link_masses=sec.numbers("link_masses_kg", N_JOINTS, lo=0.0, lo_open=True),
        link_radius=sec.number("link_radius_m", lo=0.0, lo_open=True),
        payload=sec.number("payload_kg", lo=0.0),
    )


def _parse_safety(sec: Section) -> SafetyConfig:
    def deg(name: str, hi: float) -> float:
        return math.radians(sec.number(name, lo=0.0, hi=hi))

    return SafetyConfig(
        state_position_margin=deg("state_position_margin_deg", 30.0),
        state_velocity_scale=sec.number("state_velocity_scale", lo=1.0, hi=100.0),
        state_jump_margin=deg("state_jump_margin_deg", 30.0),
        setpoint_position_margin=deg("setpoint_position_margin_deg", 30.0),
        setpoint_velocity_scale=sec.number("setpoint_velocity_scale", lo=1.0, hi=100.0),
        setpoint_rate_scale=sec.number("setpoint_rate_scale", lo=1.0, hi=100.0),
        setpoint_rate_margin=deg("setpoint_rate_margin_deg", 30.0),
        valve_rate=sec.number("valve_rate_per_s", lo=0.0, lo_open=True, hi=1.0e6),
    )
