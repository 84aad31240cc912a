"""config/nodes.yaml is a valid rcl params file whose every key is a declared parameter of its
node, and every node starts on it (values as written)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from hydroarm_control.nodes.flow_optimizer import FlowOptimizerNode
from hydroarm_control.nodes.planner import PlannerNode
from hydroarm_control.nodes.sim_plant import SimPlantNode
from hydroarm_control.nodes.target_generator import TargetGeneratorNode
from hydroarm_control.nodes.valve_controller import ValveControllerNode
from test.nodes.harness import ros_session

pytestmark = pytest.mark.ros

PARAMS = Path(__file__).resolve().parents[2] / "config" / "nodes.yaml"
NODES = {"target_generator": TargetGeneratorNode, "planner": PlannerNode,
         "flow_optimizer": FlowOptimizerNode, "valve_controller": ValveControllerNode,
         "sim_plant": SimPlantNode}


def test_every_node_starts_on_the_params_file_and_knows_every_key() -> None:
    data = yaml.safe_load(PARAMS.read_text())
    assert set(data) == {f"/**/{name}" for name in NODES}  # any namespace (docs/nodes.md)
    with ros_session() as ros:
        for name, cls in NODES.items():
            node = cls(context=ros.context,
                       cli_args=["--ros-args", "--params-file", str(PARAMS)])
            try:
                assert node.get_namespace() == "/hydroarm"
                for key, value in data[f"/**/{name}"]["ros__parameters"].items():
                    assert node.has_parameter(key), f"{name}: {key} is not a parameter"
                    got = node.get_parameter(key).value
                    if isinstance(value, float):
                        assert math.isclose(got, value), (name, key, got, value)
                    else:
                        assert got == value, (name, key, got, value)
            finally:
                node.destroy_node()


def test_docs_list_every_parameter_of_every_node() -> None:
    import importlib

    text = (PARAMS.parents[1] / "docs" / "nodes.md").read_text()
    sections = text.split("#### ")
    for name, cls in NODES.items():
        section = next(s for s in sections if s.startswith(name + "\n"))
        specs = importlib.import_module(cls.__module__).parameter_specs()
        missing = [s.name for s in specs if f"`{s.name}`" not in section]
        assert not missing, f"docs/nodes.md, {name}: {missing} not documented"
