"""How fast the main job's runs go: one run at a time (baseline) versus two at a time.

Each run is the whole node graph (six processes) in lock-step on sim time, so a run is bound by
DDS round trips and Python callbacks, not by the plant. The benchmark makes the quick Section 4.3
runs (5 runs x 9.2 s sim time) first one at a time, then two at a time, in the same process, and
prints per-run wall time (median, p99), the sim-time throughput of each mode, and the full job's
projected wall time (8 runs x 40.5 s sim time plus start-up) for each. The issue's budget for the
whole job is 5 minutes on the 2-core dev machine.

    python -m bench experiments
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path

from hydroarm_control.experiments.job import plan_job, run_job
from hydroarm_control.experiments.protocol import load_protocols

FULL_RUNS = 8
BUDGET_S = 300.0


def _time(jobs: int, root: Path) -> tuple[list[float], float, float]:
    (protocol,) = [p for p in load_protocols(["section_4_3"], quick=True)
                   if p.base_name == "section_4_3"]
    planned = plan_job([protocol], root / f"jobs{jobs}")
    start = time.perf_counter()
    records = run_job(planned, jobs=jobs, progress=lambda s: None)
    wall = time.perf_counter() - start
    sim = sum(r.planned.protocol.sim_end for r in records)
    return [r.wall_time for r in records], wall, sim


def _p99(values: list[float]) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(0.99 * (len(ordered) - 1))))]


def main() -> int:
    full = load_protocols()
    full_sim = sum(p.sim_end * len(p.runs) for p in full)
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    with tempfile.TemporaryDirectory(prefix="bench_experiments_") as tmp:
        results = {}
        for jobs in (1, 2):
            runs, wall, sim = _time(jobs, Path(tmp))
            results[jobs] = (runs, wall, sim)
            print(f"jobs={jobs}{' (baseline)' if jobs == 1 else ''}: {len(runs)} quick runs, "
                  f"per run median {statistics.median(runs):.1f} s, p99 {_p99(runs):.1f} s; "
                  f"all in {wall:.1f} s = {sim / wall:.2f} s sim per s wall")
    # Start-up (processes, discovery) is the intercept; lock-stepped sim time the slope.
    for jobs, (runs, wall, sim) in results.items():
        per_sim = wall / sim
        projected = per_sim * full_sim
        print(f"full job projected at jobs={jobs}: {projected:.0f} s "
              f"({FULL_RUNS} runs, {full_sim:.0f} s sim; budget {BUDGET_S:.0f} s)")
    speedup = results[1][1] / results[2][1]
    print(f"two at a time vs one at a time: {speedup:.2f}x throughput")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
