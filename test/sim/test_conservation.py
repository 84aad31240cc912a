"""Mass conservation and the eq 38 energy account, from recorded states and the config alone."""

from __future__ import annotations

import numpy as np

from hydroarm_control.model import MPA
from test.sim.conftest import DT, run


def stored_fluid(plant, state) -> float:
    """Fluid in chambers and supply line [m^3 at reference density], recomputed independently:
    chamber volume from eq 4 lengths, Table 2 areas and the config dead volumes, plus the
    compressibility storage V p / beta."""
    model, sim = plant.model, plant.sim
    geo = model.cylinders
    length = model.cylinder_lengths(state.q)  # eq 4 (swing joints: the angle)
    s = length - model.cylinder_lengths(model.lower)
    s_max = model.cylinder_lengths(model.upper) - model.cylinder_lengths(model.lower)
    v0 = np.array(sim.cylinders.dead_volume)
    va = v0 + geo.area_extend * s
    vb = v0 + geo.area_retract * (s_max - s)
    beta = sim.fluid.bulk_modulus
    pa, pb = state.chamber_pressures[:, 0], state.chamber_pressures[:, 1]
    line = sim.supply.line_volume
    return float(np.sum(va + vb) + np.sum(va * pa + vb * pb) / beta
                 + line * (1.0 + state.supply_pressure / beta))


def moving_run(plant):
    """2 s of several joints moving both ways, then a setpoint drop that opens the relief."""
    rng = np.random.default_rng(3)
    cmds = []
    u = np.zeros(7)
    for _ in range(10):  # ramps between random openings (no cavitating reversals)
        nxt = rng.uniform(-0.3, 0.3, size=7)
        cmds += [u + (nxt - u) * k / 20.0 for k in range(1, 21)]
        u = nxt
    states = run(plant, cmds)
    plant.set_supply(pressure=6.0 * MPA)  # 12 -> 6 MPa: relief cracks at 7.5 MPa
    states += run(plant, [np.zeros(7)] * 50)
    return states


def test_integrated_pump_flow_equals_volume_changes_leakage_storage_and_relief(plant) -> None:
    start = plant.state
    states = moving_run(plant)
    end = states[-1]
    vapour = plant.sim.fluid.vapour_pressure
    assert min(s.chamber_pressures.min() for s in states) > vapour + 1e4  # no cavitation
    assert end.relief_volume > 1e-6  # the relief valve did pass oil
    assert end.return_volume > 1e-4 and end.leakage_volume > 0.0
    pumped = end.pumped_volume - start.pumped_volume
    out = (end.relief_volume + end.return_volume + end.leakage_volume
           - start.relief_volume - start.return_volume - start.leakage_volume)
    storage = stored_fluid(plant, end) - stored_fluid(plant, start)
    # Stated tolerance: 1e-6 of the pumped volume (float rounding of ~10^5 sub-steps).
    assert abs(pumped - out - storage) < 1e-6 * pumped


def test_moving_cylinders_account_for_the_pumped_oil_roughly(plant) -> None:
    """Independent of the bookkeeping: pump volume ~ supply-side cylinder volume swept
    (eq 19 flow integrated) + leakage, within compressibility effects (10 %)."""
    cmds = [np.array([0.0, 0.4, 0.0, -0.4, 0.3, 0.0, 0.0])] * 60
    states = run(plant, cmds)
    model = plant.model
    swept = sum(float(np.sum(model.joint_flows(s.q, s.qdot))) * DT for s in states)
    leak = states[-1].leakage_volume
    pumped = states[-1].pumped_volume
    assert swept > 1e-4
    assert abs(pumped - (swept + leak)) < 0.10 * pumped


def test_energy_is_eq38_integral_of_supply_pressure_times_pump_flow(plant) -> None:
    cmds = [np.array([0.0, 0.15, 0.0, -0.15, 0.15, 0.0, 0.0])] * 100
    cmds += [np.array([0.0, -0.15, 0.0, 0.15, -0.15, 0.0, 0.0])] * 100
    states = [plant.state] + run(plant, cmds)
    p = np.array([s.supply_pressure for s in states])
    q = np.array([s.pump_flow for s in states])
    # Eq 38 by the trapezoid rule over the recorded 10 ms samples.
    e38 = float(np.sum(0.5 * (p[1:] * q[1:] + p[:-1] * q[:-1])) * DT)
    energy = states[-1].energy
    assert energy > 1e3
    assert abs(energy - e38) < 0.02 * energy
    # E / pumped volume is a mean of the supply pressure, so it lies within the recorded range
    # (1 % slack for the 10 ms sampling of the extremes).
    mean_p = energy / states[-1].pumped_volume
    assert 0.99 * p.min() <= mean_p <= 1.01 * p.max()
    # Below Q_max the pump holds the setpoint within its droop: E ~ p_set V (the paper's form).
    p_set = plant.pressure_setpoint
    assert p.min() > p_set - 2.0 * plant.sim.supply.pump_droop
    assert abs(mean_p - p_set) < 2.0 * plant.sim.supply.pump_droop
