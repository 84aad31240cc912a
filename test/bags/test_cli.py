"""`hydroarm-bag` end to end on synthetic bags: output, files, and one-line errors."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from hydroarm_control.bags.cli import main
from hydroarm_control.bags.writer import BagWriter
from test.bags import synthetic as syn

DT = 0.01


@pytest.fixture(scope="module")
def bags(tmp_path_factory):  # type: ignore[no-untyped-def]
    d = tmp_path_factory.mktemp("cli")
    t = np.arange(0, 20 + DT / 2, DT)
    runs = {}
    for name, flow, method in (("pinv", 15.0, "pseudo_inverse"),
                               ("fo", 13.5, "flow_optimization")):
        run = syn.still_run(t, pump_flow=np.full(len(t), flow * syn.LPM),
                            demand_after=np.full(len(t), flow * syn.LPM),
                            setpoint_qdot=np.zeros((len(t), 7)), method=method,
                            run_info={"q_max_lpm": 26.5})
        runs[name] = syn.write_run(d / name, run)
    return runs


def _one_error_line(capsys) -> str:  # type: ignore[no-untyped-def]
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ERROR: "), err
    return err[0]


def test_info_shows_topics_counts_and_the_run(bags, capsys):
    assert main(["info", str(bags["pinv"])]) == 0
    out = capsys.readouterr().out
    assert "method:    pseudo_inverse" in out and "q_max_lpm: 26.5" in out
    assert "/hydroarm/joint_states" in out and "2001" in out and "100.0 Hz" in out
    assert main(["info", "--json", str(bags["fo"])]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["run_info"]["method"] == "flow_optimization"
    assert {t["name"]: t["count"] for t in info["topics"]}["/hydroarm/hps_state"] == 2001


def test_analyse_and_compare_print_the_metrics(bags, capsys):
    assert main(["analyse", str(bags["fo"]), "--window", "5:15", "--no-bound", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["metrics"]["avg_system_flow_lpm"] == pytest.approx(13.5)
    assert result["metrics"]["energy_kj"] == pytest.approx(12e6 * 13.5 * syn.LPM * 10 / 1e3)
    assert main(["compare", str(bags["pinv"]), str(bags["fo"]), "--no-bound"]) == 0
    out = capsys.readouterr().out
    assert "-10.00 %" in out and "flow_optimization" in out


# The JSON keys of `hydroarm-bag analyse --json` "metrics" (display units): a public contract.
JSON_KEYS = (
    "duration_s", "avg_system_flow_lpm", "peak_system_flow_lpm", "avg_demand_flow_lpm",
    "peak_demand_flow_lpm", "avg_unsaturated_demand_lpm", "peak_unsaturated_demand_lpm",
    "avg_theoretical_joint_flow_lpm", "energy_kj", "avg_power_w", "energy_measured_kj",
    "avg_endpoint_speed_mm_s", "max_position_error_mm", "avg_position_error_mm",
    "max_direction_error_deg", "saturated_time_s", "compute_time_mean_ms",
    "compute_time_p99_ms", "fallback_steps", "avg_flow_lower_bound_lpm",
    "possible_reduction_share_pct", "whole_task_optimum_lpm", "whole_task_share_pct")


def test_analyse_json_keeps_the_display_keys_and_adds_the_si_values(bags, capsys):
    assert main(["analyse", str(bags["fo"]), "--window", "5:15", "--no-bound", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert sorted(result["metrics"]) == sorted(JSON_KEYS)
    si = result["metrics_si"]
    assert si["mean_system_flow"] == pytest.approx(13.5 * 1e-3 / 60.0)  # m^3/s
    assert si["energy"] == pytest.approx(12e6 * 13.5 * 1e-3 / 60.0 * 10)  # J
    assert si["duration"] == pytest.approx(10.0)
    assert len(si) == len(JSON_KEYS)


def test_plot_writes_the_figures(bags, tmp_path, capsys):
    assert main(["plot", str(bags["pinv"]), str(bags["fo"]), "--out", str(tmp_path / "fig")]) == 0
    names = sorted(os.listdir(tmp_path / "fig"))
    assert names == ["desired_joint_velocities.png", "endpoint_path.png", "endpoint_speed.png",
                     "joint_positions.png", "joint_velocities.png", "system_flow.png"]
    import matplotlib.image as mpimg

    for n in names:
        assert (tmp_path / "fig" / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        img = mpimg.imread(tmp_path / "fig" / n)
        assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
        # something is drawn: more than background and axes (lines in their own colours)
        assert len(np.unique(img.reshape(-1, img.shape[2]), axis=0)) > 20, n
    # the figures show the runs' data: one run alone draws a different system-flow figure
    assert main(["plot", str(bags["pinv"]), "--out", str(tmp_path / "one")]) == 0
    both = mpimg.imread(tmp_path / "fig" / "system_flow.png")
    one = mpimg.imread(tmp_path / "one" / "system_flow.png")
    assert both.shape != one.shape or not np.array_equal(both, one)


def test_export_writes_one_csv_per_topic(bags, tmp_path, capsys):
    assert main(["export", str(bags["pinv"]), "--csv", str(tmp_path / "csv")]) == 0
    files = sorted(os.listdir(tmp_path / "csv"))
    assert files == ["hydroarm__flow_estimate.csv", "hydroarm__hps_state.csv",
                     "hydroarm__joint_setpoint.csv", "hydroarm__joint_states.csv"]
    with open(tmp_path / "csv" / "hydroarm__hps_state.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2001 and float(rows[5]["pump_flow"]) == pytest.approx(15 * syn.LPM)
    with open(tmp_path / "csv" / "hydroarm__joint_states.csv") as fh:
        row = next(csv.DictReader(fh))
    assert float(row["position/joint4"]) == pytest.approx(np.radians(60))


def test_errors_are_one_line_and_non_zero(bags, tmp_path, capsys):
    assert main(["info", str(tmp_path / "missing")]) == 1
    assert "no such bag" in _one_error_line(capsys)
    assert main(["export", str(bags["pinv"]), "--csv", str(tmp_path / "c"),
                 "--topics", "/hydroarm/nope"]) == 1
    assert "no topic '/hydroarm/nope'" in _one_error_line(capsys)
    assert main(["analyse", str(bags["pinv"]), "--window", "9:3"]) == 1
    assert "window" in _one_error_line(capsys)
    with BagWriter(tmp_path / "cut") as w:  # a bag that lost its summary
        c = w.add_topic("/hydroarm/joint_states", "sensor_msgs/msg/JointState")
        for i in range(50):
            w.write(c, i, syn.joint_state(i, np.zeros(7), np.zeros(7)))
    f = tmp_path / "cut" / "cut_0.mcap"
    f.write_bytes(f.read_bytes()[:-100])
    assert main(["analyse", str(tmp_path / "cut")]) == 1
    assert "recover" in _one_error_line(capsys)
    assert main(["recover", str(tmp_path / "cut")]) == 0
    assert "recovered 50 messages" in capsys.readouterr().out
    assert main(["info", str(tmp_path / "cut")]) == 0


def test_python_m_runs_the_cli(bags):
    out = subprocess.run([sys.executable, "-m", "hydroarm_control.bags", "info", str(bags["fo"])],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "flow_optimization" in out.stdout
    bad = subprocess.run([sys.executable, "-m", "hydroarm_control.bags", "info", "/nonexistent"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 1 and bad.stderr.startswith("ERROR: ")
