"""Every parameter the experiments pass to a node is one that node declares, with the protocol's
values in the node's units."""

from __future__ import annotations

import importlib
import importlib.metadata
import json
import math
import re
from pathlib import Path

import pytest

from hydroarm_control.experiments.graph import ALL_NODES, RECORDER, launch_plan, node_parameters
from hydroarm_control.experiments.protocol import load_protocols


def _module(executable: str):
    (ep,) = [e for e in importlib.metadata.entry_points(group="console_scripts")
             if e.name == executable]
    return importlib.import_module(ep.value.split(":")[0])


def _declared(executable: str) -> set[str]:
    mod = _module(executable)
    if hasattr(mod, "parameter_specs"):
        return {s.name for s in mod.parameter_specs()} | {"use_sim_time"}
    # the recorder declares inline: p("name", ...) and a loop over ("method", "protocol", "run")
    src = Path(mod.__file__).read_text()
    names = set(re.findall(r'\bp\("([a-z_]+)"', src))
    for group in re.findall(r'for k in \(([^)]*)\)', src):
        names |= set(re.findall(r'"([a-z_]+)"', group))
    return names | {"use_sim_time"}


@pytest.mark.parametrize("node", ALL_NODES)
def test_every_parameter_passed_is_declared_by_the_node(node: str, tmp_path: Path) -> None:
    for protocol in load_protocols(quick=True):
        for run in protocol.runs:
            params = node_parameters(protocol, run, tmp_path / "bag")[node]
            unknown = set(params) - _declared(node)
            assert not unknown, f"{node} does not declare {sorted(unknown)}"


def test_the_run_parameters_carry_the_protocol(tmp_path: Path) -> None:
    p43 = [p for p in load_protocols() if p.name == "section_4_3"][0]
    unlimited = [r for r in p43.runs if r.role == "unsaturated"][0]
    params = node_parameters(p43, unlimited, tmp_path / "bag")
    assert params["sim_plant"]["q_max_lpm"] == pytest.approx(62.0)
    assert params["flow_optimizer"]["q_max_lpm"] == pytest.approx(62.0)
    assert params["flow_optimizer"]["q_f_lpm"] == pytest.approx(15.0)
    assert params["flow_optimizer"]["method"] == "pseudo_inverse"
    assert params["sim_plant"]["supply_pressure_mpa"] == pytest.approx(12.0)
    assert params["sim_plant"]["start_joints_deg"] == pytest.approx([0, -30, 0, 60, 0, 0, 0])
    assert params["target_generator"]["start_time_s"] == 10.0
    assert params["target_generator"]["duration_s"] == 30.0
    assert params["sim_plant"]["duration_s"] >= 40.0
    info = json.loads(params[RECORDER]["run_info"])
    assert info["window"] == [10.0, 40.0] and info["reference"] == "section_4_2/pseudo_inverse"
    assert all(v["use_sim_time"] is True for v in params.values())
    plan = launch_plan(p43, unlimited, tmp_path / "bag", tmp_path / "log")
    assert [n.executable for n in plan.nodes][0] == RECORDER  # recorder first
    assert [n.executable for n in plan.nodes][-1] == "sim_plant"  # plant last
    assert plan.timeout > p43.sim_end and math.isfinite(plan.timeout)


def test_the_chain_is_composed_but_for_one_cross_check_run(tmp_path: Path) -> None:
    from hydroarm_control.experiments.graph import COMPOSED, COMPOSED_NODES, chain_form
    from hydroarm_control.nodes.control_chain import chain_parameter_specs

    forms = {}
    for protocol in load_protocols() + load_protocols(quick=True):
        for run in protocol.runs:
            plan = launch_plan(protocol, run, tmp_path / "bag", tmp_path / "log")
            exes = [n.executable for n in plan.nodes]
            forms[(protocol.name, run.name)] = chain_form(protocol, run)
            info = json.loads(dict(plan.nodes[0].parameters)["run_info"])
            assert info["chain"] == forms[(protocol.name, run.name)]
            plant = dict(plan.nodes[-1].parameters)
            if forms[(protocol.name, run.name)] == "separate":
                assert COMPOSED not in exes and set(COMPOSED_NODES) <= set(exes)
                assert plant["wait_for_subscribers"] is True  # three chain nodes + recorder
                continue
            assert exes == [RECORDER, "target_generator", COMPOSED, "sim_plant"]
            assert plant["wait_for_subscribers"] == 2  # the chain's planner + the recorder
            # every composed parameter is addressed to a node that declares it, with the
            # value the separate node would get
            separate = node_parameters(protocol, run, tmp_path / "bag")
            composed = dict(plan.nodes[2].parameters)
            # control_chain's own: the first answer waits for the recorder (one observer)
            assert composed.pop("planner:wait_for_observers") == 1
            assert "wait_for_observers" in {s.name for s in chain_parameter_specs()}
            for key, value in composed.items():
                if key == "use_sim_time":
                    continue
                node, name = key.split(":")
                assert name in _declared(node), key
                assert separate[node][name] == value
    from hydroarm_control.experiments import graph

    assert graph.COMPOSED_BY_DEFAULT
    assert sorted(k for k, f in forms.items() if f == "separate") == [
        ("section_4_2", "pseudo_inverse"), ("section_4_2_quick", "pseudo_inverse")]


def test_the_composed_form_is_still_planned_when_asked_for(tmp_path: Path) -> None:
    from hydroarm_control.experiments.graph import COMPOSED

    protocol = load_protocols(quick=True)[0]
    plan = launch_plan(protocol, protocol.runs[0], tmp_path / "bag", tmp_path / "log",
                       form="composed")
    assert [n.executable for n in plan.nodes] == [RECORDER, "target_generator", COMPOSED,
                                                  "sim_plant"]
    assert dict(plan.nodes[-1].parameters)["wait_for_subscribers"] == 2
