"""`hydroarm-experiments`: the paper's Section 4 experiments end to end, and report.md.

    hydroarm-experiments                  # both protocols, every run, report/report.md (< 5 min)
    hydroarm-experiments --quick          # a few seconds of sim time per run (CI)
    hydroarm-experiments --protocol section_4_3 --out /tmp/r/report.md
    hydroarm-experiments --skip-runs      # re-analyse the bags already under bags/runs
    hydroarm-experiments --suite heldout  # only the held-out task suite (in process)
    hydroarm-experiments --suite sensitivity   # only the assumption sensitivity study
    hydroarm-experiments --suite wholetask     # only every method against the whole-task optimum

For every run of `config/experiments/*.yaml` it starts the node graph as separate processes
(see `launch.py`), records one bag under `bags/runs/<protocol>/<run>/`, prints a progress line,
then per protocol the `hydroarm-bag compare` table with the paper's figures beside it and the
PASS/FAIL line of every expected direction, and writes report.md with the plot command's
figures next to it. Then (not with --quick or --no-suites) the held-out task suite, the
assumption sensitivity study and every method against the whole-task optimum, in process on all
cores (`suite.py`, `study.py`, `wholetask.py`; the last also as wholetask.json beside the
report), whose sections go into the same report. Exit code: 0 when every run completed and
the report was
written (1 when a run failed, 2 on a bad protocol file, 3 with --strict when a check FAILs).
"""

from __future__ import annotations

import argparse
import json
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
from hydroarm_control.optimum.cache import OptimumCache

if TYPE_CHECKING:
    from hydroarm_control.bags.analysis import RunData

Log = Callable[[str], None]
# Runs are latency-bound (DDS round trips between six processes), so two share two cores well.
DEFAULT_JOBS = min(2, os.cpu_count() or 1)
SUITES = ("heldout", "sensitivity", "wholetask")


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
    ap.add_argument("--no-optimum", action="store_true",
                    help="skip issue 17's whole-task optimum along the Section 4.2 "
                         "pseudo-inverse's path (one trajectory optimisation, IPOPT)")
    ap.add_argument("--timeout", type=float, default=None,
                    help="wall-clock limit per run [s] (default 60 s + 4x the sim time)")
    ap.add_argument("--suite", action="append", choices=SUITES, metavar="NAME",
                    help="run only this in-process suite (heldout, sensitivity, wholetask; "
                         "repeatable), "
                         "no node graph; the report gets only its sections")
    ap.add_argument("--no-suites", action="store_true",
                    help="the protocols only, without the held-out suite and the study")
    ap.add_argument("--suite-jobs", type=int, default=None,
                    help="worker processes for the suites (default: every usable core)")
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


def _cpu_children() -> float:
    import resource

    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def run_suites(names: Sequence[str], command_text: str, jobs: int | None, log: Log,
               out_dir: Path | None = None) -> tuple[list[str], bool]:
    """The named in-process suites: their report sections, and whether all their goals held.
    `wholetask` also writes out_dir/wholetask.json and caches its optima under
    out_dir/.optimum-cache (none without out_dir)."""
    from hydroarm_control.experiments.study import load_study, run_study, study_section
    from hydroarm_control.experiments.suite import run_suite, suite_section
    from hydroarm_control.experiments.tasks import load_suite

    sections: list[str] = []
    all_ok = True
    for name in names:
        t0, cpu0 = time.monotonic(), _cpu_children()
        if name == "heldout":
            suite = load_suite()
            results = run_suite(suite, ArmModel.from_config(), jobs=jobs)
            wall = time.monotonic() - t0
            sections.append(suite_section(suite, results, command_text, wall))
            goals = [g for r in results for g in r.goals()]
            all_ok &= all(ok for _, ok, _ in goals)
            log(f"held-out suite: {len(results)} tasks, {sum(ok for _, ok, _ in goals)}/"
                f"{len(goals)} goals and directions hold; {wall:.0f} s wall, "
                f"{_cpu_children() - cpu0:.0f} CPU-s in the workers")
        elif name == "wholetask":
            from hydroarm_control.experiments import wholetask as wt
            from hydroarm_control.experiments.pool import default_jobs

            tasks = wt.study_tasks(ArmModel.from_config())
            cache = out_dir / ".optimum-cache" if out_dir is not None else None
            found = wt.run_study(tasks, jobs=jobs or default_jobs(), cache_dir=cache)
            wall = time.monotonic() - t0
            sections.append(wt.study_section(found, command_text, wall))
            if out_dir is not None:
                out_dir.mkdir(parents=True, exist_ok=True)
                (out_dir / "wholetask.json").write_text(
                    json.dumps(wt.study_json(found), indent=1), encoding="utf-8")
            solve = sum(v for r in found for v in r.optimum_solves.values())
            log(f"whole-task study: {len(found)} tasks x {len(found[0].rows)} methods; "
                f"{wall:.0f} s wall, {_cpu_children() - cpu0:.0f} CPU-s in the workers "
                f"({solve:.0f} s in the optimum's solves)")
        else:
            study = load_study()
            plants = run_study(study, jobs=jobs)
            wall = time.monotonic() - t0
            sections.append(study_section(study, plants, command_text, wall))
            checks = [c for p in plants for c in p.checks]
            all_ok &= all(c.passed for c in checks)
            log(f"sensitivity study: {len(plants)} plants, {sum(c.passed for c in checks)}/"
                f"{len(checks)} claim evaluations hold; {wall:.0f} s wall, "
                f"{_cpu_children() - cpu0:.0f} CPU-s in the workers")
    return sections, all_ok


def command(argv: Sequence[str] | None = None) -> int:
    args = _parse_args(argv)
    started = time.monotonic()
    log = lambda s: print(s, flush=True)  # noqa: E731
    command_text = "hydroarm-experiments" + ("" if not argv else " " + shlex.join(list(argv)))
    if args.suite:
        try:
            sections, ok = run_suites(args.suite, command_text, args.suite_jobs, log,
                                      args.out.parent)
        except HydroarmError as err:
            print(f"ERROR: {err}", file=sys.stderr)
            return 1
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("\n".join([
            f"# hydroarm: {', '.join(args.suite)} (in process)", "",
            f"Commit `{_git_commit()}`, {platform.machine()}, {os.cpu_count()} cores; "
            f"{time.monotonic() - started:.0f} s.", "", *sections]), encoding="utf-8")
        log(f"report: {args.out}  ({time.monotonic() - started:.0f} s)")
        return 3 if (not ok and args.strict) else 0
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
        result = analyse_job(planned, model, bound=not args.no_bound,
                             optimum=not args.no_optimum,
                             cache=OptimumCache(args.out.parent / ".optimum-cache"), log=log)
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
    extra: list[str] = []
    if not (args.quick or args.no_suites):
        log("")
        try:
            extra, _ = run_suites(SUITES, command_text, args.suite_jobs, log, out_dir)
        except HydroarmError as err:
            print(f"ERROR: {err}", file=sys.stderr)
            return 1
    job = JobReport(
        protocols=tuple(reports),
        command=command_text, extra_sections=tuple(extra),
        quick=args.quick, wall_time=time.monotonic() - started, run_wall_times=walls,
        run_counters=counters,
        assumptions=tuple(assumptions()), pid_assumed=tuple(pid_assumptions()),
        commit=_git_commit(),
        machine=(f"{platform.machine()}, {os.cpu_count()} cores, "
                 f"Python {platform.python_version()}"))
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
