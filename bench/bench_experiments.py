"""How fast the main job's runs go: composed chain vs the three-process chain, in the same run.

Each run is the whole node graph in lock-step on sim time, so a run is bound by DDS round trips
and Python callbacks, not by the plant. The benchmark makes the quick Section 4.3 runs (6 runs x
9.2 s sim time) with the chain as three node processes (the baseline, as before issue 14) and
then composed in one `control_chain` process (what `make run` uses), both two runs at a time as
the job runs them, and the composed form once more one run at a time. It prints per-run wall
time (median, p99), the lock-step rate while stepping, the sim-time throughput, and the full
job's projected wall time (its 11 runs, 40.5 s sim time each, plus start-up) for each, and for
reference the same runs through the in-process runner (no DDS at all). The optimal run's compute
time per step inside the node (flow_estimate compute_time, from its bag) is reported per form.

With HYDROARM_BENCH_FULL=1 it also times the protocols part of `make run` in both forms,
`hydroarm-experiments --no-suites --no-plots` (every node-graph run of both protocols, analysis
and report), all runs separate (the baseline) and as `make run` makes them (composed but for
the cross-check run); the held-out suite and the sensitivity study run in process, the same in
both forms, and are left out.

    python -m bench experiments
"""

from __future__ import annotations

import os
import re
import statistics
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from functools import partial
from pathlib import Path

import numpy as np

from hydroarm_control.experiments import job as job_module
from hydroarm_control.experiments.graph import launch_plan
from hydroarm_control.experiments.job import plan_job, run_job
from hydroarm_control.experiments.protocol import load_protocols

BUDGET_S = 300.0
SPEEDUP_GOAL = 3.0

_STEPPING = re.compile(r"finished at t = ([0-9.]+) s sim after ([0-9.]+) s wall")


def _stepping_wall(log_dir: Path) -> float:
    """Wall time sim_plant spent stepping (its last line), without start-up and shut-down."""
    found = _STEPPING.findall((log_dir / "sim_plant.err").read_text(errors="replace"))
    return float(found[-1][1]) if found else float("nan")


@contextmanager
def chain_form(form: str) -> Iterator[None]:
    """Every run of the job in `form` ("composed" or "separate")."""
    original = job_module.launch_plan
    job_module.launch_plan = partial(launch_plan, form=form)  # type: ignore[assignment]
    try:
        yield
    finally:
        job_module.launch_plan = original  # type: ignore[assignment]


def _optimal_compute_ms(bag: Path) -> tuple[float, float]:
    from hydroarm_control.bags.reader import Bag

    with Bag(bag) as b:
        series = b.diagnostic_series("/hydroarm/flow_estimate")
        c = series.floats("compute_time") * 1e3
    return float(np.median(c)), float(np.percentile(c, 99))


def _time(form: str, jobs: int, root: Path) -> dict[str, object]:
    (protocol,) = [p for p in load_protocols(["section_4_3"], quick=True)
                   if p.base_name == "section_4_3"]
    planned = plan_job([protocol], root / f"{form}{jobs}")
    start = time.perf_counter()
    with chain_form(form):
        records = run_job(planned, jobs=jobs, progress=lambda s: None)
    wall = time.perf_counter() - start
    optimal = [r for r in records if r.planned.run.method == "optimal"]
    return {
        "runs": [r.wall_time for r in records],
        "stepping": [_stepping_wall(r.planned.log_dir) for r in records],
        "wall": wall, "sim": sum(r.planned.protocol.sim_end for r in records),
        "timeouts": sum(r.plant.get("timeouts", 0) for r in records),
        "optimal": _optimal_compute_ms(optimal[0].planned.bag_dir) if optimal else None,
    }


def _p99(values: list[float]) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(0.99 * (len(ordered) - 1))))]


def _inprocess(root: Path) -> float:
    from hydroarm_control.experiments.inprocess import InProcessRun, run_inprocess
    from hydroarm_control.model import LPM

    (protocol,) = [p for p in load_protocols(["section_4_3"], quick=True)
                   if p.base_name == "section_4_3"]
    start = time.perf_counter()
    for run in protocol.runs:
        run_inprocess(InProcessRun(
            duration_s=protocol.sim_end, method=run.method,
            q_max_lpm=protocol.run_q_max(run) / LPM, q_f_lpm=protocol.q_f / LPM,
            supply_pressure_mpa=protocol.supply_pressure / 1e6,
            start_joints=protocol.start_joints, target_start_s=protocol.algorithm_start,
            target_duration_s=protocol.algorithm_duration, bag=root / "inprocess" / run.name))
    return time.perf_counter() - start


def _full_job(form: str | None, root: Path) -> float:
    """`hydroarm-experiments --no-suites --no-plots` with every run in `form` (None: the
    forms `make run` uses)."""
    from contextlib import nullcontext

    from hydroarm_control.experiments.cli import command

    label = form or "default"
    start = time.perf_counter()
    with chain_form(form) if form is not None else nullcontext():
        rc = command(["--no-plots", "--no-suites", "--bags-dir", str(root / f"full_{label}"),
                      "--out", str(root / f"full_{label}" / "report.md")])
    if rc != 0:
        raise RuntimeError(f"hydroarm-experiments ({label}) failed with {rc}")
    return time.perf_counter() - start


def main() -> int:
    full = load_protocols()
    full_sim = sum(p.sim_end * len(p.runs) for p in full)
    full_runs = sum(len(p.runs) for p in full)
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    results: dict[tuple[str, int], dict[str, object]] = {}
    with tempfile.TemporaryDirectory(prefix="bench_experiments_") as tmp:
        for form, jobs in (("separate", 2), ("composed", 2), ("composed", 1)):
            r = _time(form, jobs, Path(tmp))
            results[(form, jobs)] = r
            runs, stepping = r["runs"], r["stepping"]
            per_sim = r["sim"] / len(runs)  # type: ignore[operator, arg-type]
            label = "three processes (baseline)" if form == "separate" else "control_chain"
            opt = r["optimal"]
            print(f"{label}, jobs={jobs}: {len(runs)} quick runs, "  # type: ignore[arg-type]
                  f"per run median {statistics.median(runs):.1f} s, p99 {_p99(runs):.1f} s "  # type: ignore[arg-type]
                  f"(stepping {statistics.median(stepping):.1f} s for {per_sim:.1f} s sim, "  # type: ignore[arg-type]
                  f"{per_sim / statistics.median(stepping):.2f}x real time); all in "  # type: ignore[arg-type]
                  f"{r['wall']:.1f} s; plant timeouts {r['timeouts']}"
                  + (f"; optimal compute time in the node median {opt[0]:.3f} ms, "  # type: ignore[index]
                     f"p99 {opt[1]:.3f} ms" if opt else ""))
        ip = _inprocess(Path(tmp))
        print(f"in-process runner (no DDS, the same runs with bags): {ip:.1f} s")
        for (form, jobs), r in results.items():
            runs, stepping = r["runs"], r["stepping"]
            overhead = statistics.median([a - b for a, b in zip(runs, stepping, strict=True)])  # type: ignore[call-overload]
            rate = (r["sim"] / len(runs)) / statistics.median(stepping)  # type: ignore[operator, arg-type]
            projected = full_runs * (overhead + full_sim / full_runs / rate) / jobs
            r["projected"] = projected
            print(f"full job projected, {form} at jobs={jobs}: {projected:.0f} s + analysis "
                  f"({full_runs} runs x {full_sim / full_runs:.1f} s sim, {overhead:.1f} s "
                  f"start-up each; budget {BUDGET_S:.0f} s)")
        sep, comp = results[("separate", 2)], results[("composed", 2)]
        speed = float(sep["wall"]) / float(comp["wall"])  # type: ignore[arg-type]
        proj = float(sep["projected"]) / float(comp["projected"])  # type: ignore[arg-type]
        print(f"composed vs three processes (jobs=2): {speed:.2f}x the throughput on the quick "
              f"runs, {proj:.2f}x on the projected full job [goal >= {SPEEDUP_GOAL:g}x: "
              f"{'met' if proj >= SPEEDUP_GOAL else 'NOT met'}]")
        one, two = results[("composed", 1)], results[("composed", 2)]
        print(f"composed, two at a time vs one at a time: "
              f"{float(one['wall']) / float(two['wall']):.2f}x throughput")  # type: ignore[arg-type]
        if os.environ.get("HYDROARM_BENCH_FULL") == "1":
            print(f"load average before the full jobs {os.getloadavg()[0]:.1f}")
            walls = {form: _full_job(form, Path(tmp)) for form in ("separate", None)}
            ratio = walls["separate"] / walls[None]
            print(f"hydroarm-experiments --no-suites --no-plots (both protocols, {full_runs} "
                  f"runs, analysis and report): three processes for every run "
                  f"{walls['separate']:.0f} s, as make run makes them (control_chain, one "
                  f"separate cross-check run) "
                  f"{walls[None]:.0f} s: {ratio:.2f}x faster [goal >= {SPEEDUP_GOAL:g}x: "
                  f"{'met' if ratio >= SPEEDUP_GOAL else 'NOT met'}]; load average now "
                  f"{os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
