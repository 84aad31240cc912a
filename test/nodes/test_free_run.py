"""sim_plant with lockstep:=false free-runs on a wall timer at the control rate and applies the
newest valve command of the chain (in-process, sim time)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from rosgraph_msgs.msg import Clock

from hydroarm_control.nodes.flow_optimizer import FlowOptimizerNode
from hydroarm_control.nodes.planner import PlannerNode
from hydroarm_control.nodes.sim_plant import SimPlantNode
from hydroarm_control.nodes.target_generator import TargetGeneratorNode
from hydroarm_control.nodes.valve_controller import ValveControllerNode
from hydroarm_msgs_py import topics
from hydroarm_msgs_py.convert import clock_from_msg
from test.nodes.harness import ros_session

pytestmark = pytest.mark.ros


def test_free_run_keeps_wall_time_pace_and_applies_the_chains_commands() -> None:
    sim = {"use_sim_time": True}
    with ros_session() as ros:
        for cls, extra in ((TargetGeneratorNode, {"start_time_s": 0.1}), (PlannerNode, {}),
                           (FlowOptimizerNode, {}), (ValveControllerNode, {})):
            ros.add(cls(**ros.kwargs(**sim, **extra)))
        plant = SimPlantNode(**ros.kwargs(**sim, lockstep=False, wait_for_subscribers=3))
        applied: list[np.ndarray] = []
        step = plant.plant.step

        def recording_step(u, dt):  # type: ignore[no-untyped-def]
            applied.append(np.array(u, dtype=float))
            return step(u, dt)

        plant.plant.step = recording_step
        ros.add(plant)
        probe = ros.probe()
        clock = probe.subscribe(topics.CLOCK, Clock)
        probe.wait_until(lambda: len(probe.get(clock)) > 0, 30.0, "the first /clock")
        t0_wall, t0_sim = time.monotonic(), clock_from_msg(probe.get(clock)[-1])
        time.sleep(2.0)
        wall = time.monotonic() - t0_wall
        sim_s = (clock_from_msg(probe.get(clock)[-1]) - t0_sim) * 1e-9
        u = np.array(applied)
    # Paced by the wall timer: never faster than real time, and not far behind it.
    assert 0.4 * wall < sim_s <= wall + 0.05, (sim_s, wall)
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= 1.0)
    assert np.count_nonzero(np.any(u != 0.0, axis=1)) > 20  # the chain's commands reached it
    assert plant.stepper.counters["rejected"] == 0
