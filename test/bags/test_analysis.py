"""`analyse` on synthetic bags whose metrics are known in closed form."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from hydroarm_control.bags import analyse, compare
from hydroarm_control.bags.analysis import Window, load_run
from hydroarm_control.bags.errors import BagError, MissingTopicError
from test.bags import synthetic as syn

LPM = syn.LPM
DT = 0.01
P0 = np.array([0.0, 1.2, 1.25])  # a reachable point in the x = 0 plane (Section 4.2's circle)


def line(start: np.ndarray, direction_deg: float, speed: float):  # type: ignore[no-untyped-def]
    rad = math.radians(direction_deg)
    d = np.array([0.0, math.cos(rad), math.sin(rad)])
    return lambda t: start[None, :] + speed * t[:, None] * d[None, :]


@pytest.mark.parametrize("numbers", ["diagnostic", "numeric", "both"])
def test_flow_energy_power_over_the_window(tmp_path, numbers):
    """The same answers from the DiagnosticArrays of older bags, from the numeric twins
    (flow_values, hps_values), and from a bag with both whose DiagnosticArray numbers are off
    by 3x: the numeric topics are preferred."""
    t = np.round(np.arange(0, 50 + DT / 2, DT), 10)
    inside = (t >= 10 - 1e-9) & (t <= 40 + 1e-9)
    flow = np.where(inside, 10 * LPM, 20 * LPM)  # 10 L/min in the window, 20 outside
    demand = np.where(inside, 11 * LPM, 30 * LPM)
    peak_at = np.argmin(np.abs(t - 20.0))
    demand[peak_at] = 14 * LPM
    sat = (t >= 12 - 1e-9) & (t < 15 - 1e-9)
    ct = np.full(len(t), 2e-3)
    ct[np.flatnonzero(inside)[:5]] = 50e-3
    sagging = np.where(sat, 6e6, 12e6)  # the outlet pressure halves while saturated
    run = syn.still_run(t, pump_flow=flow, demand_after=demand, demand_before=demand * 1.5,
                        saturated=sat, compute_time=ct, measured_pressure=sagging,
                        numbers=numbers)
    bag = syn.write_run(tmp_path / "flow", run)
    a = analyse(bag, window="10:40", lower_bound=False)
    assert a["duration_s"] == pytest.approx(30.0)
    assert a["avg_system_flow_lpm"] == pytest.approx(10.0)
    assert a["peak_system_flow_lpm"] == pytest.approx(10.0)
    assert a["energy_kj"] == pytest.approx(60.0)  # 12 MPa * 10 L/min * 30 s
    assert a["avg_power_w"] == pytest.approx(2000.0)
    # At the measured pressure the 3 s at 6 MPa count half: 60 - 3 s * 1000 W = 57 kJ.
    assert a["energy_measured_kj"] == pytest.approx(57.0)
    # The one 14 L/min sample spans two 10 ms intervals of the trapezoid: +3 * 0.01 / 30.
    assert a["avg_demand_flow_lpm"] == pytest.approx(11.0 + 3.0 * DT / 30.0)
    assert a["peak_demand_flow_lpm"] == pytest.approx(14.0)
    assert a["peak_unsaturated_demand_lpm"] == pytest.approx(21.0)
    assert a["saturated_time_s"] == pytest.approx(3.0)
    n = int(inside.sum())
    assert a["compute_time_mean_ms"] == pytest.approx((2.0 * (n - 5) + 50.0 * 5) / n)
    assert a["compute_time_p99_ms"] == pytest.approx(2.0)
    assert a["avg_endpoint_speed_mm_s"] == pytest.approx(0.0, abs=1e-9)
    whole = analyse(bag, lower_bound=False)
    assert whole["avg_system_flow_lpm"] == pytest.approx((10 * 30 + 20 * 20) / 50, rel=1e-3)


def _config_rows() -> tuple[list[dict], list[dict]]:
    from hydroarm_control.model import default_config_path

    cfg = yaml.safe_load(Path(default_config_path()).read_text())
    return cfg["arm"]["joints"], cfg["cylinders"]


def _eq19_by_hand(q: np.ndarray, qdot: np.ndarray) -> float:
    """Eq 18-19 written out from Table 2 (config values, cm and degrees converted here)."""
    _, cyls = _config_rows()
    total = 0.0
    for i, c in enumerate(cyls):
        if c["kind"] == "swing":
            disp = c["displacement_cm3_per_deg"] * 1e-6 * 180 / math.pi  # m^3/rad
            total += disp * abs(qdot[i])
            continue
        b, cc = c["b_cm"] * 1e-2, c["c_cm"] * 1e-2
        beta = q[i] + math.radians(c["phi_deg"])
        f = b * cc * math.sin(beta) / math.sqrt(b * b + cc * cc - 2 * b * cc * math.cos(beta))
        area = c["area_rodless_cm2"] if qdot[i] >= 0 else c["area_rod_cm2"]
        total += f * area * 1e-4 * abs(qdot[i])
    return total


def test_theoretical_joint_flow_is_eq_18_of_the_desired_velocities(tmp_path):
    t = np.arange(0, 5 + DT / 2, DT)
    qd = np.array([0.1, -0.05, 0.2, 0.1, -0.1, 0.05, -0.2])
    run = syn.still_run(t, setpoint_qdot=np.tile(qd, (len(t), 1)))
    a = analyse(syn.write_run(tmp_path / "jf", run), lower_bound=False)
    expected = _eq19_by_hand(run.q[0], qd) / LPM
    assert a["avg_theoretical_joint_flow_lpm"] == pytest.approx(expected, rel=1e-9)
    assert expected > 1.0  # a real flow, not a degenerate zero


def test_straight_line_speed_offset_and_direction_errors(arm, tmp_path):
    t = np.arange(0, 2 + DT / 2, DT)
    ref_path = line(P0 - np.array([0, 0.1, 0]), 0.0, 0.25)  # along +y, 0.5 m long
    ref = syn.write_run(tmp_path / "ref", syn.path_run(arm, t, ref_path))
    offset = syn.write_run(tmp_path / "offset", syn.path_run(
        arm, t[:121], line(P0 + np.array([0, 0, 0.02]), 0.0, 0.2)))
    a = analyse(offset, reference=ref, lower_bound=False)
    assert a["avg_endpoint_speed_mm_s"] == pytest.approx(200.0, rel=1e-6)
    assert a["max_position_error_mm"] == pytest.approx(20.0, abs=1e-6)
    assert a["avg_position_error_mm"] == pytest.approx(20.0, abs=1e-6)
    assert a["max_direction_error_deg"] == pytest.approx(0.0, abs=1e-5)

    # Leaving P0 at 10 degrees to the reference line: error grows as s sin(10 deg), direction 10.
    tilted = syn.write_run(tmp_path / "tilted", syn.path_run(arm, t[:121], line(P0, 10.0, 0.2)))
    b = analyse(tilted, reference=ref, lower_bound=False)
    length = 0.2 * 1.2
    assert b["max_position_error_mm"] == pytest.approx(length * math.sin(math.radians(10)) * 1e3,
                                                       rel=1e-6)
    assert b["avg_position_error_mm"] == pytest.approx(
        length / 2 * math.sin(math.radians(10)) * 1e3, rel=1e-6)
    assert b["max_direction_error_deg"] == pytest.approx(10.0, abs=1e-4)


def test_concentric_circle_has_constant_offset_and_tangent_direction(arm, tmp_path):
    t = np.arange(0, 6 + DT / 2, DT)
    c, w = np.array([0.0, 1.3, 1.45]), 1.27

    def circle(r: float):  # type: ignore[no-untyped-def]
        return lambda tt: c[None, :] + r * np.stack(
            [np.zeros_like(tt), np.cos(w * tt), np.sin(w * tt)], axis=1)

    ref = syn.write_run(tmp_path / "ref", syn.path_run(arm, t, circle(0.25)))
    small = syn.write_run(tmp_path / "small", syn.path_run(arm, t, circle(0.22)))
    a = analyse(small, reference=ref, window="0.5:5", lower_bound=False)
    assert a["avg_position_error_mm"] == pytest.approx(30.0, abs=0.01)
    assert a["max_position_error_mm"] == pytest.approx(30.0, abs=0.01)
    # The reference is a 100 Hz polyline: its nearest point sits a little off the radial one, so
    # the interpolated tangent is off by a fraction of a sample angle (w dt = 0.73 deg).
    assert a["max_direction_error_deg"] == pytest.approx(0.0, abs=0.06)
    assert a["avg_endpoint_speed_mm_s"] == pytest.approx(220 * w, rel=1e-4)


def test_lower_bound_of_a_resting_arm_is_the_leakage_and_the_share_follows(tmp_path):
    pytest.importorskip("hydroarm_control.resolution.optimal")
    t = np.arange(0, 3 + DT / 2, DT)
    zero = np.zeros((len(t), 3))
    pinv = syn.write_run(tmp_path / "pinv", syn.still_run(
        t, demand_after=np.full(len(t), 10 * LPM), xdot_cmd=zero, method="pseudo_inverse"))
    run = syn.write_run(tmp_path / "opt", syn.still_run(
        t, demand_after=np.full(len(t), 8 * LPM), xdot_cmd=zero, method="optimal"))
    a = analyse(run, reference=pinv, bound_samples=20)
    from hydroarm_control.model import load_config

    leak = load_config().hydraulics.q_leak / LPM
    assert a["avg_flow_lower_bound_lpm"] == pytest.approx(leak, abs=1e-9)
    assert a["possible_reduction_share_pct"] == pytest.approx((10 - 8) / (10 - leak) * 100)


def test_compare_reports_percent_against_the_baseline(tmp_path):
    t = np.arange(0, 10 + DT / 2, DT)
    slow = syn.write_run(tmp_path / "a", syn.still_run(t, pump_flow=np.full(len(t), 15.687 * LPM),
                                                       method="pseudo_inverse"))
    fast = syn.write_run(tmp_path / "b", syn.still_run(t, pump_flow=np.full(len(t), 14.197 * LPM),
                                                       method="flow_optimization"))
    table = compare([slow, fast], lower_bound=False)
    assert table.methods == ("pseudo_inverse", "flow_optimization")
    assert table.percent("avg_system_flow_lpm", "flow_optimization") == pytest.approx(
        -9.498, abs=1e-3)
    assert table.percent("energy_kj", 1) == pytest.approx(-9.498, abs=1e-3)
    text = table.to_text()
    assert "-9.50 %" in text and "average system flow [L/min]" in text
    with_paper = table.with_column("paper", {"avg_system_flow_lpm": "-9.85 %"})
    assert "-9.85 %" in with_paper.to_markdown()
    other = compare([slow, fast], baseline="flow_optimization", lower_bound=False)
    assert other.percent("avg_system_flow_lpm", 0) == pytest.approx(10.495, abs=1e-3)


def test_window_parsing_and_errors(tmp_path):
    assert Window.parse("10:40") == Window(10.0, 40.0)
    assert Window.parse(":40") == Window(None, 40.0) and Window.parse("") == Window()
    for bad in ("40:10", "abc", "1:x", "nan:3"):
        with pytest.raises(BagError):
            Window.parse(bad)
    t = np.arange(0, 1, DT)
    bag = syn.write_run(tmp_path / "r", syn.still_run(t, run_info={"window": [0.2, 0.5]}))
    assert analyse(bag, lower_bound=False).window == Window(0.2, 0.5)  # from run_info
    (tmp_path / "nojs").mkdir()
    from hydroarm_control.bags.writer import BagWriter

    with BagWriter(tmp_path / "nojs" / "b") as w:
        c = w.add_topic("/hydroarm/status", "std_msgs/msg/Int8")
        w.write(c, 0, b"\x00\x01\x00\x00\x00")
    with pytest.raises(MissingTopicError, match="joint_states"):
        load_run(tmp_path / "nojs" / "b")


def test_whole_task_share_is_measured_against_the_optimum_along_the_reference_path(arm) -> None:
    """Issue 17: the share of the whole-task achievable cut, next to the per-step one."""
    from pathlib import Path

    from hydroarm_control.bags.analysis import analyse_many

    ref_dir = Path(__file__).resolve().parents[2] / "bags" / "reference"
    pinv, fo = ref_dir / "nosat_pseudo_inverse", ref_dir / "nosat_flow_optimization"
    a_pinv, a_fo = analyse_many([pinv, fo], reference=pinv, window="3:5", model=arm,
                                lower_bound=False, optimum=True)
    best = a_fo["whole_task_optimum_lpm"]
    assert best == a_pinv["whole_task_optimum_lpm"]  # one task: the reference's path
    # The pseudo-inverse's own joints follow that path: the optimum cannot use more.
    assert best < a_pinv["avg_demand_flow_lpm"]
    assert a_pinv["whole_task_share_pct"] == pytest.approx(0.0, abs=1e-9)
    expected = (a_pinv["avg_demand_flow_lpm"] - a_fo["avg_demand_flow_lpm"]) / \
        (a_pinv["avg_demand_flow_lpm"] - best) * 100.0
    assert a_fo["whole_task_share_pct"] == pytest.approx(expected)
    assert 0.0 < a_fo["whole_task_share_pct"] < 100.0
