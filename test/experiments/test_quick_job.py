"""The main job, shortened (`hydroarm-experiments --quick`), through the same entry point as
`make run`: the real node graph as separate processes on loopback, one bag per run, and the
paper's directions checked on the resulting bags.

The directions are asserted from the bags with the quantities written out here (eq 38 energy as
the integral of p Q, eq 18 from the recorded setpoints, the mean-filtered endpoint speed), not
read back from the report; the report is then checked to state the same.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hydroarm_control.bags.analysis import RunData, Window, analyse, load_run
from hydroarm_control.experiments.analysis import smoothed_reference
from hydroarm_control.experiments.protocol import load_protocols
from test.ros_env import fresh_domain_environment

LPM = 1e-3 / 60.0
BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def job(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    out = tmp_path_factory.mktemp("quick_job")
    # a generous wall limit per run: the CI machine is shared, a loaded run is slow, not stuck
    cmd = [str(BIN / "hydroarm-experiments"), "--quick", "--jobs", "2", "--timeout", "600",
           "--bags-dir", str(out / "bags"), "--out", str(out / "report" / "report.md")]
    proc = subprocess.run(cmd, env=fresh_domain_environment(), capture_output=True, text=True,
                          timeout=900)
    assert proc.returncode == 0, f"stdout:\n{proc.stdout[-3000:]}\nstderr:\n{proc.stderr[-3000:]}"
    protocols = {p.base_name: p for p in load_protocols(quick=True)}
    from hydroarm_control.model import ArmModel

    model = ArmModel.from_config()
    runs: dict[tuple[str, str], RunData] = {}
    for p in protocols.values():
        for r in p.runs:
            runs[(p.base_name, r.name)] = load_run(out / "bags" / p.name / r.name, model)
    return {"out": out, "stdout": proc.stdout, "protocols": protocols, "runs": runs,
            "model": model}


def _window(job: dict, protocol: str) -> Window:
    return Window.parse(job["protocols"][protocol].analysis_window)


def _energy(run: RunData, w: Window) -> float:
    m = w.mask(run.t_hps)  # eq 38: E = integral of p Q dt [J]
    return float(np.trapezoid(run.supply_pressure[m] * run.pump_flow[m], run.t_hps[m]))


def _mean(t: np.ndarray, y: np.ndarray) -> float:
    return float(np.trapezoid(y, t) / (t[-1] - t[0]))


def _theoretical_flow(job: dict, run: RunData, w: Window) -> float:
    m = w.mask(run.t_setpoint)  # eq 18 from the commanded joint velocities
    flows = job["model"].cylinders.joint_flows(run.q_setpoint[m], run.qdot_setpoint[m]).sum(1)
    return _mean(run.t_setpoint[m], flows)


def _speed(job: dict, run: RunData, w: Window, protocol: str) -> float:
    span = job["protocols"][protocol].motion_filter
    n = max(1, round(span / 0.01))
    t, first = np.unique(run.t_state, return_index=True)  # step 0 is re-sent at start-up
    v = np.gradient(run.endpoint[first], t, axis=0)
    kernel = np.ones(n)
    count = np.convolve(np.ones(len(v)), kernel, "same")
    vf = np.stack([np.convolve(v[:, j], kernel, "same") for j in range(3)], 1) / count[:, None]
    m = w.mask(t)
    return _mean(t[m], np.linalg.norm(vf[m], axis=1))


def _errors(job: dict, protocol: str, name: str) -> dict:
    p = job["protocols"][protocol]
    ref = job["runs"][("section_4_2", p.reference.run)]
    run = smoothed_reference(job["runs"][(protocol, name)], p.motion_filter)
    a = analyse(run, smoothed_reference(ref, p.motion_filter),
                Window.parse(p.path_window), model=job["model"], lower_bound=False,
                velocity_filter=p.motion_filter)
    return a.values


def test_one_bag_and_one_progress_line_per_run(job: dict) -> None:
    out: Path = job["out"]
    lines = [ln for ln in job["stdout"].splitlines() if ln.startswith("[")]
    n_runs = sum(len(p.runs) for p in job["protocols"].values())
    assert len(lines) == n_runs
    for p in job["protocols"].values():
        for r in p.runs:
            bag = out / "bags" / p.name / r.name
            assert (bag / "metadata.yaml").is_file()
            assert any(f"{p.name}/{r.name}:" in ln for ln in lines)
            run = job["runs"][(p.base_name, r.name)]
            assert run.method == r.method
            # lock-step on sim time: every 10 ms step of the window is in the bag
            w = _window(job, p.base_name)
            t = run.t_state[w.mask(run.t_state)]
            assert len(t) == pytest.approx((w.end - w.start) / 0.01 + 1, abs=1)


def test_section_4_2_flow_optimisation_lowers_flow_and_energy_on_the_same_path(job: dict) -> None:
    w = _window(job, "section_4_2")
    pi = job["runs"][("section_4_2", "pseudo_inverse")]
    fo = job["runs"][("section_4_2", "flow_optimization")]
    assert _theoretical_flow(job, fo, w) < _theoretical_flow(job, pi, w)
    mask_pi, mask_fo = w.mask(pi.t_hps), w.mask(fo.t_hps)
    assert _mean(fo.t_hps[mask_fo], fo.pump_flow[mask_fo]) < \
        _mean(pi.t_hps[mask_pi], pi.pump_flow[mask_pi])
    assert _energy(fo, w) < _energy(pi, w)
    # the same endpoint path: on average within 10 mm of the pseudo-inverse's (R = 400 mm)
    assert _errors(job, "section_4_2", "flow_optimization")["avg_position_error_mm"] < 10.0


def test_section_4_3_pseudo_inverse_is_pinned_at_q_max_and_leaves_the_path(job: dict) -> None:
    w = _window(job, "section_4_3")
    q_max = job["protocols"]["section_4_3"].q_max
    pi = job["runs"][("section_4_3", "pseudo_inverse")]
    m = w.mask(pi.t_hps)
    assert pi.pump_flow[m].max() >= 0.95 * q_max
    unl = job["runs"][("section_4_3", "pseudo_inverse_unlimited")]
    assert unl.pump_flow[w.mask(unl.t_hps)].max() > q_max  # the demand really exceeds Q_max
    direction = {n: _errors(job, "section_4_3", n)["max_direction_error_deg"]
                 for n in ("pseudo_inverse", "anti_saturation",
                           "anti_saturation_flow_optimization")}
    assert direction["pseudo_inverse"] > direction["anti_saturation"], direction
    assert direction["pseudo_inverse"] > direction["anti_saturation_flow_optimization"], direction


def test_section_4_3_anti_saturation_slows_and_flow_optimisation_wins_speed_and_path(
        job: dict) -> None:
    w = _window(job, "section_4_3")
    run = {n: job["runs"][("section_4_3", n)] for n in
           ("anti_saturation", "anti_saturation_flow_optimization", "pseudo_inverse_unlimited")}
    v = {n: _speed(job, r, w, "section_4_3") for n, r in run.items()}
    assert v["anti_saturation"] < v["pseudo_inverse_unlimited"], v
    assert v["anti_saturation_flow_optimization"] > v["anti_saturation"], v
    err = {n: _errors(job, "section_4_3", n)["avg_position_error_mm"] for n in
           ("anti_saturation", "anti_saturation_flow_optimization")}
    assert err["anti_saturation_flow_optimization"] < err["anti_saturation"], err
    energy = {n: _energy(r, w) for n, r in run.items()}
    assert energy["anti_saturation_flow_optimization"] < energy["anti_saturation"], energy
    # the anti-saturation methods hold the flow at the cap: Q_f + Q_l at most (eq 23)
    q_f = job["protocols"]["section_4_3"].q_f
    for n in ("anti_saturation", "anti_saturation_flow_optimization"):
        r = run[n]
        peak = float(np.nanmax(r.demand_after[w.mask(r.t_flow)]))
        assert peak <= q_f + 0.5 * LPM + 1e-9, (n, peak / LPM)


def test_optimal_never_passes_a_joint_limit(job: dict) -> None:
    """Issue 7's hard constraint, on the measured joints of both protocols (its other goals are
    stated PASS/FAIL in the report; they are the optimal method's, not the job's)."""
    model = job["model"]
    tol = math.radians(0.1)
    for protocol in ("section_4_2", "section_4_3"):
        opt = job["runs"][(protocol, "optimal")]
        assert np.all(opt.q >= model.lower - tol) and np.all(opt.q <= model.upper + tol)


def test_the_printed_tables_and_the_report_state_every_check(job: dict) -> None:
    stdout: str = job["stdout"]
    report = (job["out"] / "report" / "report.md").read_text()
    checks = [ln for ln in stdout.splitlines() if ln.startswith(("PASS ", "FAIL "))]
    assert len(checks) >= 19
    for line in checks:
        assert line in report
    # the compare table of each protocol, with the paper's column
    for p in job["protocols"].values():
        assert f"== {p.title} (quick)" in stdout
    assert "pseudo_inverse 15.687; flow_optimization 14.197" in stdout  # Figure 10's figures
    assert "anti_saturation 267.48" in stdout  # Figure 13's
    # the figures of the plot command, next to the report
    for p in job["protocols"].values():
        figs = job["out"] / "report" / "figures" / p.name
        for name in ("system_flow.png", "endpoint_path.png", "path_errors.png"):
            assert (figs / name).stat().st_size > 1000
            assert f"figures/{p.name}/{name}" in report
    # the paper effects are judged against their ablations: the flow-gradient claims of 4.2
    # (FO vs k = 0, ~17 % against a 6 %/4.75 % margin on the full runs) must hold even in the
    # short quick runs; the others are stated whatever they are (the full job judges them)
    grad = [c for c in checks if "the flow gradient (eq 30) lowers" in c]
    assert len(grad) == 2 and all(c.startswith("PASS") for c in grad), grad


def test_a_run_made_again_alone_gives_the_same_bag(job: dict, tmp_path: Path) -> None:
    """Lock-step on sim time: the job ran two runs at a time; the same run made again on its own
    (another domain, another load) records the same states, bit for bit. Only the step-0
    messages the plant re-sends while the chain starts up may differ (how many, when logged)."""
    from hydroarm_control.experiments.job import plan_job, run_job

    protocol = job["protocols"]["section_4_3"]
    planned = [pr for pr in plan_job([protocol], tmp_path)
               if pr.run.name == "anti_saturation_flow_optimization"]
    (record,) = run_job(planned, progress=lambda s: None)
    assert record.deterministic is True  # no plant step without the chain's command
    again = load_run(planned[0].bag_dir, job["model"])
    first = job["runs"][("section_4_3", "anti_saturation_flow_optimization")]

    def unique(t: np.ndarray, *cols: np.ndarray) -> list[np.ndarray]:
        # From 0.5 s on: the reader takes a zero header stamp (step 0, re-sent while the chain
        # starts) for "unset" and puts the recorder's log time instead, which varies.
        _, idx = np.unique(t, return_index=True)
        idx = idx[t[idx] >= 0.5]
        return [t[idx], *(c[idx] for c in cols)]

    for a, b in ((unique(first.t_state, first.q, first.qdot), unique(again.t_state, again.q,
                                                                     again.qdot)),
                 (unique(first.t_hps, first.pump_flow), unique(again.t_hps, again.pump_flow))):
        for x, y in zip(a, b, strict=True):
            assert np.array_equal(x, y)
