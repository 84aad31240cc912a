"""The node graph of one experiment run: which executables, with which parameters.

Parameter names are the nodes' own (docs/nodes.md); this is the one place that maps a protocol
(SI) onto them. Everything not set here comes from the nodes' defaults, which are the shipped
config: gains, k_v, the mass model, valve sizes and Q_l are the same for every method and run.

The chain runs composed by default: planner, flow_optimizer and valve_controller in one
`control_chain` process (their parameters given per node, `-p flow_optimizer:method:=...`).
One run, `SEPARATE_RUN`, keeps the three separate node processes as a cross-check: both forms
give bit-identical bags in lock-step (test/nodes/test_control_chain.py), so its figures are the
same either way and the separate form stays exercised by `make run`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from hydroarm_control.experiments.errors import ExperimentArgumentError
from hydroarm_control.experiments.launch import LaunchPlan, NodeSpec, ParamValue
from hydroarm_control.experiments.protocol import Protocol, RunSpec
from hydroarm_control.model.config import LPM, MPA, load_config

RECORDER = "bag_recorder"
PLANT = "sim_plant"
CHAIN = ("target_generator", "planner", "flow_optimizer", "valve_controller")
ALL_NODES = (RECORDER, *CHAIN, PLANT)
COMPOSED = "control_chain"  # the executable holding planner, flow_optimizer, valve_controller
COMPOSED_NODES = ("planner", "flow_optimizer", "valve_controller")
# (protocol, run) kept on the separate node processes: the reference run of both protocols.
SEPARATE_RUN = ("section_4_2", "pseudo_inverse")


# Observers control_chain waits for before its first answer (`wait_for_observers`): the
# recorder. Without it a composed run, about 3x real time, outran the recorder's matching of
# control_chain's publishers (2.7 s late: the last 104 of a quick run's 921 valve commands).
OBSERVERS = 1
COMPOSED_BY_DEFAULT = True  # False: every run on the separate node processes


def chain_form(protocol: Protocol, run: RunSpec) -> str:
    """The chain form of a run: "composed" (one control_chain process), but "separate" for
    `SEPARATE_RUN` (the cross-check), or for every run with COMPOSED_BY_DEFAULT off.
    `launch_plan(..., form=...)` runs either form for any run."""
    if not COMPOSED_BY_DEFAULT:
        return "separate"
    return "separate" if (protocol.base_name, run.name) == SEPARATE_RUN else "composed"


def run_info(protocol: Protocol, run: RunSpec) -> dict[str, object]:
    """What the bag's metadata records about the run (`hydroarm-bag info` shows it; `analyse`
    takes its default window from `window`)."""
    return {
        "window": list(protocol.analysis_window),
        "q_max_lpm": round(protocol.run_q_max(run) / LPM, 6),
        "q_f_lpm": round(protocol.q_f / LPM, 6),
        "supply_pressure_mpa": protocol.supply_pressure / MPA,
        "algorithm_start_s": protocol.algorithm_start,
        "algorithm_end_s": protocol.algorithm_end,
        "reference": f"{protocol.reference.protocol}/{protocol.reference.run}",
        # issue 11: the flow optimizer holds the joint limits by saturation in the null space
        # (False: the paper's equations only); the report says which one its paths come from
        "limit_handling": load_config().resolution.limit_handling,
        "role": run.role,
        "parameters": dict(run.parameters),
        "quick": protocol.is_quick,
        "source": protocol.source,
        "chain": chain_form(protocol, run),
    }


def node_parameters(protocol: Protocol, run: RunSpec, bag_dir: Path
                    ) -> dict[str, dict[str, ParamValue]]:
    """Parameters of every node of `run` (before the protocol's verbatim `node_parameters`)."""
    q_max_lpm = protocol.run_q_max(run) / LPM
    q_f_lpm = protocol.q_f / LPM
    common: dict[str, ParamValue] = {"use_sim_time": True}
    params: dict[str, dict[str, ParamValue]] = {
        RECORDER: {**common, "output": str(bag_dir), "method": run.method,
                   "protocol": protocol.name, "run": run.name,
                   "run_info": json.dumps(run_info(protocol, run))},
        "target_generator": {
            **common,
            "start_time_s": protocol.algorithm_start,
            "duration_s": protocol.algorithm_duration,
            "center_m": [float(c) for c in protocol.center],
            "radius_m": protocol.radius,
            "omega_rad_s": protocol.omega,
            # the planner and the recorder have every point (docs/lockstep.md)
            "wait_for_subscribers": 2,
        },
        # expect_targets: no step goes by before the target schedule is in (docs/lockstep.md)
        "planner": {**common, "control_period_s": protocol.control_period,
                    "expect_targets": True},
        # No CPU-time budget for the optimal method's QP in lock-step: sim time stands still
        # while the chain computes, and a load-dependent fallback would make the run depend on
        # how busy the machine is (the iteration cap still applies, deterministically).
        # pump_pace off: the paper's methods as the paper writes them (the Section 4 runs have
        # no teleop, where alone it acts; issue 11, chain/pace.py)
        "flow_optimizer": {**common, "method": run.method, "q_f_lpm": q_f_lpm,
                           "q_max_lpm": q_max_lpm, "optimal_time_budget_ms": 0.0,
                           "pump_pace": False,
                           **{k: float(v) for k, v in run.parameters.items()}},  # ablations
        "valve_controller": {**common},
        PLANT: {
            **common,
            "duration_s": protocol.sim_end,
            "wait_for_subscribers": True,
            "q_max_lpm": q_max_lpm,
            "supply_pressure_mpa": protocol.supply_pressure / MPA,
            "start_joints_deg": [round(math.degrees(v), 9) for v in protocol.start_joints],
            "control_period_s": protocol.control_period,
        },
    }
    for node, extra in protocol.node_parameters.items():
        params.setdefault(node, dict(common)).update(extra)
    return params


def composed_parameters(params: dict[str, dict[str, ParamValue]]) -> dict[str, ParamValue]:
    """control_chain's command-line parameters: use_sim_time for all three nodes, the rest
    addressed to its node (`node:name`), and control_chain's own on its planner node: hold the
    first answer until the recorder is matched to every output (`wait_for_observers`)."""
    out: dict[str, ParamValue] = {"planner:wait_for_observers": OBSERVERS}
    for node in COMPOSED_NODES:
        for key, value in params[node].items():
            if key == "use_sim_time":
                out[key] = value
            else:
                out[f"{node}:{key}"] = value
    return out


def launch_plan(protocol: Protocol, run: RunSpec, bag_dir: Path, log_dir: Path,
                *, timeout: float | None = None, form: str | None = None) -> LaunchPlan:
    """The processes of one run, recorder first and plant last (the plant waits for the rest).
    `form`: "composed" or "separate" (default: `chain_form`)."""
    params = node_parameters(protocol, run, bag_dir)
    form = form or chain_form(protocol, run)
    if form == "separate":
        nodes = tuple(NodeSpec(name, params[name]) for name in ALL_NODES)
    elif form == "composed":
        # joint_states subscribers the plant waits for: the chain's planner and the recorder
        plant = {**params[PLANT], "wait_for_subscribers": 2}
        nodes = (NodeSpec(RECORDER, params[RECORDER]),
                 NodeSpec("target_generator", params["target_generator"]),
                 NodeSpec(COMPOSED, composed_parameters(params)), NodeSpec(PLANT, plant))
    else:
        raise ExperimentArgumentError(f"form must be composed or separate, got {form!r}")
    # Generous wall limit: start-up plus the sim time at no worse than 1/4 real time.
    limit = timeout if timeout is not None else 60.0 + 4.0 * protocol.sim_end
    return LaunchPlan(label=f"{protocol.name}/{run.name}", nodes=nodes, plant=PLANT,
                      recorder=RECORDER, log_dir=log_dir, timeout=limit)
