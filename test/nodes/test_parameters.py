"""The nodes' parameter schema (config/parameters.yaml, hydroarm_control.nodes.parameters):
declarations, ranges and docs/nodes.md's tables all come from it; values are read through
public rclpy API; a run-time set is validated on-set and applied post-set."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter

from hydroarm_control.model import load_config
from hydroarm_control.model.errors import ConfigError
from hydroarm_control.nodes.flow_optimizer import FlowOptimizerNode
from hydroarm_control.nodes.hardware_bridge import HardwareBridgeNode
from hydroarm_control.nodes.parameters import (
    config_value,
    load_schema,
    parse_schema,
    render_docs,
)
from hydroarm_control.nodes.planner import PlannerNode
from hydroarm_control.nodes.sim_plant import SimPlantNode
from hydroarm_control.nodes.target_generator import TargetGeneratorNode
from hydroarm_control.nodes.valve_controller import ValveControllerNode
from hydroarm_control.resolution import methods
from test.nodes.harness import ros_session

ROOT = Path(__file__).resolve().parents[2]
NODES = {"target_generator": TargetGeneratorNode, "planner": PlannerNode,
         "flow_optimizer": FlowOptimizerNode, "valve_controller": ValveControllerNode,
         "sim_plant": SimPlantNode, "hardware_bridge": HardwareBridgeNode}


def test_docs_parameter_tables_are_the_ones_the_schema_generates() -> None:
    # In a fresh process: the tables list the registered methods, and tests here register more.
    done = subprocess.run([sys.executable, "scripts/node_parameters_doc.py", "--check"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr + done.stdout


def test_rendering_replaces_exactly_the_marked_tables() -> None:
    text = (ROOT / "docs" / "nodes.md").read_text()
    schema = load_schema()
    stale = text.replace("| `k_v` | (cfg planner.k_v) |", "| `k_v` | 2.0 |")
    assert stale != text
    fresh = render_docs(stale, schema)
    assert "| `k_v` | 2.0 |" not in fresh and "| `k_v` | (cfg planner.k_v) |" in fresh
    assert render_docs(fresh, schema) == fresh  # idempotent
    with pytest.raises(ConfigError, match="planner"):
        render_docs(text.replace("<!-- parameters: planner", "<!-- planner"), schema)


def test_the_schema_covers_exactly_the_documented_nodes() -> None:
    assert set(load_schema().nodes) == set(NODES) | {"bag_recorder"}


@pytest.mark.ros
def test_the_recorder_declares_its_schema_entries_and_refuses_a_bad_one(tmp_path: Path
                                                                        ) -> None:
    from hydroarm_control.bags.recording import DEFAULT_EXTRA_TOPICS
    from hydroarm_control.nodes.bag_recorder import BagRecorder
    from hydroarm_control.nodes.parameters import ParameterError

    specs = load_schema().specs("bag_recorder", None)
    with ros_session() as ros:
        node = BagRecorder(**ros.kwargs(output=str(tmp_path / "bag")))
        try:
            declared = set(node.get_parameters_by_prefix("")) - {
                "use_sim_time", "start_type_description_service"}
            assert declared == {s.name for s in specs}
            for name in ("topics", "extra_topics", "exclude_topics"):  # typed though empty
                assert node.describe_parameter(name).type == \
                    ParameterType.PARAMETER_STRING_ARRAY
            assert tuple(node.get_parameter("extra_topics").value) == DEFAULT_EXTRA_TOPICS
            result = node.set_parameters([Parameter("qos_depth", value=5)])[0]
            assert not result.successful  # read once: refused at run time
        finally:
            node.close()
            node.destroy_node()
        # a list of topics given for an empty default (rclpy types [] as a byte array, so
        # this override once stopped the recorder with InvalidParameterTypeException)
        node = BagRecorder(**ros.kwargs(output=str(tmp_path / "explicit"),
                                        topics=["/hydroarm/joint_states"]))
        try:
            assert node.filter.explicit == ("/hydroarm/joint_states",)
        finally:
            node.close()
            node.destroy_node()
        with pytest.raises(ParameterError, match="compression"):
            BagRecorder(**ros.kwargs(output=str(tmp_path / "bad"), compression="gzip"))
        assert not (tmp_path / "bad").exists()  # refused before anything is written


def test_config_defaults_are_the_raw_yaml_values_in_the_keys_units() -> None:
    # Independent of the loader: config/hydroarm.yaml read as plain YAML, in its own units.
    raw = yaml.safe_load((ROOT / "config" / "hydroarm.yaml").read_text())
    cfg = load_config()
    schema = load_schema()
    checked = 0
    for entries in schema.nodes.values():
        for e in entries:
            if not isinstance(e.default, dict) or "cfg" not in e.default:
                continue
            key = e.default["cfg"]
            node = raw
            for part in key.split("."):
                node = node[part]
            got = config_value(cfg, key)
            if isinstance(node, list):
                assert got == pytest.approx(node, rel=1e-12), key
            elif isinstance(node, (int, float)) and not isinstance(node, bool):
                assert got == pytest.approx(node, rel=1e-12), key
            else:
                assert got == node, key
            checked += 1
    assert checked >= 15


def test_bridge_defaults_are_config_bridge_yaml_values() -> None:
    raw = yaml.safe_load((ROOT / "config" / "bridge.yaml").read_text())
    section = raw["/**/hardware_bridge"]["ros__parameters"]
    from hydroarm_control.nodes.hardware_bridge import parameter_specs

    specs = {s.name: s for s in parameter_specs()}
    assert set(section) <= set(specs)
    for key, value in section.items():
        assert specs[key].default == value, key
        assert type(specs[key].default) is (float if specs[key].lo is not None and
                                              isinstance(specs[key].lo, float) else
                                              type(value)), key


def test_a_malformed_schema_is_refused_naming_the_key() -> None:
    good = {"default": 1.0, "description": "x"}
    with pytest.raises(ConfigError, match=r"nodes\.n\.p"):
        parse_schema({"nodes": {"n": {"p": {**good, "rnage": [0, 1]}}}})
    with pytest.raises(ConfigError, match=r"nodes\.n\.p\.range"):
        parse_schema({"nodes": {"n": {"p": {**good, "range": [1.0, 0.0]}}}})
    with pytest.raises(ConfigError, match="shared"):
        parse_schema({"nodes": {"n": {"p": {"shared": "q"}}}})
    with pytest.raises(ConfigError, match="validate"):
        parse_schema({"nodes": {"n": {"p": {**good, "validate": "nothing"}}}})


@pytest.mark.ros
def test_every_node_declares_exactly_its_schema_entries_with_their_descriptors() -> None:
    from hydroarm_control.bridge.config import bridge_parameter_defaults

    cfg = load_config()
    schema = load_schema()
    with ros_session() as ros:
        for name, cls in NODES.items():
            node = cls(**ros.kwargs())
            try:
                specs = schema.specs(name, cfg, bridge_parameter_defaults())
                rclpy_own = {"use_sim_time", "start_type_description_service"}
                declared = set(node.get_parameters_by_prefix("")) - rclpy_own
                assert declared == {s.name for s in specs}, name
                for spec in specs:
                    d = node.describe_parameter(spec.name)
                    assert d.description == spec.description, (name, spec.name)
                    assert d.read_only == spec.read_only, (name, spec.name)
                    value = node.get_parameter(spec.name).value
                    if isinstance(spec.default, float):
                        assert d.type == ParameterType.PARAMETER_DOUBLE
                        assert value == spec.default  # bit for bit: the same computation
                        if spec.lo is not None:
                            r = d.floating_point_range[0]
                            assert (r.from_value, r.to_value) == (spec.lo, spec.hi)
            finally:
                node.destroy_node()


@pytest.mark.ros
def test_an_integer_for_a_float_parameter_becomes_a_read_only_double() -> None:
    with ros_session() as ros:
        node = TargetGeneratorNode(**ros.kwargs(start_time_s=10, center_m=[0, 1, 1]))
        try:
            assert node.get_parameter("start_time_s").type_ == Parameter.Type.DOUBLE
            assert node.get_parameter("start_time_s").value == 10.0
            assert list(node.get_parameter("center_m").value) == [0.0, 1.0, 1.0]
            d = node.describe_parameter("start_time_s")
            assert d.read_only and d.type == ParameterType.PARAMETER_DOUBLE
            assert d.floating_point_range[0].to_value == 1e9
            result = node.set_parameters([Parameter("start_time_s", value=20.0)])[0]
            assert not result.successful
        finally:
            node.destroy_node()


@pytest.mark.ros
def test_a_method_change_is_validated_on_set_and_applied_post_set() -> None:
    with ros_session() as ros:
        node = FlowOptimizerNode(**ros.kwargs(method="pseudo_inverse"))
        try:
            bad = node.set_parameters([Parameter("method", value="teleport")])[0]
            assert not bad.successful
            assert "teleport" in bad.reason and all(m in bad.reason for m in methods())
            assert node.core.method == "pseudo_inverse"
            assert node.get_parameter("method").value == "pseudo_inverse"
            wrong_type = node.set_parameters([Parameter("method", value=3)])[0]
            assert not wrong_type.successful and node.core.method == "pseudo_inverse"
            good = node.set_parameters([Parameter("method", value="flow_optimization")])[0]
            assert good.successful
            assert node.core.method == "flow_optimization"  # applied after the set
            locked = node.set_parameters([Parameter("q_f_lpm", value=10.0)])[0]
            assert not locked.successful
            assert math.isclose(node.get_parameter("q_f_lpm").value,
                                load_config().hydraulics.q_f * 60_000.0)
        finally:
            node.destroy_node()


@pytest.mark.ros
@pytest.mark.parametrize("cls", [FlowOptimizerNode, PlannerNode, ValveControllerNode,
                                 TargetGeneratorNode])
def test_a_node_reads_config_hydroarm_yaml_once(cls, monkeypatch) -> None:
    """Once for the parameters' defaults, the model and the envelope (sim_plant's plant
    builds its own model from its sim config: not counted here)."""
    import hydroarm_control.model.config as config

    reads: list[str] = []
    real = config.read_yaml

    def counting(path):
        reads.append(str(path))
        return real(path)

    monkeypatch.setattr(config, "read_yaml", counting)
    with ros_session() as ros:
        node = cls(**ros.kwargs())
        node.destroy_node()
    assert sum(p.endswith("hydroarm.yaml") for p in reads) == 1, reads
