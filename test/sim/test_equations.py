"""The compiled plant equations against their written-out forms and finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from hydroarm_control.model import MPA
from hydroarm_sim import kernel as K
from hydroarm_sim import pump, valve
from hydroarm_sim.config import load_sim_config
from hydroarm_sim.plant import HydraulicArmPlant
from test.sim.conftest import DT, make_plant, run

RNG = np.random.default_rng(0)


def test_regularised_root_is_a_signed_root_with_a_finite_slope_and_correct_derivative() -> None:
    a = 0.05 * MPA
    for dp in np.concatenate([RNG.uniform(-15, 15, 200) * MPA, [0.0, 1.0, -1.0]]):
        r, dr = K.regularised_root(dp, a)
        assert r == pytest.approx(float(valve.regularised_root(dp, a)), rel=1e-12, abs=1e-12)
        h = 1e-3 * max(abs(dp), a)
        fd = (K.regularised_root(dp + h, a)[0] - K.regularised_root(dp - h, a)[0]) / (2 * h)
        assert dr == pytest.approx(fd, rel=1e-5)
        if abs(dp) > 100 * a:
            assert r == pytest.approx(np.sign(dp) * np.sqrt(abs(dp)), rel=1e-3)
    assert K.regularised_root(0.0, a)[1] == pytest.approx(1.0 / np.sqrt(a))


def test_pump_and_relief_characteristics_match_the_reference_and_their_slopes() -> None:
    p_set, q_max, droop = 12 * MPA, 4e-4, 0.2 * MPA
    for ps in RNG.uniform(0, 15, 200) * MPA:
        q, dq = K.pump_flow(ps, p_set, q_max, droop)
        assert q == pytest.approx(float(pump.pump_flow(ps, p_set, q_max, droop)), rel=1e-9)
        fd = (K.pump_flow(ps + 10, p_set, q_max, droop)[0]
              - K.pump_flow(ps - 10, p_set, q_max, droop)[0]) / 20
        assert dq == pytest.approx(fd, rel=1e-4, abs=1e-15)
        r, dr = K.relief_flow(ps, 13.5 * MPA, 1e-9, 2e4)
        assert r == pytest.approx(float(pump.relief_flow(ps, 13.5 * MPA, 1e-9, 2e4)), rel=1e-9)
    assert K.pump_flow(p_set - 2 * droop, p_set, q_max, droop)[0] == pytest.approx(q_max)
    assert K.pump_flow(p_set + droop, p_set, q_max, droop)[0] < 1e-6 * q_max


def test_compiled_lever_arm_and_stroke_are_eqs_4_and_7(arm) -> None:
    jp = HydraulicArmPlant._joint_parameters(arm, load_sim_config())
    for _ in range(50):
        q = arm.random_configuration(RNG)
        gamma = arm.velocity_ratios(q)
        lengths = arm.cylinder_lengths(q) - arm.cylinder_lengths(arm.lower)
        for i in range(7):
            g, s = K.lever_and_stroke(q[i], bool(jp.linear[i]), jp.b[i], jp.c[i], jp.phi[i],
                                      jp.q_lower[i], jp.length_lower[i])
            assert g == pytest.approx(gamma[i], rel=1e-12)
            assert s == pytest.approx(lengths[i], abs=1e-12)
        # dV_A/dq = Gamma_A = gamma A_1 and dV_B/dq = -gamma A_2, by central differences
        h = 1e-6
        va1, vb1 = K.chamber_volumes(q + h, jp)
        va0, vb0 = K.chamber_volumes(q - h, jp)
        np.testing.assert_allclose((va1 - va0) / (2 * h), gamma * arm.cylinders.area_extend,
                                   rtol=1e-6)
        np.testing.assert_allclose((vb1 - vb0) / (2 * h), -gamma * arm.cylinders.area_retract,
                                   rtol=1e-6)


def test_spool_discretisation_is_exact_for_a_held_command() -> None:
    """Second order: x(t) under a step u from rest has the closed form of a damped oscillator."""
    w, z, h = 2 * np.pi * 40.0, 0.7, 2.5e-4
    phi, gam = valve.spool_transition("second_order", 40.0, 0.7, h)
    x = np.zeros(2)
    wd = w * np.sqrt(1 - z * z)
    for k in range(1, 200):
        x = phi @ x + gam * 1.0
        t = k * h
        exact = 1 - np.exp(-z * w * t) * (np.cos(wd * t) + z / np.sqrt(1 - z * z) * np.sin(wd * t))
        assert x[0] == pytest.approx(exact, abs=1e-12)
    phi, gam = valve.spool_transition("first_order", 40.0, 0.7, h)
    assert phi[0, 0] == pytest.approx(np.exp(-w * h))
    assert gam[0] == pytest.approx(1 - np.exp(-w * h))


def test_halving_the_substep_barely_changes_a_run(sim_config) -> None:
    """The 0.25 ms sub-step is converged: 0.125 ms moves the joints < 0.05 deg over 1 s."""
    cmds = [np.array([0.3, 0.5, -0.4, -0.5, 0.6, 0.4, 0.5])] * 50 + [np.zeros(7)] * 50
    base = run(make_plant(sim_config), cmds)[-1]
    fine = run(make_plant(sim_config, numerics={"substep": 1.25e-4}), cmds)[-1]
    assert np.abs(np.degrees(base.q - fine.q)).max() < 0.05
    assert abs(base.energy - fine.energy) < 0.01 * base.energy
    assert DT / sim_config.numerics.substep == pytest.approx(40.0)
