"""The shipped launch files, read by hydroarm-launch's parser (ROS-free): what each starts, with
which ROS arguments, under each option. The expectations are written from the node graph
(docs/nodes.md) and the config, not from the parser's output."""

from __future__ import annotations

from pathlib import Path

import pytest

from hydroarm_control.launcher import LaunchError, load_plan, parse_arguments
from hydroarm_control.model import load_config
from hydroarm_control.model.config import config_dir

SHARE = Path(__file__).resolve().parents[2]
NODES_YAML = str(config_dir() / "nodes.yaml")
CHAIN = ("target_generator", "planner", "flow_optimizer", "valve_controller")


def by_exec(plan) -> dict:
    return {n.executable: n for n in plan.nodes}


def params(node) -> dict[str, str]:
    return dict(node.params)


def test_the_simulated_arm_is_the_five_nodes_on_sim_time_in_the_default_namespace() -> None:
    plan = load_plan("sim.launch.xml")
    nodes = by_exec(plan)
    assert sorted(nodes) == sorted((*CHAIN, "sim_plant"))
    for name, node in nodes.items():
        assert node.name == name and node.namespace == "/hydroarm", name
        assert Path(node.params_files[0]) == Path(NODES_YAML), name
        assert params(node)["use_sim_time"] == "true", name
        assert ("/clock", "/clock") in node.remaps, name
    # the launch defaults are the config's
    assert params(nodes["flow_optimizer"])["method"] == load_config().resolution.method
    assert params(nodes["sim_plant"])["real_time_factor"] == "1.0"
    cmd = nodes["planner"].ros_arguments()
    assert cmd[:5] == ["--ros-args", "-r", "__node:=planner", "-r", "__ns:=/hydroarm"]


def test_namespace_method_rate_and_clock_arguments_reach_every_node() -> None:
    plan = load_plan("sim.launch.xml", parse_arguments([
        "namespace:=arm2", "method:=pseudo_inverse", "real_time_factor:=0.0",
        "clock:=/arm2/clock"]))
    nodes = by_exec(plan)
    assert {n.namespace for n in plan.nodes} == {"/arm2"}  # relative made absolute
    assert params(nodes["flow_optimizer"])["method"] == "pseudo_inverse"
    assert params(nodes["sim_plant"])["real_time_factor"] == "0.0"
    assert all(("/clock", "/arm2/clock") in n.remaps for n in plan.nodes)
    assert plan.arguments["namespace"] == "arm2"


def test_composed_runs_control_chain_instead_of_the_three_chain_processes() -> None:
    plan = load_plan("sim.launch.xml", {"composed": "true", "method": "optimal"})
    nodes = by_exec(plan)
    assert sorted(nodes) == ["control_chain", "sim_plant", "target_generator"]
    chain = nodes["control_chain"]
    assert chain.name is None  # a __node remap would rename all three nodes of the process
    assert chain.ros_args == ("-p", "flow_optimizer:method:=optimal")
    assert params(chain)["use_sim_time"] == "true"


def test_record_adds_the_recorder_with_the_bag_directory() -> None:
    assert "bag_recorder" not in by_exec(load_plan("sim.launch.xml"))
    rec = by_exec(load_plan("sim.launch.xml", {"record": "true", "bag": "/tmp/x"}))[
        "bag_recorder"]
    assert params(rec)["output"] == "/tmp/x" and rec.namespace == "/hydroarm"
    # an empty bag name is passed as an empty string (the recorder picks bags/run_DATE_TIME)
    rec = by_exec(load_plan("sim.launch.xml", {"record": "True"}))["bag_recorder"]
    assert "output:=''" in rec.ros_arguments()


def test_the_real_arm_is_the_managed_bridge_and_the_chain_on_wall_time() -> None:
    plan = load_plan("real.launch.xml", {"record": "1", "bag": "b"})
    nodes = by_exec(plan)
    assert sorted(nodes) == sorted((*CHAIN, "hardware_bridge", "bag_recorder"))
    bridge = nodes["hardware_bridge"]
    assert Path(bridge.params_files[0]) == config_dir() / "bridge.yaml"
    assert params(bridge)["autostart"] == "false"  # managed unless asked
    for name in CHAIN:
        assert params(nodes[name])["use_sim_time"] == "false", name
    assert "use_sim_time" not in params(nodes["bag_recorder"])
    auto = by_exec(load_plan("real.launch.xml", {"autostart": "true", "composed": "true"}))
    assert params(auto["hardware_bridge"])["autostart"] == "true"
    assert "control_chain" in auto and "planner" not in auto


def test_every_file_a_launch_file_names_exists(tmp_path: Path) -> None:
    for name in ("sim.launch.xml", "real.launch.xml", "chain.launch.xml"):
        for node in load_plan(name).nodes:
            for f in node.params_files:
                assert Path(f).is_file(), (name, f)


@pytest.mark.parametrize("text,match", [
    ('<launch><let name="x" value="1"/></launch>', "<let> is not in"),
    ('<launch><arg name="a"/></launch>', "'a' is required"),
    ('<launch><node pkg="hydroarm" exec="planner" if="maybe"/></launch>', "expected true or"),
    ('<launch><node pkg="hydroarm" exec="planner" respawn="true"/></launch>', "respawn"),
    ('<launch><node pkg="hydroarm" exec="$(var nope)"/></launch>', "no such argument"),
    ('<launch><node pkg="hydroarm" exec="$(command ls)"/></launch>', "not in hydroarm"),
    ('<robot/>', "expected <launch>"),
])
def test_outside_the_subset_is_one_clear_error(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "x.launch.xml"
    path.write_text(text)
    with pytest.raises(LaunchError, match=match):
        load_plan(path)


def test_arguments_are_checked() -> None:
    with pytest.raises(LaunchError, match="unknown argument"):
        load_plan("sim.launch.xml", {"namspace": "/x"})
    with pytest.raises(LaunchError, match="name:=value"):
        parse_arguments(["namespace=/x"])
    with pytest.raises(LaunchError, match="not one of the shipped"):
        load_plan("nope.launch.xml")


def test_the_files_are_installed_by_setup_py() -> None:
    text = (SHARE / "setup.py").read_text()
    assert '"launch/*.launch.xml"' in text and "share/{PACKAGE}/launch" in text
    assert sorted(p.name for p in (SHARE / "launch").glob("*.launch.xml")) == [
        "chain.launch.xml", "real.launch.xml", "sim.launch.xml"]
