"""`hydroarm-experiments`: the paper's Section 4 experiments end to end, and report.md.

    hydroarm-experiments                  # both protocols, every run, report/report.md (< 5 min)
    hydroarm-experiments --quick          # a few seconds of sim time per run (CI)
    hydroarm-experiments --protocol section_4_3 --out /tmp/r/report.md
    hydroarm-experiments --skip-runs      # re-analyse the bags already under bags/runs

For every run of `config/experiments/*.yaml` it starts the node graph as separate processes
(see `launch.py`), records one bag under `bags/runs/<protocol>/<run>/`, prints a progress line,
then per protocol the `hydroarm-bag compare` table with the paper's figures beside it and the
PASS/FAIL line of every expected direction, and writes report.md with the plot command's
figures next to it. Exit code: 0 when every run completed and the report was written (1 when a
run failed, 2 on a bad protocol file, 3 with --strict when a check FAILs).
"""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from hydroarm_control.experiments.analysis import analyse_job
from hydroarm_control.experiments.assumptions import assumptions, pid_assumptions
from hydroarm_control.experiments.checks import protocol_checks
from hydroarm_control.experiments.figures import protocol_figures
from hydroarm_control.experiments.job import PlannedRun, plan_job, run_job
from hydroarm_control.experiments.launch import RunFailed
from hydroarm_control.experiments.protocol import Protocol, load_protocols
from hydroarm_control.experiments.report import JobReport, ProtocolReport, write_report
from hydroarm_control.experiments.tables import compare_table_text
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.model.errors import HydroarmError

if TYPE_CHECKING:
    from hydroarm_control.bags.analysis import RunData

Log = Callable[[str], None]
# Runs are latency-bound (DDS round trips between six processes), so two share two cores well.
DEFAULT_JOBS = min(2, os.cpu_count() or 1)


def _parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="hydroarm-experiments",
        description="Run the paper's Section 4 experiments on the simulated arm (node graph, one "
                    "bag per run) and write report.md with the paper's figures beside ours.")
    ap.add_argument("--quick", action="store_true",
                    help="the shortened variant of each protocol (a few seconds of sim time)")
    ap.add_argument("--protocol", action="append", metavar="NAME_OR_FILE",
                    help="a protocol name (config/experiments/NAME.yaml) or file; repeatable "
                         "(default: every shipped protocol)")
    ap.add_argument("--out", type=Path, default=Path("report") / "report.md",
                    help="report file (default report/report.md; figures go next to it)")
    ap.add_argument("--bags-dir", type=Path, default=Path("bags") / "runs",
                    help="where the bags go: DIR/<protocol>/<run>/ (default bags/runs)")
    ap.add_argument("--jobs", type=int, default=DEFAULT_JOBS,
                    help="runs at a time, each on its own ROS domain (default "
                         f"{DEFAULT_JOBS}: two at a time measured 1.6x the throughput of one "
                         "on the 2-core dev machine, `python -m bench experiments`)")
    ap.add_argument("--skip-runs", action="store_true",
                    help="do not run anything; analyse the bags already in --bags-dir")
    ap.add_argument("--no-plots", action="store_true", help="skip the figures")
    ap.add_argument("--no-bound", action="store_true",
                    help="skip issue 7's instantaneous lower bound (an LP per sampled step)")
    ap.add_argument("--timeout", type=float, default=None,
                    help="wall-clock limit per run [s] (default 60 s + 4x the sim time)")
    ap.add_argument("--strict", action="store_true",
                    help="exit with code 3 when any expected direction or goal FAILs")
    args = ap.parse_args(argv)
    if args.jobs < 1:
        ap.error("--jobs must be at least 1")
    return args


def _git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, timeout=5, cwd=Path(__file__).resolve().parent)
    except (OSError, subprocess.SubprocessError):
        return ""
    return out.stdout.strip() if out.returncode == 0 else ""


def _plots(planned: Sequence[PlannedRun], protocol: Protocol,
           data: Mapping[tuple[str, str], RunData], out_dir: Path, model: ArmModel,
           log: Log) -> tuple[str, ...]:
    """The figures of one protocol, under out_dir/figures/<protocol>/."""
    runs = [data[(pr.protocol.name, pr.run.name)] for pr in planned
            if pr.protocol.name == protocol.name]
    ref = data.get((protocol.reference.protocol, protocol.reference.run))
    try:
        paths = protocol_figures(protocol, runs, ref, out_dir / "figures" / protocol.name, model)
    except HydroarmError as err:
        log(f"  figures skipped for {protocol.name}: {err}")
        return ()
    return tuple(os.path.relpath(p, out_dir) for p in paths)


def command(argv: Sequence[str] | None = None) -> int:
    args = _parse_args(argv)
    started = time.monotonic()
    log = lambda s: print(s, flush=True)  # noqa: E731
    try:
        protocols = load_protocols(args.protocol, quick=args.quick)
    except HydroarmError as err:
        print(f"ERROR: {err}", file=sys.stderr)
        return 2
    planned = plan_job(protocols, args.bags_dir)
    log(f"hydroarm-experiments: {len(planned)} runs of "
        f"{', '.join(p.name for p in protocols)} -> {args.bags_dir}/")
    walls: dict[str, float] = {}
    counters: dict[str, Mapping[str, int]] = {}
    if not args.skip_runs:
        try:
            records = run_job(planned, jobs=args.jobs, progress=log, timeout=args.timeout)
        except RunFailed as err:
            print(f"ERROR: {err}", file=sys.stderr)
            return 1
        walls = {r.planned.label: r.wall_time for r in records}
        counters = {r.planned.label: r.plant for r in records}
    try:
        model = ArmModel.from_config()
        result = analyse_job(planned, model, bound=not args.no_bound, log=log)
    except HydroarmError as err:
        print(f"ERROR: {err}", file=sys.stderr)
        return 1

    out_dir = args.out.parent
    reports = []
    for p in protocols:
        runs = dict(result.metrics.get(p.name, {}))
        checks = protocol_checks(p.name, p.claims, runs)
        table = compare_table_text(p, runs, result.analyses.get(p.name, {}))
        log("")
        log(f"== {p.title}" + (" (quick)" if p.is_quick else ""))
        log(table)
        for c in checks:
            log(c.line)
        figures = () if args.no_plots else _plots(planned, p, result.data, out_dir, model, log)
        reports.append(ProtocolReport(p, runs, tuple(checks), table, figures,
                                      {pr.run.name: str(pr.bag_dir) for pr in planned
                                       if pr.protocol.name == p.name}))
    job = JobReport(
        protocols=tuple(reports),
        command="hydroarm-experiments" + ("" if not argv else " " + shlex.join(list(argv))),
        quick=args.quick, wall_time=time.monotonic() - started, run_wall_times=walls,
        run_counters=counters,
        assumptions=tuple(assumptions()), pid_assumed=tuple(pid_assumptions()),
        commit=_git_commit(),
        machine=f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    path = write_report(job, args.out)
    checks_all = [c for r in reports for c in r.checks]
    failed = [c for c in checks_all if not c.passed]
    log("")
    log(f"report: {path}  ({len(checks_all) - len(failed)}/{len(checks_all)} checks PASS; "
        f"{time.monotonic() - started:.0f} s)")
    return 3 if (failed and args.strict) else 0


def main(argv: Sequence[str] | None = None) -> int:
    try:
        return command(argv)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
