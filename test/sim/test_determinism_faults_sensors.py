"""Bit-identical runs, scheduled faults, sensor noise and quantisation, config errors."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from hydroarm_control.model import LPM, ArmModel, ConfigError, read_yaml
from hydroarm_sim.config import default_sim_config_path, parse_sim_config
from hydroarm_sim.faults import Fault
from hydroarm_sim.plant import HydraulicArmPlant
from test.sim.conftest import make_plant, run


def _commands(seed: int, steps: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(-0.7, 0.7, size=7) for _ in range(steps)]


def test_two_runs_with_the_same_inputs_are_bit_identical(sim_config) -> None:
    noisy = replace(sim_config.sensors, noise_position=1e-4, noise_pressure=1e4)
    runs = []
    for _ in range(2):
        plant = make_plant(sim_config, sensors={"noise_position": noisy.noise_position,
                                                "noise_pressure": noisy.noise_pressure})
        runs.append(run(plant, _commands(5, 150)))
    for a, b in zip(*runs, strict=True):
        assert a.t == b.t and a.energy == b.energy and a.supply_pressure == b.supply_pressure
        for f in ("q", "qdot", "chamber_pressures", "spool_positions", "valve_flows"):
            assert np.array_equal(getattr(a, f), getattr(b, f))
        assert np.array_equal(a.measured.q, b.measured.q)
        assert np.array_equal(a.measured.chamber_pressures, b.measured.chamber_pressures)


def test_reset_replays_the_same_run(plant) -> None:
    first = run(plant, _commands(6, 50))[-1]
    plant.reset()
    second = run(plant, _commands(6, 50))[-1]
    assert np.array_equal(first.q, second.q) and first.energy == second.energy


def _plant(sim_config, faults):
    return HydraulicArmPlant(ArmModel.from_config(), replace(sim_config, faults=tuple(faults)))


def test_pump_q_max_fault_limits_the_pump_from_its_time(sim_config) -> None:
    plant = _plant(sim_config, [Fault("pump_q_max", 0.5, value=5.0 * LPM)])
    cmd = np.array([0.0, 0.5, 0.0, -0.5, 0.5, 0.0, 0.0])
    states = run(plant, [cmd] * 100)
    before = [s for s in states if s.t <= 0.5 + 1e-9]
    after = [s for s in states if s.t > 0.6]
    assert max(s.pump_flow for s in before) > 10.0 * LPM
    assert all(s.pump_flow <= 5.0 * LPM * (1 + 1e-9) for s in after)
    assert after[-1].faults == ("pump_q_max",) and before[0].faults == ()
    assert after[-1].q_max == 5.0 * LPM


def test_stuck_valve_keeps_its_spool_and_its_joint_whatever_the_command(sim_config) -> None:
    plant = _plant(sim_config, [Fault("stuck_valve", 0.2, joint=3, value=0.0)])
    states = run(plant, [np.full(7, 0.3)] * 80)
    stuck = [s for s in states if s.t > 0.2 + 1e-9]
    assert all(s.spool_positions[3] == 0.0 for s in stuck)
    assert abs(stuck[-1].q[3] - stuck[0].q[3]) < math.radians(0.5)
    assert stuck[-1].q[1] - states[0].q[1] > math.radians(3.0)  # the others still move
    assert "stuck_valve:joint4" in stuck[-1].faults


def test_dead_sensor_freezes_its_reading_while_the_joint_moves(sim_config) -> None:
    plant = _plant(sim_config, [Fault("dead_sensor", 0.1, joint=1, sensor="position"),
                                Fault("dead_sensor", 0.1, sensor="pump_flow", mode="zero")])
    states = run(plant, [np.full(7, 0.3)] * 50)
    dead = [s for s in states if s.t > 0.1 + 1e-9]
    assert len({s.measured.q[1] for s in dead}) == 1
    assert dead[-1].q[1] != dead[0].q[1]
    assert all(s.measured.pump_flow == 0.0 for s in dead) and dead[-1].pump_flow > 0.0
    assert dead[-1].measured.q[2] == dead[-1].q[2]


def test_raised_leakage_makes_the_holding_joint_drift_faster(sim_config) -> None:
    normal = run(make_plant(sim_config), [np.zeros(7)] * 200)
    leaky = run(_plant(sim_config, [Fault("raised_leakage", 0.0, joint=4, value=20.0)]),
                [np.zeros(7)] * 200)
    q0 = normal[0].q[4]
    assert abs(leaky[-1].q[4] - q0) > 5.0 * abs(normal[-1].q[4] - q0)


def test_sensor_noise_is_seeded_gaussian_and_quantisation_snaps_to_the_step(sim_config) -> None:
    std = math.radians(0.01)
    step = math.radians(0.001)
    plant = make_plant(sim_config, sensors={"noise_position": std})
    errors = np.array([s.measured.q - s.q for s in run(plant, [np.zeros(7)] * 300)])
    assert abs(errors.std() - std) < 0.1 * std and abs(errors.mean()) < 0.1 * std
    plant = make_plant(sim_config, sensors={"quant_position": step})
    for s in run(plant, [np.full(7, 0.2)] * 20):
        np.testing.assert_allclose(s.measured.q / step, np.round(s.q / step), atol=1e-6)


@pytest.mark.parametrize("section, key, value, fragment", [
    ("fluid", "bulk_modulus_mpa", -5, "fluid.bulk_modulus_mpa"),
    ("valves", "spool_model", "third_order", "valves.spool_model"),
    ("valves", "rated_flow_lpm", [1, 2], "valves.rated_flow_lpm"),
    ("numerics", "substep_s", 0.5, "numerics.substep_s"),
])
def test_bad_sim_config_names_the_key(section, key, value, fragment) -> None:
    root = read_yaml(default_sim_config_path())
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in root.data.items()}
    data[section][key] = value
    with pytest.raises(ConfigError, match=fragment.replace(".", r"\.")):
        parse_sim_config(type(root)(data, "", "sim.yaml"))


def test_bad_fault_names_the_key() -> None:
    root = read_yaml(default_sim_config_path())
    data = dict(root.data)
    data["faults"] = [{"kind": "stuck_valve", "at_s": 1.0, "joint": "joint9"}]
    with pytest.raises(ConfigError, match=r"faults\[0\]\.joint"):
        parse_sim_config(type(root)(data, "", "sim.yaml"))
