"""Many in-process runs in parallel, with a progress bar, and their results as `RunData`.

The held-out suite and the sensitivity study make dozens of runs of the in-process lock-step
runner (`experiments.inprocess`, plant + chain cores in one process, no DDS). `run_many` spreads
them over worker processes (one per core by default) and draws a progress bar on stderr;
`result_data` turns an `InProcessResult` into the `RunData` the bag analysis works on, so the
suite and the study are measured by exactly the code that measures the node graph's bags.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Any, TextIO

import numpy as np

from hydroarm_control.bags.analysis import RunData
from hydroarm_control.experiments.errors import ExperimentArgumentError
from hydroarm_control.experiments.inprocess import InProcessResult, InProcessRun, run_inprocess


@dataclass(frozen=True)
class PoolRun:
    """One run of a pool: a key (unique), the runner's settings, and labels for the data."""

    key: tuple[str, ...]
    run: InProcessRun
    method: str
    info: Mapping[str, Any] = field(default_factory=dict)


def _make(item: PoolRun) -> tuple[tuple[str, ...], InProcessResult]:
    return item.key, run_inprocess(item.run)


class ProgressBar:
    """`[#######.......]  12/40 runs  31 s` on one line of `stream`, redrawn as runs finish."""

    def __init__(self, total: int, label: str, stream: TextIO | None = None,
                 width: int = 30) -> None:
        self.total, self.label, self.width = total, label, width
        self.stream = stream if stream is not None else sys.stderr
        self.done = 0
        self.started = time.monotonic()
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last = -1

    def step(self, n: int = 1) -> None:
        self.done += n
        filled = int(self.width * self.done / max(self.total, 1))
        text = (f"{self.label} [{'#' * filled}{'.' * (self.width - filled)}] "
                f"{self.done}/{self.total} runs  {time.monotonic() - self.started:.0f} s")
        if self._tty:
            self.stream.write("\r" + text + ("\n" if self.done >= self.total else ""))
        else:  # a log file: one line per tenth, not per run
            tenth = 10 * self.done // max(self.total, 1)
            if tenth != self._last or self.done >= self.total:
                self.stream.write(text + "\n")
                self._last = tenth
        self.stream.flush()


def default_jobs() -> int:
    """Worker processes: the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def run_many(items: Sequence[PoolRun], *, jobs: int | None = None, label: str = "runs",
             progress: bool = True,
             on_result: Callable[[PoolRun, InProcessResult], None] | None = None,
             ) -> dict[tuple[str, ...], InProcessResult]:
    """Every run of `items`, `jobs` at a time in worker processes (1: in this process)."""
    n = jobs if jobs is not None else default_jobs()
    bar = ProgressBar(len(items), label) if progress else None
    by_key = {it.key: it for it in items}
    if len(by_key) != len(items):
        raise ExperimentArgumentError("run keys must be unique")
    out: dict[tuple[str, ...], InProcessResult] = {}
    if n <= 1:
        for it in items:
            key, res = _make(it)
            out[key] = res
            if on_result is not None:
                on_result(it, res)
            if bar is not None:
                bar.step()
        return out
    with ProcessPoolExecutor(max_workers=n) as pool:
        futures = [pool.submit(_make, it) for it in items]
        for fut in as_completed(futures):
            key, res = fut.result()
            out[key] = res
            if on_result is not None:
                on_result(by_key[key], res)
            if bar is not None:
                bar.step()
    return out


def result_data(result: InProcessResult, name: str, method: str, *, q_max: float, q_f: float,
                supply_pressure: float, run_info: Mapping[str, Any] | None = None) -> RunData:
    """An in-process run as the `RunData` the bag analysis reads from a bag (SI, t in s).

    Every stream is sampled once per step at the step's stamp, as the recorder's messages are
    stamped; the chain's compute time is not measured in process (NaN)."""
    t = result.t
    n = len(t)
    nan = np.full(n, math.nan)
    return RunData(
        path="", name=name, method=method, run_info=dict(run_info or {}),
        joint_names=tuple(f"joint{i + 1}" for i in range(result.q.shape[1])),
        t_state=t, q=result.q, qdot=result.qdot, endpoint=result.endpoint,
        t_setpoint=t, q_setpoint=result.q_set, qdot_setpoint=result.qdot_set,
        t_hps=t, pump_flow=result.pump_flow, supply_pressure=result.supply_pressure,
        pressure_setpoint=np.full(n, supply_pressure), hps_q_max=np.full(n, q_max),
        hps_energy=nan,
        t_flow=t, demand_before=result.demand_flow_before, demand_after=result.demand_flow_after,
        q_f=np.full(n, q_f), q_max=np.full(n, q_max), saturated=result.saturated,
        compute_time=nan, fallback=np.zeros(n, dtype=bool),
        t_cmd=t, xdot_cmd=result.ee_velocity_cmd,
        t_target=t, target=result.target)
