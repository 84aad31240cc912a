"""The shipped reference runs in bags/reference/ open, carry their run info and analyse."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from hydroarm_control.bags import Bag, analyse

REF = Path(__file__).resolve().parents[2] / "bags" / "reference"
NAMES = ("nosat_pseudo_inverse", "nosat_flow_optimization", "sat_pseudo_inverse",
         "sat_anti_saturation", "sat_anti_saturation_flow_optimization")


@pytest.mark.parametrize("name", NAMES)
def test_reference_bag_is_small_and_complete(name):
    path = REF / name
    assert sum(f.stat().st_size for f in path.iterdir()) < 2e6
    with Bag(path) as bag:
        assert bag.run_info["method"] in name
        topics = bag.topics
        assert topics["/hydroarm/joint_states"].count == topics["/hydroarm/hps_state"].count
        assert bag.topics["/hydroarm/joint_states"].count > 1000


def test_flow_optimization_lowers_demand_flow_on_the_reference_runs(arm):
    pinv = analyse(REF / "nosat_pseudo_inverse", model=arm, lower_bound=False)
    fo = analyse(REF / "nosat_flow_optimization", reference=REF / "nosat_pseudo_inverse",
                 model=arm, lower_bound=False)
    for key in ("avg_system_flow_lpm", "energy_kj", "avg_endpoint_speed_mm_s",
                "avg_theoretical_joint_flow_lpm", "max_position_error_mm"):
        assert math.isfinite(fo[key])
    assert fo["avg_demand_flow_lpm"] < pinv["avg_demand_flow_lpm"]
    assert fo["avg_theoretical_joint_flow_lpm"] < pinv["avg_theoretical_joint_flow_lpm"]
