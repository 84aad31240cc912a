"""Holding against gravity, flow sharing under pump saturation, static torque balance."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from hydroarm_control.model import LPM, MPA
from test.sim.conftest import make_plant, run


def test_reset_pressures_hold_the_arm_against_gravity(plant) -> None:
    state = plant.state
    model = plant.model
    gamma = model.velocity_ratios(state.q)
    pa, pb = state.chamber_pressures[:, 0], state.chamber_pressures[:, 1]
    torque = gamma * (model.cylinders.area_extend * pa - model.cylinders.area_retract * pb)
    data = model.pin_model.createData()
    gravity = pin.computeGeneralizedGravity(model.pin_model, data, state.q)
    np.testing.assert_allclose(torque, gravity, atol=1e-6 * np.abs(gravity).max())
    np.testing.assert_allclose(state.joint_torques, torque, rtol=1e-12, atol=1e-9)


def test_zero_command_holds_and_drift_comes_only_from_leakage(plant, sim_config) -> None:
    q0 = plant.state.q.copy()
    states = run(plant, [np.zeros(7)] * 500)  # 5 s
    drift = np.abs(states[-1].q - q0)
    assert np.all(drift < math.radians(0.5))
    # Without cylinder leakage the closed valves hold the arm still (compressibility only).
    tight = make_plant(sim_config, cylinders={"internal_leakage": (0.0,) * 7})
    q0 = tight.state.q.copy()
    tight_states = run(tight, [np.zeros(7)] * 500)
    tight_drift = np.abs(tight_states[-1].q - q0)
    assert np.all(tight_drift < math.radians(0.005))
    # The loaded wrist joint drifts measurably with leakage, and far less without it.
    assert drift[4] > 20.0 * tight_drift[4]
    # Drift rate matches the leak: joint 5 moves at about C_i dp / (gamma A) [rad/s].
    ci = sim_config.cylinders.internal_leakage[4]
    s = states[250]
    dp = s.chamber_pressures[4, 1] - s.chamber_pressures[4, 0]
    gamma = plant.model.velocity_ratios(s.q)[4]
    predicted = ci * abs(dp) / (gamma * 0.5 * (plant.model.cylinders.area_extend[4]
                                               + plant.model.cylinders.area_retract[4]))
    assert 0.3 * predicted < abs(s.qdot[4]) < 3.0 * predicted


def test_pump_supplies_the_config_leakage_q_l_when_holding(plant) -> None:
    """hydraulics.q_leak_lpm (Q_l of eq 17) is the sim's null leakage at 12 MPa."""
    states = run(plant, [np.zeros(7)] * 100)
    q_l = plant.model.config.hydraulics.q_leak
    assert abs(states[-1].pump_flow - q_l) < 0.05 * q_l
    assert abs(states[-1].supply_pressure - 12.0 * MPA) < plant.sim.supply.pump_droop


def _mean_flows(plant, cmd, q_max):
    plant.set_supply(q_max=q_max)
    plant.reset()
    states = run(plant, [cmd] * 50)[20:]
    flows = np.mean([plant.model.joint_flows(s.q, s.qdot) for s in states], axis=0)  # eq 19
    return flows, np.mean([s.supply_pressure for s in states])


def test_saturated_pump_drops_supply_pressure_and_least_loaded_actuator_takes_the_flow(
        plant) -> None:
    """Section 1 / Figure 12: demand above Q_max -> p_s falls, the light load gets more."""
    cmd = np.array([1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # yaw (light) and arm pitch up (heavy)
    free, p_free = _mean_flows(plant, cmd, 200.0 * LPM)
    q_max = 12.0 * LPM
    assert free[0] + free[1] > 2.0 * q_max  # demand well above Q_max
    sat, p_sat = _mean_flows(plant, cmd, q_max)
    assert p_free > 11.5 * MPA
    assert p_sat < 6.0 * MPA
    assert abs(sat.sum() - q_max) < 0.1 * q_max  # the pump gives all it has, no more
    share_light = sat[0] / free[0]
    share_heavy = sat[1] / free[1]
    assert share_light > 1.3 * share_heavy
