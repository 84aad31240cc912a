"""Faults as data, scheduled by time from config/sim.yaml (`faults:` list).

Kinds (each becomes active at the first control step whose start time is >= `at`):
- `pump_q_max`: the pump's maximum flow changes to `value` [m^3/s] (a Q_max step as in Section 4).
- `stuck_valve`: the spool of `joint` freezes, at its current position or at `value` in [-1, 1].
- `dead_sensor`: `sensor` (of `joint`, or all joints when None) stops updating (`mode` freeze) or
  reads 0 (`mode` zero).
- `raised_leakage`: the internal A <-> B leakage of `joint` is multiplied by `value`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from hydroarm_base.units import LPM
from hydroarm_control.model.config import Section
from hydroarm_control.model.errors import ConfigError

FaultKind = Literal["pump_q_max", "stuck_valve", "dead_sensor", "raised_leakage"]
SensorName = Literal["position", "velocity", "chamber_pressure", "supply_pressure", "pump_flow"]
FAULT_KINDS: tuple[str, ...] = ("pump_q_max", "stuck_valve", "dead_sensor", "raised_leakage")
SENSOR_NAMES: tuple[SensorName, ...] = (
    "position", "velocity", "chamber_pressure", "supply_pressure", "pump_flow")
JOINT_SENSORS = ("position", "velocity", "chamber_pressure")


@dataclass(frozen=True)
class Fault:
    """One scheduled fault. `joint` is an index (0-based) or None; `value` depends on `kind`."""

    kind: FaultKind
    at: float  # [s]
    joint: int | None = None
    value: float = math.nan
    sensor: SensorName | None = None
    mode: Literal["freeze", "zero"] = "freeze"

    @property
    def name(self) -> str:
        """Short name for `PlantState.faults`, e.g. `stuck_valve:joint4` (joints 1-based)."""
        parts: list[str] = [self.kind]
        if self.sensor is not None:
            parts.append(self.sensor)
        if self.joint is not None:
            parts.append(f"joint{self.joint + 1}")
        return ":".join(parts)


def parse_faults(root: Section, joint_names: tuple[str, ...]) -> tuple[Fault, ...]:
    if not root.has("faults") or root.raw("faults") is None:
        return ()
    out = []
    for row in root.sections("faults"):
        kind = row.string("kind", choices=FAULT_KINDS)
        at = row.number("at_s", lo=0.0)
        out.append(_parse_one(row, kind, at, joint_names))
    return tuple(sorted(out, key=lambda f: f.at))


def _joint(row: Section, joint_names: tuple[str, ...], required: bool) -> int | None:
    if not row.has("joint"):
        if required:
            raise row.error("joint", "<missing>", f"one of {', '.join(joint_names)}")
        return None
    name = row.string("joint", choices=joint_names)
    return joint_names.index(name)


def _parse_one(row: Section, kind: str, at: float, names: tuple[str, ...]) -> Fault:
    if kind == "pump_q_max":
        return Fault("pump_q_max", at, value=row.number("q_max_lpm", lo=0.0, lo_open=True) * LPM)
    if kind == "stuck_valve":
        pos = row.number("position", lo=-1.0, hi=1.0) if row.has("position") else math.nan
        return Fault("stuck_valve", at, joint=_joint(row, names, True), value=pos)
    if kind == "raised_leakage":
        return Fault("raised_leakage", at, joint=_joint(row, names, True),
                     value=row.number("factor", lo=0.0))
    sensor: SensorName = row.choice("sensor", SENSOR_NAMES)
    joint = _joint(row, names, False)
    if joint is not None and sensor not in JOINT_SENSORS:
        raise ConfigError(row.key("joint"), names[joint],
                          f"no joint for sensor {sensor} (only {', '.join(JOINT_SENSORS)})",
                          row.source)
    mode: Literal["freeze", "zero"] = row.choice("mode", ("freeze", "zero"), "freeze")
    return Fault("dead_sensor", at, joint=joint, sensor=sensor, mode=mode)


@dataclass(frozen=True)
class FaultSchedule:
    """The configured faults in time order; `due(t)` returns those that start by time t."""

    faults: tuple[Fault, ...] = ()

    def due(self, t: float, already: int) -> tuple[Fault, ...]:
        """Faults number `already`.. whose start time is <= t (+ 1e-9 s rounding slack)."""
        out = []
        for f in self.faults[already:]:
            if f.at > t + 1e-9:
                break
            out.append(f)
        return tuple(out)
