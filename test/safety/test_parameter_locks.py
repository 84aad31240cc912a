"""Run-time parameter locks on every executable (issue 12, item 4), through the parameter service.

Today `use_sim_time` can be set at run time on every node, hardware_bridge included (which
refuses it at start-up): its states were then stamped 0 and commands stamped 0 were forwarded.
Now a run-time change of `use_sim_time` is refused on every node with the reason, and so is
every parameter read at start-up only; flow_optimizer's `method`, meant to change, still does.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from test.nodes.harness import chain, ros_session

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.flaky(reruns=1)]

# executable -> (start parameters, one parameter read at start-up and a new value for it)
NODES: dict[str, tuple[dict[str, object], str, object]] = {
    "target_generator": ({}, "start_time_s", 5.0),
    "planner": ({}, "teleop_timeout_s", 5.0),
    "flow_optimizer": ({}, "control_period_s", 0.02),
    "valve_controller": ({}, "stale_timeout_s", 5.0),
    "sim_plant": ({"duration_s": 0.0}, "control_period_s", 0.02),
    "hardware_bridge": ({"local_port": 0, "peer_port": 1}, "command_timeout_s", 5.0),
    "bag_recorder": ({}, "flush_period_s", 0.5),
}


def test_use_sim_time_and_start_up_parameters_are_refused_at_run_time_with_a_reason(
        tmp_path: Path) -> None:
    with chain(tmp_path) as procs, ros_session(procs.domain) as ros:
        probe = ros.probe()
        for name, (params, _key, _value) in NODES.items():
            if name == "bag_recorder":
                params = {"output": str(tmp_path / "bag")}
            procs.start(name, params)
        results: dict[str, list[tuple[bool, str]]] = {}
        try:
            for name, (_params, key, value) in NODES.items():
                client = AsyncParameterClient(probe.node, f"/hydroarm/{name}")  # default ns
                assert client.wait_for_services(timeout_sec=30.0), f"{name}\n{procs.logs()}"
                got = []
                for param in (Parameter("use_sim_time", value=True),
                              Parameter(key, value=value)):
                    future = client.set_parameters([param])
                    probe.wait_until(future.done, 10.0, f"{name} set {param.name}")
                    r = future.result().results[0]
                    got.append((r.successful, r.reason))
                future = client.get_parameters(["use_sim_time"])
                probe.wait_until(future.done, 10.0, f"{name} get use_sim_time")
                got.append((future.result().values[0].bool_value, ""))
                results[name] = got
            client = AsyncParameterClient(probe.node, "/hydroarm/flow_optimizer")
            future = client.set_parameters([Parameter("method", value="pseudo_inverse")])
            probe.wait_until(future.done, 10.0, "flow_optimizer set method")
            method_ok = future.result().results[0].successful
        except AssertionError as err:
            raise AssertionError(f"{err}\n{procs.logs()}") from None
        logs = {n: procs.log(n) for n in NODES}
    for name, ((sim_ok, sim_why), (key_ok, key_why), (sim_now, _)) in results.items():
        assert not sim_ok and "use_sim_time cannot change at run time" in sim_why, (name, sim_why)
        assert sim_now is False, name  # still on wall time
        assert not key_ok and key_why, (name, key_why)
        assert "refused a run-time change of use_sim_time" in logs[name] or \
            name == "bag_recorder", name  # (the recorder has no /rosout; stderr is enough)
    assert method_ok
