"""The held-out task suite (`hydroarm-experiments --suite heldout`, issue 13).

Paths other than the paper's circle (config/experiments/suites/heldout.yaml), every method with
every parameter frozen at its circle value, each task at two supplies:

    free        a pump no task saturates (62 L/min): pseudo_inverse, flow_optimization, optimal;
                its pseudo-inverse run is the task's "normal trajectory" (reference path of the
                position/direction errors, as the 4.2 pseudo-inverse is on the circle) and
                v_unsaturated of "speed won back"
    saturated   as severe as the paper's Section 4.3 on its circle: Q_max = 17/23.5 of the free
                pseudo-inverse's peak pump flow, Q_f = 15/17 Q_max: anti_saturation,
                anti_saturation_flow_optimization, optimal

through the in-process lock-step runner (the node graph's chain cores and plant in one process),
measured by the same bag analysis as the node graph's runs (`analysis.run_metrics`), with the
path errors in 3-D (`analysis.path_errors_3d`: the tasks leave the paper's x = 0 plane).

Goals for `optimal` on every task (issue 13): >= 80 % of the achievable cut on its own states,
>= 75 % of the lost speed won back where saturation costs speed (the unsaturated pseudo-inverse
is more than `SPEED_COST` faster than anti_saturation), never more demand flow than
flow_optimization. And the paper's own directions per task: flow_optimization uses less flow
than the pseudo-inverse, anti_saturation_flow_optimization is faster than anti_saturation where
saturation costs speed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

from hydroarm_control.bags.analysis import RunData, Window
from hydroarm_control.experiments.analysis import own_states_flows, path_errors_3d, run_metrics
from hydroarm_control.experiments.checks import bound_share, speed_won_back
from hydroarm_control.experiments.inprocess import InProcessRun
from hydroarm_control.experiments.metrics import RunMetrics
from hydroarm_control.experiments.pool import PoolRun, default_jobs, result_data, run_many
from hydroarm_control.experiments.protocol import Protocol, RunSpec, load_protocol
from hydroarm_control.experiments.tasks import HeldOutTask, Suite
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.model.config import LPM

SHARE_GOAL = 0.80
WON_BACK_GOAL = 0.75
OWN_SAMPLES = 150  # sampled steps per run for the share on own states (an LP each)
SPEED_COST = 0.01  # saturation "costs speed" when v_unsaturated > (1 + this) v_anti_saturation

FREE_RUNS = ("pseudo_inverse", "flow_optimization", "optimal")
SATURATED_RUNS = ("anti_saturation", "anti_saturation_flow_optimization", "optimal")


def task_protocol(base: Protocol, suite: Suite, task: HeldOutTask) -> Protocol:
    """The circle protocol's settings (pressure, period, motion filter) with the task's times:
    metrics from `settle` after the target starts to its end; paths until one filter span
    before it."""
    t0 = suite.target_start
    start, end = t0 + task.settle, t0 + task.duration
    return replace(base, name=f"heldout/{task.name}", title=task.description,
                   source="held-out task (not in the paper)", start_joints=task.start_joints,
                   algorithm_start=t0, algorithm_end=end, sim_end=end,
                   analysis_window=(start, end),
                   path_window=(start, end - base.motion_filter), runs=(), claims=())


def _run(suite: Suite, task: HeldOutTask, which: str, method: str, q_max: float,
         q_f: float) -> PoolRun:
    run = InProcessRun(
        duration_s=suite.target_start + task.duration, method=method,
        q_max_lpm=q_max / LPM, q_f_lpm=q_f / LPM, start_joints=task.start_joints,
        target=task.path.point, target_start_s=suite.target_start)
    return PoolRun((task.name, which, method), run, method,
                   {"q_max": q_max, "q_f": q_f})


def free_runs(suite: Suite) -> list[PoolRun]:
    """The unsaturated runs of every task, keyed (task, "free", method)."""
    return [_run(suite, t, "free", m, suite.free_q_max, suite.free_q_f)
            for t in suite.tasks for m in FREE_RUNS]


def saturated_supply(suite: Suite, peak_flow: float) -> tuple[float, float]:
    """(Q_max, Q_f) [m^3/s] of a task whose unsaturated pseudo-inverse peaks at `peak_flow`."""
    q_max = suite.saturated_share_of_peak * peak_flow
    return q_max, suite.saturated_q_f_share * q_max


def saturated_runs(suite: Suite, peaks: Mapping[str, float]) -> list[PoolRun]:
    """The saturated runs, keyed (task, "saturated", method), at each task's supply."""
    out = []
    for t in suite.tasks:
        q_max, q_f = saturated_supply(suite, peaks[t.name])
        out += [_run(suite, t, "saturated", m, q_max, q_f) for m in SATURATED_RUNS]
    return out


@dataclass(frozen=True)
class TaskResult:
    """One task: metrics by (supply, run), 3-D path errors, shares on own states."""

    task: HeldOutTask
    metrics: Mapping[tuple[str, str], RunMetrics]
    errors: Mapping[tuple[str, str], tuple[float, float, float, float]]  # path_errors_3d
    share_own: Mapping[str, float]  # free run name -> share of the achievable cut, own states
    saturated_q_max: float  # [m^3/s]

    def m(self, which: str, name: str) -> RunMetrics:
        return self.metrics[(which, name)]

    @property
    def v_unsaturated(self) -> float:
        return self.m("free", "pseudo_inverse").mean_endpoint_speed

    @property
    def speed_cost(self) -> float:
        """(v_unsaturated - v_AS) / v_unsaturated: the share of speed saturation costs AS."""
        v = self.v_unsaturated
        return (v - self.m("saturated", "anti_saturation").mean_endpoint_speed) / v \
            if v > 0 else math.nan

    @property
    def saturation_costs_speed(self) -> bool:
        return self.speed_cost > SPEED_COST

    def won_back(self, name: str) -> float:
        return speed_won_back(self.m("saturated", name), self.m("saturated", "anti_saturation"),
                              self.m("free", "pseudo_inverse"))

    def goals(self) -> list[tuple[str, bool, str]]:
        """(goal, passed, numbers) of the optimal method and the paper's directions."""
        pi, fo = self.m("free", "pseudo_inverse"), self.m("free", "flow_optimization")
        opt = self.m("free", "optimal")
        out = []
        share = self.share_own.get("optimal", math.nan)
        out.append(("optimal: >= 80 % of the achievable cut on its own states",
                    math.isfinite(share) and share >= SHARE_GOAL, f"{100 * share:.1f} %"))
        out.append(("optimal: no more demand flow than flow_optimization",
                    opt.mean_demand_flow <= fo.mean_demand_flow,
                    f"{opt.mean_demand_flow / LPM:.2f} vs {fo.mean_demand_flow / LPM:.2f} L/min"))
        out.append(("paper: flow_optimization uses less flow than the pseudo-inverse",
                    fo.mean_demand_flow < pi.mean_demand_flow,
                    f"{pi.mean_demand_flow / LPM:.2f} -> {fo.mean_demand_flow / LPM:.2f} L/min"))
        if self.saturation_costs_speed:
            won = self.won_back("optimal")
            out.append(("optimal: >= 75 % of the lost speed won back",
                        math.isfinite(won) and won >= WON_BACK_GOAL, f"{100 * won:.1f} %"))
            asfo = self.m("saturated", "anti_saturation_flow_optimization")
            aso = self.m("saturated", "anti_saturation")
            out.append(("paper: anti_saturation_flow_optimization faster than anti_saturation",
                        asfo.mean_endpoint_speed > aso.mean_endpoint_speed,
                        f"{aso.mean_endpoint_speed * 1e3:.1f} -> "
                        f"{asfo.mean_endpoint_speed * 1e3:.1f} mm/s"))
            ea = self.errors[("saturated", "anti_saturation")][1]
            ef = self.errors[("saturated", "anti_saturation_flow_optimization")][1]
            out.append(("paper: anti_saturation_flow_optimization has a smaller average position "
                        "error than anti_saturation", ef < ea,
                        f"{ea * 1e3:.1f} -> {ef * 1e3:.1f} mm"))
        worst = min(m.min_limit_margin for m in self.metrics.values())
        out.append(("every run stays inside the joint limits", worst >= 0.0,
                    f"smallest margin {math.degrees(worst):.2f} deg"))
        return out


def analyse_suite(suite: Suite, data: Mapping[tuple[str, ...], RunData],
                  saturated_q_max: Mapping[str, float], model: ArmModel | None = None,
                  base: Protocol | None = None, *, jobs: int | None = 1) -> list[TaskResult]:
    """Metrics of every run of every task in `data` (keyed as `free_runs`/`saturated_runs`),
    one task per worker process when `jobs` > 1."""
    proto0 = base if base is not None else load_protocol("section_4_2")
    todo = [(suite, t, {k: v for k, v in data.items() if k[0] == t.name},
             saturated_q_max[t.name], proto0) for t in suite.tasks
            if (t.name, "free", "pseudo_inverse") in data]
    n = jobs if jobs is not None else default_jobs()
    if n <= 1:
        return [_analyse_task(*args, model) for args in todo]
    with ProcessPoolExecutor(max_workers=n) as pool:
        return list(pool.map(_analyse_task, *zip(*todo, strict=True)))


def _analyse_task(suite: Suite, task: HeldOutTask, data: Mapping[tuple[str, ...], RunData],
                  q_sat: float, proto0: Protocol, model: ArmModel | None = None) -> TaskResult:
    model = model if model is not None else ArmModel.from_config()
    proto = task_protocol(proto0, suite, task)
    ref = data[(task.name, "free", "pseudo_inverse")]
    metrics: dict[tuple[str, str], RunMetrics] = {}
    errors: dict[tuple[str, str], tuple[float, float, float, float]] = {}
    shares: dict[str, float] = {}
    for which, names, q_max, q_f in (
            ("free", FREE_RUNS, suite.free_q_max, suite.free_q_f),
            ("saturated", SATURATED_RUNS, q_sat, suite.saturated_q_f_share * q_sat)):
        p = replace(proto, q_max=q_max, q_f=q_f)
        for name in names:
            d = data[(task.name, which, name)]
            spec = RunSpec(name=f"{which}_{name}", method=name, q_max=q_max,
                           role="unsaturated" if (which, name) == ("free", "pseudo_inverse")
                           else "method")
            m, _ = run_metrics(d, ref, p, spec, model, bound=False)
            err = path_errors_3d(d, ref, Window.parse(p.path_window), p.motion_filter)
            metrics[(which, name)] = replace(m, max_position_error=err[0],
                                             mean_position_error=err[1],
                                             max_direction_error=err[3])
            errors[(which, name)] = err
            if which == "free" and name in ("flow_optimization", "optimal"):
                own = own_states_flows(d, model, Window.parse(p.analysis_window))
                shares[name] = bound_share(own[0], own[1], own[2])
    return TaskResult(task, metrics, errors, shares, q_sat)


def run_suite(suite: Suite, model: ArmModel, *, jobs: int | None = None,
              progress: bool = True) -> list[TaskResult]:
    """Make every run of the suite and measure them."""
    data, q_sat = make_suite_data(suite, jobs=jobs, progress=progress)
    return analyse_suite(suite, data, q_sat, model, jobs=jobs)


def make_suite_data(suite: Suite, *, jobs: int | None = None, progress: bool = True
                    ) -> tuple[dict[tuple[str, ...], RunData], dict[str, float]]:
    """Every run of the suite (in parallel: the free runs, then the saturated ones at the
    supply the free pseudo-inverse's peak sets) as RunData, and each task's saturated Q_max."""
    data: dict[tuple[str, ...], RunData] = {}

    def keep(items: Sequence[PoolRun], label: str) -> None:
        results = run_many(items, jobs=jobs, label=label, progress=progress)
        for it in items:
            data[it.key] = result_data(results[it.key], "/".join(it.key), it.method,
                                       q_max=it.info["q_max"], q_f=it.info["q_f"],
                                       supply_pressure=12e6)

    keep(free_runs(suite), "held-out suite, unsaturated")
    peaks = {}
    for t in suite.tasks:
        d = data[(t.name, "free", "pseudo_inverse")]
        peaks[t.name] = float(np.nanmax(d.pump_flow[d.t_hps >= suite.target_start]))
    keep(saturated_runs(suite, peaks), "held-out suite, saturated")
    return data, {name: saturated_supply(suite, peak)[0] for name, peak in peaks.items()}


# ---- report ---------------------------------------------------------------------------------


def _f(x: float, factor: float = 1.0, d: int = 1) -> str:
    return "n/a" if not math.isfinite(x) else f"{x * factor:.{d}f}"


def _pct(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{100 * x:.1f} %"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])


def suite_section(suite: Suite, results: Sequence[TaskResult], command: str,
                  wall_time: float) -> str:
    """The report's held-out section: tasks, per-task tables, goals, where it does not hold."""
    out = ["## Held-out tasks (not the paper's circle)", "",
           f"Generated by `{command}` ({len(results)} tasks x "
           f"{len(FREE_RUNS) + len(SATURATED_RUNS)} runs in "
           f"{wall_time:.0f} s wall time), in-process lock-step runs "
           "(`hydroarm_control.experiments.inprocess`: the node graph's chain cores and plant "
           "in one process, no DDS). Every parameter is frozen at its circle value; none was "
           f"tuned on these tasks. Without saturation the pump gives {suite.free_q_max / LPM:g} "
           "L/min (no task reaches it); its pseudo-inverse run is the task's normal trajectory "
           "for the position/direction errors (3-D, nearest point on its path) and "
           "v_unsaturated. Under saturation Q_max is "
           f"{suite.saturated_share_of_peak:.4g} of that run's peak pump flow and Q_f "
           f"{suite.saturated_q_f_share:.4g} Q_max (the paper's 17/23.5 and 15/17). Tasks in "
           "`config/experiments/suites/heldout.yaml`.", ""]
    out += [_table(["task", "path", "metrics window [s]", "peak PI flow [L/min]",
                    "saturated Q_max [L/min]"],
                   [[r.task.name, r.task.description,
                     f"{suite.target_start + r.task.settle:g}-"
                     f"{suite.target_start + r.task.duration:g}",
                     _f(r.m("free", "pseudo_inverse").peak_system_flow, 1 / LPM, 2),
                     _f(r.saturated_q_max, 1 / LPM, 2)] for r in results]), ""]
    rows = []
    for r in results:
        pi, fo, opt = (r.m("free", n) for n in ("pseudo_inverse", "flow_optimization", "optimal"))
        rows.append([r.task.name, _f(pi.mean_demand_flow, 1 / LPM, 2),
                     _f(fo.mean_demand_flow, 1 / LPM, 2), _f(opt.mean_demand_flow, 1 / LPM, 2),
                     _pct(r.share_own.get("flow_optimization", math.nan)),
                     _pct(r.share_own.get("optimal", math.nan)),
                     _f(pi.mean_endpoint_speed, 1e3), _f(opt.mean_endpoint_speed, 1e3),
                     _f(fo.mean_position_error, 1e3), _f(opt.mean_position_error, 1e3),
                     _f(min(fo.min_limit_margin, opt.min_limit_margin, pi.min_limit_margin),
                        180 / math.pi)])
    out += ["### Without saturation (free supply)", "",
            "Average demand flow, share of the achievable cut on the run's own states (pure eq "
            "14 and the instantaneous bound for the endpoint velocity its command achieves), "
            "average endpoint speed (0.3 s mean filter), average position error against the "
            "pseudo-inverse's path, and the smallest joint-limit margin of the three runs.", "",
            _table(["task", "PI [L/min]", "FO [L/min]", "optimal [L/min]", "FO share (own)",
                    "optimal share (own)", "PI speed [mm/s]", "optimal speed [mm/s]",
                    "FO path error [mm]", "optimal path error [mm]", "min margin [deg]"],
                   rows), ""]
    rows = []
    for r in results:
        unl = r.m("free", "pseudo_inverse")
        aso, asfo, opt = (r.m("saturated", n) for n in
                          ("anti_saturation", "anti_saturation_flow_optimization", "optimal"))
        costs = r.saturation_costs_speed
        rows.append([r.task.name, _f(unl.mean_endpoint_speed, 1e3),
                     _f(aso.mean_endpoint_speed, 1e3),
                     _f(asfo.mean_endpoint_speed, 1e3), _f(opt.mean_endpoint_speed, 1e3),
                     _pct(r.speed_cost),
                     _pct(r.won_back("anti_saturation_flow_optimization")) if costs else "-",
                     _pct(r.won_back("optimal")) if costs else "-",
                     _f(aso.mean_position_error, 1e3), _f(asfo.mean_position_error, 1e3),
                     _f(opt.mean_position_error, 1e3),
                     _f(asfo.max_direction_error, 180 / math.pi),
                     _f(r.errors[("saturated", "anti_saturation_flow_optimization")][2],
                        180 / math.pi),
                     _f(min(aso.min_limit_margin, asfo.min_limit_margin, opt.min_limit_margin),
                        180 / math.pi)])
    out += ["### Under saturation", "",
            "Average endpoint speed without and with saturation, the speed "
            "saturation costs anti_saturation ((v_unl - v_AS) / v_unl), the share of it won back "
            f"(only where it costs more than {100 * SPEED_COST:g} %), average position errors "
            "and ASFO's direction error (95th percentile and mean: near a self-crossing of a "
            "path the nearest point can be on the other branch, so the maximum is not shown) "
            "against the unsaturated pseudo-inverse path, the smallest joint-limit margin of the "
            "three runs.", "",
            _table(["task", "v unsat. [mm/s]", "v AS", "v ASFO", "v optimal", "speed cost",
                    "ASFO won back", "optimal won back", "AS path error [mm]",
                    "ASFO path error [mm]", "optimal path error [mm]", "ASFO direction "
                    "error p95 [deg]", "ASFO mean [deg]", "min margin [deg]"], rows), ""]
    rows, fails = [], []
    for r in results:
        for goal, ok, numbers in r.goals():
            rows.append([r.task.name, "PASS" if ok else "FAIL", goal, numbers])
            if not ok:
                fails.append(f"- **{r.task.name}**: {goal}: {numbers}.")
    passed = sum(row[1] == "PASS" for row in rows)
    out += ["### Goals and the paper's directions, per task", "",
            f"{passed}/{len(rows)} PASS.", "", _table(["task", "", "goal", "measured"], rows), ""]
    out += ["### Where it does not hold", ""]
    out += fails if fails else ["Every goal and direction above holds on every held-out task."]
    out += [""]
    return "\n".join(out)
