"""The simulated hydraulic arm: pump station, servo valves, cylinders and Pinocchio dynamics.

`HydraulicArmPlant.from_config()` builds the plant from config/sim.yaml (assumed plant values)
and config/hydroarm.yaml (the same arm, cylinders, supply and masses as the controller).
`reset(q0)` and `step(valve_cmd, dt)` return a frozen `PlantState`; `dt` is the control period
and the plant takes as many internal sub-steps as `numerics.substep_s` asks (hydroarm_sim.kernel).
Supply settings change between steps with `set_supply(q_max=..., pressure=...)`.

Bad commands never reach the valves: a command of the wrong length or type is rejected (all
valves close: command 0, the arm holds), NaN/inf entries are replaced by 0, out-of-range entries
are clamped to [-1, 1]; each is counted (`rejected_commands`, `nonfinite_commands`,
`clamped_commands`) and logged (first few, then every 100th).
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import ArrayLike

from hydroarm_base.typing import FloatArray
from hydroarm_control.model.arm import ArmModel, as_vector
from hydroarm_control.model.config import HydroarmConfig, default_config_path, load_config
from hydroarm_control.model.errors import InputError
from hydroarm_sim import kernel as K
from hydroarm_sim.config import SimConfig, load_sim_config
from hydroarm_sim.dynamics import ArmDynamics
from hydroarm_sim.faults import Fault, FaultSchedule
from hydroarm_sim.sensors import SensorModel, SensorReadings
from hydroarm_sim.valve import spool_transition

LOG = logging.getLogger("hydroarm_sim.plant")
MAX_PRESSURE = 35.0e6  # [Pa] the rig's nominal pressure (Section 4.1)
MAX_DT = 10.0  # [s] longest single step() call
RELIEF_WIDTH = 0.02  # smoothing width of the relief characteristic / full-open overpressure


def _ro(a: FloatArray) -> FloatArray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class PlantState:
    """One sample of the plant (SI). `measured` is what the sensors report (noise, dead sensors).

    Volumes are integrated since `reset` [m^3]; `energy` is E_c = int p_s Q_pump dt (eq 38) [J].
    """

    t: float  # [s]
    q: FloatArray  # [rad]
    qdot: FloatArray  # [rad/s]
    chamber_pressures: FloatArray  # (n, 2) [Pa]: [A (rodless / port A), B (rod side / port B)]
    supply_pressure: float  # [Pa] pump outlet
    pump_flow: float  # [m^3/s] pump outlet (flow meter of Figure 6)
    relief_flow: float  # [m^3/s]
    energy: float  # [J] eq 38
    faults: tuple[str, ...]  # names of the active faults
    joint_torques: FloatArray  # [N m] actuator torque Gamma_A p_A - Gamma_B p_B
    spool_positions: FloatArray  # [-1, 1]
    valve_flows: FloatArray  # (n, 2) [m^3/s] valve flow into chambers A and B
    return_flow: float  # [m^3/s] valve return edges to tank
    leakage_flow: float  # [m^3/s] valve null leakage P->T plus external cylinder leakage
    pumped_volume: float  # [m^3]
    relief_volume: float  # [m^3]
    return_volume: float  # [m^3]
    leakage_volume: float  # [m^3]
    q_max: float  # [m^3/s] current pump maximum flow
    pressure_setpoint: float  # [Pa]
    measured: SensorReadings


class HydraulicArmPlant:
    """The whole plant; deterministic (same config, q0 and commands give bit-identical states)."""

    def __init__(self, model: ArmModel, sim: SimConfig) -> None:
        self.model = model
        self.sim = sim
        self.n = model.n
        self.joint_names = model.joint_names
        cfg: HydroarmConfig = model.config
        self.dynamics = ArmDynamics(model, np.array(sim.cylinders.reflected_inertia))
        self._geometry = model.cylinders
        self._base_jp = self._joint_parameters(model, sim)
        self._sp = self._scalar_parameters(cfg, sim)
        self._q_max_setting = cfg.hydraulics.q_max
        self._schedule = FaultSchedule(sim.faults)
        self._sensors = SensorModel(sim.sensors)
        self._spool_cache: dict[float, tuple[FloatArray, FloatArray]] = {}
        # the sub-step integrator; bench/bench_sim.py swaps in its CPython run (compiled=False)
        self.integrator = K.integrate
        self.rejected_commands = 0
        self.nonfinite_commands = 0
        self.clamped_commands = 0
        self.reset(np.array(cfg.planner.start_joints))

    @classmethod
    def from_config(cls, path: str | os.PathLike[str] | None = None,
                    hydroarm_path: str | os.PathLike[str] | None = None) -> HydraulicArmPlant:
        """Plant from config/sim.yaml (`path`) and config/hydroarm.yaml (`hydroarm_path`)."""
        cfg = load_config(hydroarm_path if hydroarm_path is not None else default_config_path())
        model = ArmModel(cfg)
        return cls(model, load_sim_config(path, model.joint_names))

    # ---- parameters -------------------------------------------------------------------------

    @staticmethod
    def _joint_parameters(model: ArmModel, sim: SimConfig) -> K.JointParams:
        geo = model.cylinders
        n = model.n
        l_lo = geo.lengths(model.lower)
        l_hi = geo.lengths(model.upper)

        def row(value: object) -> FloatArray:  # a fresh float array over the joints
            return np.array(np.broadcast_to(np.asarray(value, dtype=float), (n,)))

        jp = K.JointParams(
            linear=np.array(geo.linear, dtype=np.bool_),
            b=row(geo.b), c=row(geo.c), phi=row(geo.phi),
            q_lower=row(model.lower), q_upper=row(model.upper),
            length_lower=row(np.where(geo.linear, l_lo, model.lower)),
            stroke_max=row(np.where(geo.linear, l_hi - l_lo, model.upper - model.lower)),
            area_a=row(geo.area_extend), area_b=row(geo.area_retract),
            dead_volume_a=row(sim.cylinders.dead_volume),
            dead_volume_b=row(sim.cylinders.dead_volume),
            flow_coefficient=row(sim.valves.flow_coefficient),
            internal_leakage=row(sim.cylinders.internal_leakage),
            external_leakage=row(sim.cylinders.external_leakage),
            viscous=row(sim.friction.viscous), coulomb=row(sim.friction.coulomb),
            stuck=np.zeros(n, dtype=np.bool_),
        )
        if np.any(jp.stroke_max <= 0.0):
            raise InputError("every cylinder must lengthen from the lower to the upper limit")
        return jp

    @staticmethod
    def _scalar_parameters(cfg: HydroarmConfig, sim: SimConfig) -> K.SupplyParams:
        return K.SupplyParams(
            bulk_modulus=float(sim.fluid.bulk_modulus),
            line_volume=float(sim.supply.line_volume),
            tank_pressure=float(sim.fluid.tank_pressure),
            vapour_pressure=float(sim.fluid.vapour_pressure),
            pressure_setpoint=float(cfg.hydraulics.supply_pressure),
            q_max=float(cfg.hydraulics.q_max),
            pump_droop=float(sim.supply.pump_droop),
            relief_crack=float(cfg.hydraulics.supply_pressure + sim.supply.relief_offset),
            relief_gain=float(sim.supply.relief_gain),
            relief_width=float(RELIEF_WIDTH * sim.supply.relief_overpressure),
            root_regularisation=float(sim.valves.root_regularisation),
            null_leakage=float(sim.valves.null_leakage),
            coulomb_velocity=float(sim.friction.coulomb_velocity),
        )

    @property
    def substep(self) -> float:
        return self.sim.numerics.substep

    @property
    def pressure_setpoint(self) -> float:
        return self._sp.pressure_setpoint

    @property
    def q_max(self) -> float:
        return self._sp.q_max

    def set_supply(self, q_max: float | None = None, pressure: float | None = None) -> None:
        """Change the pump's maximum flow [m^3/s] and/or the pressure setpoint [Pa] (the relief
        valve follows the setpoint), as the rig does between experiments."""
        if q_max is not None:
            if not (isinstance(q_max, (int, float)) and math.isfinite(q_max) and q_max > 0.0):
                raise InputError(f"q_max must be a positive finite flow [m^3/s], got {q_max!r}")
            self._q_max_setting = float(q_max)
            self._sp = self._sp._replace(q_max=float(q_max))
        if pressure is not None:
            if not (isinstance(pressure, (int, float)) and math.isfinite(pressure)
                    and 0.0 < pressure <= MAX_PRESSURE):
                raise InputError(f"pressure must be in (0, {MAX_PRESSURE:g}] Pa, got {pressure!r}")
            self._sp = self._sp._replace(
                pressure_setpoint=float(pressure),
                relief_crack=float(pressure) + self.sim.supply.relief_offset)

    # ---- state ------------------------------------------------------------------------------

    def reset(self, q0: object | None = None) -> PlantState:
        """Start at rest at q0 [rad] (default: the config's start joints) holding against gravity:
        chamber pressures balance g(q0) around half the supply pressure, spools at 0."""
        qv = np.array(self.model.config.planner.start_joints) if q0 is None else as_vector(
            q0, self.n, "q0")
        if not self.model.within_limits(qv, tol=1e-12):
            raise InputError(f"q0 must lie within the joint limits, got {qv.tolist()}")
        qv = np.clip(qv, self.model.lower, self.model.upper)
        self._jp = self._base_jp.copy()
        self._sp = self._sp._replace(q_max=self._q_max_setting)
        self._t = 0.0
        self._q = qv.copy()
        self._v = np.zeros(self.n)
        self._xs = np.zeros(self.n)
        self._xd = np.zeros(self.n)
        self._u = np.zeros(self.n)
        self._acc = np.zeros(K.NACC)
        self._qa = np.zeros(self.n)
        self._qb = np.zeros(self.n)
        self._faults_applied = 0
        self._active: tuple[str, ...] = ()
        self._sensors.reset()
        beta = self.sim.fluid.bulk_modulus
        ps = self.pressure_setpoint
        ga, gb = self._levers(qv)
        tau = self.dynamics.gravity(qv)
        p0 = 0.5 * ps
        delta = (tau - p0 * (ga - gb)) / (ga**2 + gb**2)
        lo, hi = self.sim.fluid.vapour_pressure, ps
        self._pa = np.clip(p0 + delta * ga, lo, hi)
        self._pb = np.clip(p0 - delta * gb, lo, hi)
        va, vb = K.chamber_volumes(self._q, self._jp)
        self._ma = va * (1.0 + self._pa / beta)
        self._mb = vb * (1.0 + self._pb / beta)
        self._sup = np.array([self.sim.supply.line_volume * (1.0 + ps / beta), ps])
        self._arrays = K.PlantArrays(
            q=self._q, v=self._v, m_a=self._ma, m_b=self._mb, p_a=self._pa, p_b=self._pb,
            x=self._xs, x_dot=self._xd, supply=self._sup, acc=self._acc, flow_a=self._qa,
            flow_b=self._qb)
        self._state = self._make_state()
        return self._state

    @property
    def state(self) -> PlantState:
        return self._state

    def _levers(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        g = self._geometry.velocity_ratios(q)
        return g * self._geometry.area_extend, g * self._geometry.area_retract

    def _make_state(self) -> PlantState:
        acc = self._acc
        chambers = np.column_stack((self._pa, self._pb))
        ga, gb = self._levers(self._q)
        ps = float(self._sup[1])
        measured = self._sensors.read(self._q, self._v, chambers, ps, float(acc[K.A_QPUMP]))
        return PlantState(
            t=self._t, q=_ro(self._q.copy()), qdot=_ro(self._v.copy()),
            chamber_pressures=_ro(chambers), supply_pressure=ps,
            pump_flow=float(acc[K.A_QPUMP]), relief_flow=float(acc[K.A_QREL]),
            energy=float(acc[K.A_E]), faults=self._active,
            joint_torques=_ro(ga * self._pa - gb * self._pb),
            spool_positions=_ro(self._xs.copy()),
            valve_flows=_ro(np.column_stack((self._qa, self._qb))),
            return_flow=float(acc[K.A_QRET]), leakage_flow=float(acc[K.A_QLEAK]),
            pumped_volume=float(acc[K.A_VPUMP]), relief_volume=float(acc[K.A_VREL]),
            return_volume=float(acc[K.A_VRET]), leakage_volume=float(acc[K.A_VLEAK]),
            q_max=self.q_max, pressure_setpoint=self.pressure_setpoint, measured=measured)

    # ---- commands ---------------------------------------------------------------------------

    def _warn(self, count: int, message: str) -> None:
        if count <= 5 or count % 100 == 0:
            LOG.warning("%s (occurrence %d)", message, count)

    def sanitize_command(self, valve_cmd: object) -> FloatArray:
        """The command the valves will get: finite, length n, within [-1, 1] (counted)."""
        try:
            cmd = np.array(valve_cmd, dtype=np.float64).reshape(-1)
            given = cast(ArrayLike, valve_cmd)
            if cmd.shape != (self.n,) or np.ndim(given) != 1:
                raise ValueError(f"shape {np.shape(given)}")
        except (TypeError, ValueError) as err:
            self.rejected_commands += 1
            self._warn(self.rejected_commands,
                       f"valve command rejected ({err}); expected {self.n} numbers, valves closed")
            return np.zeros(self.n)
        bad = ~np.isfinite(cmd)
        if bad.any():
            self.nonfinite_commands += 1
            self._warn(self.nonfinite_commands,
                       f"non-finite valve command {cmd.tolist()} replaced by 0 on those joints")
            cmd[bad] = 0.0
        if np.any(np.abs(cmd) > 1.0):
            self.clamped_commands += 1
            self._warn(self.clamped_commands, f"valve command {cmd.tolist()} clamped to [-1, 1]")
            np.clip(cmd, -1.0, 1.0, out=cmd)
        return cmd

    # ---- stepping ---------------------------------------------------------------------------

    def _apply_faults(self) -> None:
        due = self._schedule.due(self._t, self._faults_applied)
        for f in due:
            self._apply(f)
        if due:
            self._faults_applied += len(due)
            self._active = self._active + tuple(f.name for f in due)

    def _apply(self, f: Fault) -> None:
        LOG.warning("fault %s active at t = %.3f s", f.name, self._t)
        if f.kind == "pump_q_max":
            self._sp = self._sp._replace(q_max=float(f.value))
        elif f.kind == "stuck_valve":
            assert f.joint is not None
            self._jp.stuck[f.joint] = True
            if math.isfinite(f.value):
                self._xs[f.joint] = f.value
            self._xd[f.joint] = 0.0
        elif f.kind == "raised_leakage":
            assert f.joint is not None
            self._jp.internal_leakage[f.joint] *= f.value
        else:
            self._sensors.kill(f)

    def _spool(self, h: float) -> tuple[FloatArray, FloatArray]:
        if h not in self._spool_cache:
            v = self.sim.valves
            self._spool_cache[h] = spool_transition(v.spool_model, v.bandwidth, v.damping, h)
        return self._spool_cache[h]

    def step(self, valve_cmd: object, dt: float) -> PlantState:
        """Hold `valve_cmd` (n values in [-1, 1]) for `dt` [s] and return the state at t + dt."""
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and 0.0 < dt <= MAX_DT):
            raise InputError(f"dt must be a finite time in (0, {MAX_DT}] s, got {dt!r}")
        self._u = self.sanitize_command(valve_cmd)
        self._apply_faults()
        num = self.sim.numerics
        chunks = max(1, math.ceil(dt / num.dynamics_update - 1e-9))
        per = max(1, math.ceil(dt / chunks / num.substep - 1e-9))
        h = dt / (chunks * per)
        phi, gam = self._spool(h)
        for _ in range(chunks):
            mass = self.dynamics.mass_matrix(self._q)
            bias = self.dynamics.bias(self._q, self._v)
            self.integrator(per, h, self._jp, self._sp, mass, bias, self._u, phi, gam,
                            self._arrays)
        self._t += dt
        if not (np.all(np.isfinite(self._q)) and np.all(np.isfinite(self._pa))
                and math.isfinite(self._sup[1])):
            raise FloatingPointError("plant state became non-finite (report this as a bug)")
        self._state = self._make_state()
        return self._state
