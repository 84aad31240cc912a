"""Load and validate `config/sim.yaml` into frozen SI records (the plant's assumed parameters).

Everything the paper gives (arm, cylinders, supply setting, masses) stays in config/hydroarm.yaml
and is read through `hydroarm_control.model`; this file holds what the paper does not give.
Errors are `ConfigError`s naming the dotted key, the value and what was expected (the same
`Section` reader as every hydroarm config).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from hydroarm_base.units import LPM, MPA
from hydroarm_control.model.config import N_JOINTS, Section, config_dir, read_yaml
from hydroarm_sim.faults import Fault, parse_faults

SpoolModel = Literal["first_order", "second_order"]
LPM_PER_MPA = LPM / MPA  # (L/min)/MPa in m^3/(s Pa)


@dataclass(frozen=True)
class FluidConfig:
    bulk_modulus: float  # [Pa] effective beta
    tank_pressure: float  # [Pa] gauge
    vapour_pressure: float  # [Pa] gauge, lower bound of every chamber pressure


@dataclass(frozen=True)
class SupplyConfig:
    pump_droop: float  # [Pa]
    line_volume: float  # [m^3]
    relief_offset: float  # [Pa] cracking pressure above the setpoint
    relief_gain: float  # [m^3/(s Pa)] flow per overpressure above cracking
    relief_overpressure: float  # [Pa] above cracking for the full relief flow


@dataclass(frozen=True)
class ValveConfig:
    spool_model: SpoolModel
    bandwidth: float  # [Hz]
    damping: float  # [-]
    flow_coefficient: tuple[float, ...]  # K_i [m^3/(s sqrt(Pa))]: Q = K x sqrt(dp)
    root_regularisation: float  # [Pa]
    null_leakage: float  # [m^3/(s Pa)] P->T per valve


@dataclass(frozen=True)
class CylinderSimConfig:
    dead_volume: tuple[float, ...]  # [m^3] per chamber
    reflected_inertia: tuple[float, ...]  # [kg m^2]
    internal_leakage: tuple[float, ...]  # [m^3/(s Pa)] A <-> B
    external_leakage: tuple[float, ...]  # [m^3/(s Pa)] each chamber -> drain


@dataclass(frozen=True)
class FrictionConfig:
    viscous: tuple[float, ...]  # [N m s/rad]
    coulomb: tuple[float, ...]  # [N m]
    coulomb_velocity: float  # [rad/s] tanh width


@dataclass(frozen=True)
class NumericsConfig:
    substep: float  # [s]
    dynamics_update: float  # [s]


@dataclass(frozen=True)
class SensorConfig:
    seed: int
    noise_position: float  # [rad] standard deviation
    noise_velocity: float  # [rad/s]
    noise_pressure: float  # [Pa]
    noise_flow: float  # [m^3/s]
    quant_position: float  # [rad] step (0 = off)
    quant_pressure: float  # [Pa]
    quant_flow: float  # [m^3/s]


@dataclass(frozen=True)
class SimConfig:
    """Everything in `config/sim.yaml`, validated and in SI."""

    fluid: FluidConfig
    supply: SupplyConfig
    valves: ValveConfig
    cylinders: CylinderSimConfig
    friction: FrictionConfig
    numerics: NumericsConfig
    sensors: SensorConfig
    faults: tuple[Fault, ...]
    source: str = ""


def default_sim_config_path() -> Path:
    return config_dir() / "sim.yaml"


def load_sim_config(path: str | os.PathLike[str] | None = None,
                    joint_names: tuple[str, ...] | None = None) -> SimConfig:
    """Load `config/sim.yaml` (or `path`); `joint_names` checks the joints faults refer to."""
    root = read_yaml(path if path is not None else default_sim_config_path())
    return parse_sim_config(root, joint_names)


def parse_sim_config(root: Section, joint_names: tuple[str, ...] | None = None) -> SimConfig:
    version = root.integer("schema_version")
    if version != 1:
        raise root.error("schema_version", version, "1")
    names = joint_names or tuple(f"joint{i + 1}" for i in range(N_JOINTS))
    return SimConfig(
        fluid=_fluid(root.section("fluid")),
        supply=_supply(root.section("supply")),
        valves=_valves(root.section("valves")),
        cylinders=_cylinders(root.section("cylinders")),
        friction=_friction(root.section("friction")),
        numerics=_numerics(root.section("numerics")),
        sensors=_sensors(root.section("sensors")),
        faults=parse_faults(root, names),
        source=root.source,
    )


def _fluid(sec: Section) -> FluidConfig:
    return FluidConfig(
        bulk_modulus=sec.number("bulk_modulus_mpa", lo=10.0, hi=5000.0) * MPA,
        tank_pressure=sec.number("tank_pressure_mpa", lo=-0.1, hi=5.0) * MPA,
        vapour_pressure=sec.number("vapour_pressure_mpa", lo=-0.1, hi=0.0) * MPA,
    )


def _supply(sec: Section) -> SupplyConfig:
    full = sec.number("relief_full_flow_lpm", lo=0.0, lo_open=True) * LPM
    over = sec.number("relief_full_open_overpressure_mpa", lo=0.0, lo_open=True) * MPA
    return SupplyConfig(
        pump_droop=sec.number("pump_droop_mpa", lo=0.001, hi=5.0) * MPA,
        line_volume=sec.number("supply_line_volume_l", lo=0.01, hi=1000.0) * 1e-3,
        relief_offset=sec.number("relief_cracking_offset_mpa", lo=0.0, hi=20.0) * MPA,
        relief_gain=full / over,
        relief_overpressure=over,
    )


def _valves(sec: Section) -> ValveConfig:
    model: SpoolModel = sec.choice("spool_model", ("first_order", "second_order"))
    rated = sec.numbers("rated_flow_lpm", N_JOINTS, lo=0.0, lo_open=True)
    drop = sec.number("rated_edge_drop_mpa", lo=0.0, lo_open=True) * MPA
    leak = sec.number("null_leakage_lpm", lo=0.0) * LPM
    ref = sec.number("null_leakage_reference_mpa", lo=0.0, lo_open=True) * MPA
    return ValveConfig(
        spool_model=model,
        bandwidth=sec.number("spool_bandwidth_hz", lo=0.1, hi=1000.0),
        damping=sec.number("spool_damping_ratio", lo=0.05, hi=5.0),
        flow_coefficient=tuple(q * LPM / math.sqrt(drop) for q in rated),
        root_regularisation=sec.number("root_regularisation_mpa", lo=1e-6, hi=1.0) * MPA,
        null_leakage=leak / ref,
    )


def _cylinders(sec: Section) -> CylinderSimConfig:
    return CylinderSimConfig(
        dead_volume=tuple(v * 1e-6 for v in sec.numbers("dead_volume_cm3", N_JOINTS, lo=1.0)),
        reflected_inertia=sec.numbers("reflected_inertia_kgm2", N_JOINTS, lo=0.0),
        internal_leakage=_leakage(sec, "internal_leakage_lpm_per_mpa"),
        external_leakage=_leakage(sec, "external_leakage_lpm_per_mpa"),
    )


def _leakage(sec: Section, key: str) -> tuple[float, ...]:
    return tuple(v * LPM_PER_MPA for v in sec.numbers(key, N_JOINTS, lo=0.0))


def _friction(sec: Section) -> FrictionConfig:
    return FrictionConfig(
        viscous=sec.numbers("viscous_nms_per_rad", N_JOINTS, lo=0.0),
        coulomb=sec.numbers("coulomb_nm", N_JOINTS, lo=0.0),
        coulomb_velocity=math.radians(
            sec.number("coulomb_velocity_deg_s", lo=0.0, lo_open=True, hi=100.0)),
    )


def _numerics(sec: Section) -> NumericsConfig:
    sub = sec.number("substep_s", lo=1e-6, hi=0.01)
    dyn = sec.number("dynamics_update_s", lo=sub, hi=0.1)
    return NumericsConfig(substep=sub, dynamics_update=dyn)


def _sensors(sec: Section) -> SensorConfig:
    noise = sec.section("noise")
    quant = sec.section("quantisation")
    return SensorConfig(
        seed=sec.integer("seed", lo=0),
        noise_position=math.radians(noise.number("position_deg", lo=0.0)),
        noise_velocity=math.radians(noise.number("velocity_deg_s", lo=0.0)),
        noise_pressure=noise.number("pressure_mpa", lo=0.0) * MPA,
        noise_flow=noise.number("flow_lpm", lo=0.0) * LPM,
        quant_position=math.radians(quant.number("position_deg", lo=0.0)),
        quant_pressure=quant.number("pressure_mpa", lo=0.0) * MPA,
        quant_flow=quant.number("flow_lpm", lo=0.0) * LPM,
    )
