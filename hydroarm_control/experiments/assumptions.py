"""The parameters the paper does not give, with their values and reasons, read from config.

The values come from the parsed YAML and the reasons from the comments next to each key in the
same file (the key's own trailing comment, else the comment block right above it), so the report
always states what the runs actually used. They are chosen once and are the same for every method
and run: the experiments override only what the paper's protocols set (Q_max, Q_f, pressure, the
circle, the times).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import yaml

from hydroarm_control.model.config import config_dir


@dataclass(frozen=True)
class Assumption:
    """One parameter not given in the paper: where it lives, its value, why it is what it is."""

    file: str  # config file name, e.g. hydroarm.yaml
    key: str  # dotted key
    label: str  # what it is, with the equation it enters
    value: object
    reason: str


# (file, dotted key, label). The groups issue 6 names first: k_v, k, k_m, Q_l, masses, valve sizes.
ASSUMED_KEYS: tuple[tuple[str, str, str], ...] = (
    ("hydroarm.yaml", "planner.k_v", "k_v, potential-field gain of eq 37 [1/s]"),
    ("hydroarm.yaml", "planner.max_speed_m_s", "speed limit on the eq 37 output [m/s]"),
    ("hydroarm.yaml", "resolution.k", "k, flow-adaptive gain of eq 30 [rad/m^3]"),
    ("hydroarm.yaml", "resolution.k_m", "k_m, joint-limit avoidance gain of eq 34 [rad^2/s]"),
    ("hydroarm.yaml", "hydraulics.q_leak_lpm", "Q_l, leakage flow of eq 17 [L/min]"),
    ("hydroarm.yaml", "hydraulics.q_f_lpm", "Q_f of eq 20 when a protocol sets none [L/min]"),
    ("hydroarm.yaml", "resolution.manipulability_threshold",
     "damped least squares below this manipulability [m^3]"),
    ("hydroarm.yaml", "resolution.max_damping", "damping at zero manipulability [m]"),
    ("hydroarm.yaml", "arm.velocity_limits_deg_s", "joint speed limits [deg/s]"),
    ("hydroarm.yaml", "dynamics_assumed.link_masses_kg", "link masses [kg] (assumed mass model)"),
    ("hydroarm.yaml", "dynamics_assumed.link_radius_m", "link radius of the rod model [m]"),
    ("hydroarm.yaml", "dynamics_assumed.payload_kg", "tool payload [kg]"),
    ("hydroarm.yaml", "optimal.scale_weight", "optimal: W, weight of the task scale s"),
    ("hydroarm.yaml", "optimal.smoothness_weight_s2_rad2", "optimal: rho, smoothing [s^2/rad^2]"),
    ("hydroarm.yaml", "optimal.smoothness_turn_rate_rad_s",
     "optimal: turning rate above which rho falls as 1/rate^2 [rad/s]"),
    ("hydroarm.yaml", "optimal.flow_reference_lpm", "optimal: Q_ref of the flow cost [L/min]"),
    ("hydroarm.yaml", "optimal.joint_limit_margin_deg", "optimal: margin inside Table 1 [deg]"),
    ("hydroarm.yaml", "optimal.limit_deceleration_deg_s2",
     "optimal: braking before a limit [deg/s^2]"),
    ("hydroarm.yaml", "optimal.max_iterations", "optimal: QP iteration cap"),
    ("sim.yaml", "valves.rated_flow_lpm", "servo valve sizes: rated flow per joint [L/min]"),
    ("sim.yaml", "valves.rated_edge_drop_mpa", "rated pressure drop per metering edge [MPa]"),
    ("sim.yaml", "valves.spool_bandwidth_hz", "servo valve spool bandwidth [Hz]"),
    ("sim.yaml", "valves.spool_damping_ratio", "servo valve spool damping ratio"),
    ("sim.yaml", "valves.null_leakage_lpm", "valve null leakage per joint [L/min]"),
    ("sim.yaml", "fluid.bulk_modulus_mpa", "effective bulk modulus [MPa]"),
    ("sim.yaml", "supply.pump_droop_mpa", "pump compensator droop [MPa]"),
    ("sim.yaml", "supply.supply_line_volume_l", "supply line volume [L]"),
    ("sim.yaml", "cylinders.dead_volume_cm3", "dead volume per chamber [cm^3]"),
    ("sim.yaml", "cylinders.reflected_inertia_kgm2", "actuator inertia reflected to the joint"),
    ("sim.yaml", "cylinders.internal_leakage_lpm_per_mpa", "cross-piston leakage [L/min/MPa]"),
    ("sim.yaml", "friction.viscous_nms_per_rad", "viscous joint friction [N m s/rad]"),
    ("sim.yaml", "friction.coulomb_nm", "Coulomb joint friction [N m]"),
)


def yaml_value(data: object, dotted: str) -> object:
    """The value at `a.b.c` of parsed YAML, or None."""
    node = data
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def yaml_comment(text: str, dotted: str) -> str:
    """The comment that explains `a.b.c` in YAML `text`: the key line's trailing comment, else
    the block of full-line comments directly above the key. Empty when there is none."""
    parts = dotted.split(".")
    lines = text.splitlines()
    depth, indent_stack = 0, [-1]
    for i, line in enumerate(lines):
        stripped = line.lstrip()
        if not stripped or stripped.startswith("#"):
            continue
        indent = len(line) - len(stripped)
        while indent_stack and indent <= indent_stack[-1]:
            indent_stack.pop()
            depth -= 1
        depth = max(depth, 0)
        key = stripped.split(":", 1)[0].strip()
        if depth < len(parts) and key == parts[depth] and ":" in stripped:
            if depth == len(parts) - 1:
                return _comment_at(lines, i)
            indent_stack.append(indent)
            depth += 1
    return ""


def _comment_at(lines: list[str], i: int) -> str:
    line = lines[i]
    hash_pos = _trailing_comment_pos(line)
    if hash_pos is not None:
        return line[hash_pos + 1:].strip()
    # The nearest block of full-line comments above, passing over sibling keys (same indent)
    # that share it; a line of a parent (less indent) ends the search.
    indent = len(line) - len(line.lstrip())
    j = i - 1
    while j >= 0:
        text = lines[j]
        stripped = text.lstrip()
        if stripped.startswith("#"):
            block: list[str] = []
            while j >= 0 and lines[j].lstrip().startswith("#"):
                block.insert(0, lines[j].lstrip()[1:].strip())
                j -= 1
            return " ".join(block)
        if stripped and len(text) - len(stripped) < indent:
            return ""
        j -= 1
    return ""


def _trailing_comment_pos(line: str) -> int | None:
    """Position of a `#` starting a trailing comment (outside quotes), or None."""
    quote = ""
    for k, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and k > 0 and line[k - 1] in " \t":
            return k if line[:k].strip() else None
    return None


def assumptions(directory: Path | None = None) -> list[Assumption]:
    """Every entry of ASSUMED_KEYS found in the config files (missing files/keys are skipped)."""
    base = directory if directory is not None else config_dir()
    out: list[Assumption] = []
    cache: dict[str, tuple[str, object]] = {}
    for file, key, label in ASSUMED_KEYS:
        if file not in cache:
            path = base / file
            try:
                text = path.read_text(encoding="utf-8")
            except OSError:
                cache[file] = ("", None)
            else:
                cache[file] = (text, yaml.safe_load(text))
        text, data = cache[file]
        value = yaml_value(data, key)
        if value is None:
            continue
        reason = yaml_comment(text, key)
        parent = key
        while not reason and "." in parent:  # a key without its own comment: its section's
            parent = parent.rsplit(".", 1)[0]
            reason = yaml_comment(text, parent)
        out.append(Assumption(file, key, label, value, reason))
    return out


def pid_assumptions(directory: Path | None = None) -> list[str]:
    """Joints whose PID gains are assumed (Table 3 gives joints 2, 4 and 5 only)."""
    base = directory if directory is not None else config_dir()
    try:
        data = yaml.safe_load((base / "hydroarm.yaml").read_text(encoding="utf-8"))
    except OSError:
        return []
    gains = yaml_value(data, "pid.gains")
    if not isinstance(gains, list):
        return []
    return [g["joint"] for g in gains if isinstance(g, dict) and g.get("source") == "assumed"]
