"""One short lock-step run recorded to a bag, by the node graph in either form.

`lockstep_bag(out, domain, form)`: bag_recorder, target_generator, the chain (form "separate":
planner, flow_optimizer and valve_controller processes; "composed": one control_chain process)
and sim_plant on loopback; Section 4.3's supply, anti-saturation flow optimisation, the circle
from 0.3 s for 1.5 s, 2 s of sim time (201 steps). `RUN` holds the same run's settings for
the in-process runner.
"""

from __future__ import annotations

from pathlib import Path

from hydroarm_control.experiments.launch import LaunchPlan, NodeSpec, launch

METHOD = "anti_saturation_flow_optimization"
RUN = dict(duration_s=2.0, target_start_s=0.3, target_duration_s=1.5, method=METHOD,
           q_max_lpm=17.0, q_f_lpm=15.0)
SIM = {"use_sim_time": True}
OPTIMIZER = {"method": METHOD, "q_max_lpm": 17.0, "q_f_lpm": 15.0,
             "optimal_time_budget_ms": 0.0}


# As the experiments: no step goes by before the target schedule is in (docs/lockstep.md).
PLANNER = {"expect_targets": True}


def chain_nodes(form: str) -> tuple[NodeSpec, ...]:
    if form == "separate":
        return (NodeSpec("planner", {**SIM, **PLANNER}),
                NodeSpec("flow_optimizer", {**SIM, **OPTIMIZER}),
                NodeSpec("valve_controller", SIM))
    if form == "composed":
        # the recorder is matched to every output before the first answer (as in the
        # experiments: hydroarm_control.experiments.graph.OBSERVERS)
        return (NodeSpec("control_chain", {**SIM, "planner:wait_for_observers": 1,
                                           **{f"planner:{k}": v for k, v in PLANNER.items()},
                                           **{f"flow_optimizer:{k}": v
                                              for k, v in OPTIMIZER.items()}}),)
    raise ValueError(form)


def lockstep_bag(out: Path, domain: int, form: str) -> Path:
    subscribers = 4 if form == "separate" else 2  # joint_states: the chain and the recorder
    nodes = (
        NodeSpec("bag_recorder", {**SIM, "output": str(out / "bag")}),
        NodeSpec("target_generator", {**SIM, "start_time_s": 0.3, "duration_s": 1.5,
                                      "wait_for_subscribers": 2}),  # planner and recorder
        *chain_nodes(form),
        NodeSpec("sim_plant", {**SIM, "duration_s": 2.0, "wait_for_subscribers": subscribers,
                               "q_max_lpm": 17.0}),
    )
    launch(LaunchPlan(form, nodes, "sim_plant", "bag_recorder", out / "logs", 300.0),
           domain_id=domain)
    return out / "bag"
