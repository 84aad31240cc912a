"""`hydroarm-optimum` on a recorded run: its figures are the bag's own and bound the run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from hydroarm_control.bags import Bag
from hydroarm_control.model import LPM
from hydroarm_control.optimum.cli import main

REF = Path(__file__).resolve().parents[2] / "bags" / "reference" / "nosat_pseudo_inverse"


def test_bag_optimum_is_below_the_runs_own_flow_which_matches_the_bag(arm, tmp_path) -> None:
    out = tmp_path / "optimum.json"
    assert main(["bag", str(REF), "--window", "4", "5", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    # The run's eq 17 demand recomputed here from the bag's joint states (eq 19 by Pinocchio).
    with Bag(REF) as bag:
        js = bag.joint_series("/hydroarm/joint_states").last_per_stamp().select(arm.joint_names)
    t = (js.time_ns - js.time_ns[0]) * 1e-9
    q = js.position[(t >= 4 - 1e-9) & (t <= 5 + 1e-9)]
    qdot = np.diff(q, axis=0) / 0.01
    flows = [arm.joint_flows(q[k], qdot[k]).sum() + arm.config.hydraulics.q_leak
             for k in range(len(qdot))]
    assert report["steps"] == len(qdot)
    assert abs(report["run_mean_flow_lpm"] - np.mean(flows) / LPM) < 1e-9
    assert report["optimum_mean_flow_lpm"] < report["run_mean_flow_lpm"]
    assert report["optimum_peak_flow_lpm"] <= report["run_peak_flow_lpm"]


def test_a_window_outside_the_bag_is_one_error_line(capsys) -> None:
    assert main(["bag", str(REF), "--window", "500", "501"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ERROR: ") and "window" in err[0]
