"""The main job: every run of the Section 4 protocols, as separate node processes, one bag each.

`plan_job()` lays the runs out (bag and log directories), `run_job()` makes them (one after the
other, or `jobs` at a time: each run is alone on its own ROS domain and lock-stepped on sim time,
so parallel runs give the same bags), printing one progress line per run.
"""

from __future__ import annotations

import re
import shutil
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from hydroarm_control.experiments.graph import launch_plan
from hydroarm_control.experiments.launch import DomainAllocator, LaunchResult, RunFailed, launch
from hydroarm_control.experiments.protocol import Protocol, RunSpec


@dataclass(frozen=True)
class PlannedRun:
    protocol: Protocol
    run: RunSpec
    bag_dir: Path
    log_dir: Path

    @property
    def label(self) -> str:
        return f"{self.protocol.name}/{self.run.name}"


@dataclass(frozen=True)
class RunRecord:
    planned: PlannedRun
    wall_time: float  # [s]
    domain_id: int
    plant: Mapping[str, int] = field(default_factory=dict)  # steps, re-sends, timeouts, ...

    @property
    def deterministic(self) -> bool | None:
        """True when the plant never stepped without the chain's command (lock-step held);
        None when the plant's summary line was not found."""
        if "timeouts" not in self.plant:
            return None
        return self.plant["timeouts"] == 0


_SUMMARY = re.compile(r"finished at t = .*?; (?P<counts>(?:[a-z -]+ \d+(?:, )?)+)\s*$", re.M)


def plant_summary(log_dir: Path, plant: str = "sim_plant") -> dict[str, int]:
    """The counters of sim_plant's last line ("steps 720, re-sends 0, timeouts 0, ..."), or {}."""
    try:
        text = (log_dir / f"{plant}.err").read_text(encoding="utf-8", errors="replace")
        text += (log_dir / f"{plant}.out").read_text(encoding="utf-8", errors="replace")
    except OSError:
        return {}
    found = _SUMMARY.findall(text)
    if not found:
        return {}
    out: dict[str, int] = {}
    for part in found[-1].split(","):
        words = part.strip().rsplit(" ", 1)
        if len(words) == 2 and words[1].isdigit():
            out[words[0].replace("re-sends", "resends").replace(" ", "_")] = int(words[1])
    return out


def plan_job(protocols: Sequence[Protocol], bags_dir: Path) -> list[PlannedRun]:
    """One PlannedRun per run: bags under bags_dir/<protocol>/<run>, logs under
    bags_dir/<protocol>/_logs/<run>."""
    return [PlannedRun(p, r, bags_dir / p.name / r.name, bags_dir / p.name / "_logs" / r.name)
            for p in protocols for r in p.runs]


def run_job(planned: Sequence[PlannedRun], *, jobs: int = 1,
            progress: Callable[[str], None] = print, timeout: float | None = None,
            bin_dir: Path | None = None) -> list[RunRecord]:
    """Make every run; RunFailed (with the failing node's stderr tail) stops the job."""
    domains = DomainAllocator()
    lock = threading.Lock()
    done = [0]
    total = len(planned)

    def one(pr: PlannedRun) -> RunRecord:
        with lock:
            domain = domains.allocate()
        if pr.bag_dir.exists():
            shutil.rmtree(pr.bag_dir)  # a bag directory per run; the recorder wants a new one
        pr.bag_dir.parent.mkdir(parents=True, exist_ok=True)
        plan = launch_plan(pr.protocol, pr.run, pr.bag_dir, pr.log_dir, timeout=timeout)
        t0 = time.monotonic()
        try:
            result: LaunchResult = launch(plan, domain_id=domain, bin_dir=bin_dir)
        finally:
            with lock:
                domains.release(domain)
        if not pr.bag_dir.exists():
            raise RunFailed(f"{pr.label}: the recorder left no bag at {pr.bag_dir}",
                            node="bag_recorder")
        wall = time.monotonic() - t0
        counts = plant_summary(pr.log_dir)
        record = RunRecord(pr, result.wall_time, domain, counts)
        with lock:
            done[0] += 1
            sim = pr.protocol.sim_end
            warn = ""
            if record.deterministic is False:
                warn = (f"  WARNING: the plant stepped {counts['timeouts']} times without a "
                        "valve command (timeouts): this run is not reproducible")
            progress(f"[{done[0]}/{total}] {pr.label}: {sim:.1f} s sim time in {wall:.1f} s "
                     f"({sim / wall:.2f}x real time), method {pr.run.method} -> {pr.bag_dir}"
                     + warn)
        return record

    if jobs <= 1:
        return [one(pr) for pr in planned]
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        return list(pool.map(one, planned))
