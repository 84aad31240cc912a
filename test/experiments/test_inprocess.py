"""The in-process lock-step runner (plant + composed chain + target core, no DDS).

Its results are checked against what they must be independently of the chain: the plant
replayed with the recorded valve commands gives the recorded states bit for bit (the lock-step
wiring: step k's command moves state k), the endpoint path is the DH forward kinematics of the
measured joints, the target is eq 36 inside its window, teleop moves the endpoint in the
commanded direction and stops it after the timeout; and its bag against the node graph's bag of
the same run, message by message.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hydroarm_control.chain.composed import ChainParameters
from hydroarm_control.experiments.inprocess import InProcessRun, run_inprocess
from hydroarm_control.model import LPM, ArmModel
from hydroarm_sim.plant import HydraulicArmPlant
from test.bag_equality import assert_same_bags
from test.chain_runs import RUN, lockstep_bag
from test.nodes.reference import dh_tool_position, eq36


@pytest.fixture(scope="module")
def circle_run(tmp_path_factory: pytest.TempPathFactory):
    bag = tmp_path_factory.mktemp("inprocess") / "bag"
    return run_inprocess(InProcessRun(bag=bag, **RUN))  # type: ignore[arg-type]


def test_one_row_per_step_on_the_10_ms_grid(circle_run) -> None:
    assert circle_run.steps == 201
    np.testing.assert_allclose(circle_run.t, np.arange(201) * 0.01, atol=1e-12)
    assert circle_run.counters["valve_controller"]["steps"] == 201
    assert circle_run.counters["sim_plant"]["steps"] == 200
    assert circle_run.counters["sim_plant"]["timeouts"] == 0


def test_replaying_the_valve_commands_through_a_fresh_plant_gives_the_same_states(
        circle_run, arm: ArmModel) -> None:
    plant = HydraulicArmPlant.from_config()
    plant.set_supply(q_max=17.0 * LPM, pressure=plant.pressure_setpoint)
    state = plant.reset(np.array(arm.config.planner.start_joints))
    for k in range(circle_run.steps):
        np.testing.assert_array_equal(state.measured.q, circle_run.q[k], err_msg=f"step {k}")
        state = plant.step(circle_run.valve[k], 0.01)
    moved = np.linalg.norm(circle_run.endpoint[-1] - circle_run.endpoint[0])
    assert moved > 0.02  # the arm really went somewhere


def test_endpoint_is_the_dh_forward_kinematics_and_the_target_is_eq36_in_its_window(
        circle_run, arm: ArmModel) -> None:
    cfg = arm.config
    c = cfg.planner.circle
    for k in range(0, circle_run.steps, 7):
        np.testing.assert_allclose(circle_run.endpoint[k], dh_tool_position(cfg, circle_run.q[k]),
                                   atol=1e-9)
        t = circle_run.t[k]
        if 0.3 - 1e-9 <= t <= 1.8 + 1e-9:
            np.testing.assert_allclose(circle_run.target[k],
                                       eq36(c.center, c.radius, c.omega, t - 0.3), atol=1e-12)
        else:
            assert np.all(np.isnan(circle_run.target[k]))
            np.testing.assert_array_equal(circle_run.ee_velocity_cmd[k], np.zeros(3))
    # the supply settings reached the plant and the optimizer: Q_max 17 L/min is exceeded by
    # the demand before correction on some steps, never by the measured pump flow
    assert circle_run.saturated.any()
    assert np.max(circle_run.pump_flow) <= 17.0 * LPM * (1 + 1e-6)


def test_teleop_moves_the_endpoint_in_the_commanded_direction_then_stops(arm: ArmModel
                                                                        ) -> None:
    v = np.array([0.0, 0.06, 0.04])
    run = run_inprocess(InProcessRun(duration_s=2.0, no_target=True, method="pseudo_inverse",
                                     teleop=lambda t: v if 0.1 <= t < 1.0 else None))
    k0, k1 = int(0.4 / 0.01), int(1.0 / 0.01)
    moved = run.endpoint[k1] - run.endpoint[k0]
    cos = moved @ v / (np.linalg.norm(moved) * np.linalg.norm(v))
    assert cos > 0.95, moved
    assert np.linalg.norm(moved) == pytest.approx(0.6 * np.linalg.norm(v), rel=0.3)
    # after the last twist (t = 0.99 s) the planner keeps it for the 0.2 s stream timeout (a
    # twist every step), then ramps to zero at planner.max_acceleration_m_s2
    t_stop = 0.99 + 0.2 + np.linalg.norm(v) / arm.config.planner.max_acceleration
    after = run.t > t_stop + 0.011
    np.testing.assert_array_equal(run.ee_velocity_cmd[after], 0.0)
    assert run.counters["planner"]["teleop_timeouts"] == 1
    late = run.endpoint[run.t > 1.7]
    assert np.ptp(late, axis=0).max() < 0.003  # stopped


def test_a_path_function_and_chain_parameters_are_used(arm: ArmModel) -> None:
    x0 = arm.tool_position(np.array(arm.config.planner.start_joints))
    line = lambda t: x0 + np.array([0.0, 0.05 * t, 0.0])  # noqa: E731
    run = run_inprocess(InProcessRun(duration_s=1.0, target=line, method="pseudo_inverse",
                                     chain=ChainParameters(k_v=5.0)))
    np.testing.assert_allclose(run.target[50], line(0.5), atol=1e-12)
    # eq 37 with the k_v given: xdot = k_v (x_t - x_c)
    np.testing.assert_allclose(run.ee_velocity_cmd[50],
                               5.0 * (line(0.5) - run.endpoint[50]), atol=1e-9)


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.flaky(reruns=1)  # start-up discovery under heavy load (test_control_chain.py)
def test_the_in_process_bag_equals_the_node_graphs_bag(circle_run, tmp_path: Path) -> None:
    from test.nodes.harness import quiet_domain_environment

    domain = int(quiet_domain_environment()["ROS_DOMAIN_ID"])
    graph = lockstep_bag(tmp_path, domain, "separate")
    compared = assert_same_bags(graph, circle_run.bag)
    # twelve topics at each of the 201 steps (nine + the numeric twins hps_values, joint_flows,
    # flow_values), 151 target points (0.3 s .. 1.8 s), the schedule
    assert compared == 201 * 12 + 151 + 1
