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
import re
import statistics
import tempfile
import time
from pathlib import Path

from hydroarm_control.experiments.job import plan_job, run_job
from hydroarm_control.experiments.protocol import load_protocols

FULL_RUNS = 8
BUDGET_S = 300.0


_STEPPING = re.compile(r"finished at t = ([0-9.]+) s sim after ([0-9.]+) s wall")


def _stepping_wall(log_dir: Path) -> float:
    """Wall time sim_plant spent stepping (its last line), without start-up and shut-down."""
    found = _STEPPING.findall((log_dir / "sim_plant.err").read_text(errors="replace"))
    return float(found[-1][1]) if found else float("nan")


def _time(jobs: int, root: Path) -> tuple[list[float], list[float], float, float]:
    (protocol,) = [p for p in load_protocols(["section_4_3"], quick=True)
                   if p.base_name == "section_4_3"]
    planned = plan_job([protocol], root / f"jobs{jobs}")
    start = time.perf_counter()
    records = run_job(planned, jobs=jobs, progress=lambda s: None)
    wall = time.perf_counter() - start
    sim = sum(r.planned.protocol.sim_end for r in records)
    stepping = [_stepping_wall(r.planned.log_dir) for r in records]
    return [r.wall_time for r in records], stepping, wall, sim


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
            runs, stepping, wall, sim = _time(jobs, Path(tmp))
            results[jobs] = (runs, stepping, wall, sim)
            per_sim = sim / len(runs)
            print(f"jobs={jobs}{' (baseline)' if jobs == 1 else ''}: {len(runs)} quick runs, "
                  f"per run median {statistics.median(runs):.1f} s, p99 {_p99(runs):.1f} s "
                  f"(stepping {statistics.median(stepping):.1f} s for {per_sim:.1f} s sim, "
                  f"{per_sim / statistics.median(stepping):.2f}x real time); all in {wall:.1f} s")
    # Per run: start-up/shut-down overhead (run wall - stepping wall) plus sim time / the
    # lock-step rate; `jobs` runs share the wall clock.
    for jobs, (runs, stepping, wall, sim) in results.items():
        overhead = statistics.median([r - s for r, s in zip(runs, stepping)])
        rate = (sim / len(runs)) / statistics.median(stepping)
        per_full_run = overhead + full_sim / FULL_RUNS / rate
        projected = FULL_RUNS * per_full_run / jobs
        print(f"full job projected at jobs={jobs}: {projected:.0f} s + analysis "
              f"({FULL_RUNS} runs x {full_sim / FULL_RUNS:.1f} s sim, {overhead:.1f} s start-up "
              f"each; budget {BUDGET_S:.0f} s)")
    speedup = results[1][2] / results[2][2]
    print(f"two at a time vs one at a time: {speedup:.2f}x throughput")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
