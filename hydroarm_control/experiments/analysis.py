"""One bag -> `RunMetrics`: the experiments' metric registry (`EXPERIMENT_METRICS`: the bag
analysis of `hydroarm-bag analyse` plus the experiment-level figures) evaluated over the loaded
arrays, in SI.

The bag is read once (`load_run`); every figure works on those arrays. The issue 7 lower bound is
averaged over the run's commanded steps (`mean_flow_lower_bound`, an exact LP per sampled step,
solved offline).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from hydroarm_control.bags import metrics as bm
from hydroarm_control.bags.analysis import (
    Analysis,
    RunData,
    Window,
    analysis_of,
    load_run,
    whole_task_optimum_flow,
)
from hydroarm_control.bags.errors import BagError
from hydroarm_control.experiments.job import PlannedRun
from hydroarm_control.experiments.metrics import (  # noqa: F401 (the functions' old home)
    EXPERIMENT_METRICS,
    FILTERED_SPEED_KEY,
    OWN_SAMPLES,
    OWN_STATE_METHODS,
    RIPPLE_SPAN,
    ExperimentContext,
    RunMetrics,
    filtered_speed,
    joint_extras,
    own_states_flows,
    velocity_ripple,
)
from hydroarm_control.experiments.protocol import Protocol, RunSpec
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.model.config import LPM
from hydroarm_control.optimum.cache import OptimumCache

BOUND_SAMPLES = 600  # sampled steps per run for the lower bound (an LP each, ~1 ms)
# Figures 11 and 14: the path errors are measured over the protocol's stable period.
PATH_KEYS = ("max_position_error", "mean_position_error", "max_direction_error")


def _f(value: float | None) -> float:
    return math.nan if value is None or not math.isfinite(value) else float(value)


def _nan(value: float | None) -> float:
    return math.nan if value is None else float(value)


def path_errors_3d(run: RunData, reference: RunData, window: Window, span: float,
                   min_speed: float = 0.01) -> tuple[float, float, float, float]:
    """Figure 14's errors in 3-D (paths off the x = 0 plane): (max, mean position error [m],
    mean, 95th-percentile direction error [rad]) of `run` against `reference`'s path over
    `window`, both paths mean filtered over `span` as for the circle. The bag analysis
    projects onto the paper's x = 0 plane, which would flatten a horizontal circle to a line.
    A direction error near a path's self-crossing (a figure-eight's centre, revisited points)
    can match the other branch; the 95th percentile is reported rather than the maximum."""
    n = bm.samples_for(span, reference.t_state)
    ref_mask = window.mask(reference.t_state)
    ref_path = bm.mean_filter(reference.endpoint, n)[ref_mask]
    mask = window.mask(run.t_state)
    if ref_mask.sum() < 2 or mask.sum() < 2:
        return (math.nan,) * 4
    path = bm.mean_filter(run.endpoint, bm.samples_for(span, run.t_state))
    vel = bm.mean_filter(bm.velocities(run.t_state, path), bm.samples_for(span, run.t_state))
    try:
        dist, tangent = bm.nearest_on_path(path[mask], ref_path)
    except ValueError:
        return (math.nan,) * 4
    t = run.t_state[mask]
    ang = bm.direction_errors(vel[mask], tangent, min_speed)
    ok = ang[np.isfinite(ang)]
    return (float(np.max(dist)), bm.time_average(t, dist),
            float(np.mean(ok)) if len(ok) else math.nan,
            float(np.percentile(ok, 95)) if len(ok) else math.nan)


def smoothed_reference(reference: RunData, span: float) -> RunData:
    """A run with its endpoint path mean-filtered over `span` [s], for Figure 14's errors.

    Both the run and its reference go through it, so the filter's own shrinking of a curved
    path cancels (a run against itself has zero error) and only the ripple is smoothed."""
    n = bm.samples_for(span, reference.t_state)
    return replace(reference, endpoint=bm.mean_filter(reference.endpoint, n))


def run_metrics(data: RunData, reference: RunData | None, protocol: Protocol, run: RunSpec,
                model: ArmModel, *, bound: bool = True,
                bound_samples: int = BOUND_SAMPLES,
                whole_task: tuple[float | None, str] | None = None
                ) -> tuple[RunMetrics, Analysis]:
    """All figures of one run over the protocol's analysis window (SI, NaN when unavailable),
    and the bag analysis they come from (with the lower bound filled in when computed).
    `whole_task` is issue 17's optimum along the pseudo-inverse reference's path [m^3/s] (solved
    once per protocol, `protocol_whole_task`): with it the registry's `whole_task_share`."""
    window = Window.parse(protocol.analysis_window)
    ref = None if reference is None else smoothed_reference(reference, protocol.motion_filter)
    ctx = ExperimentContext(data, window, model, ref, velocity_filter=protocol.motion_filter,
                            lower_bound=bound, bound_samples=bound_samples, cut_share=False,
                            motion_filter=protocol.motion_filter,
                            own_states=bound and run.method in OWN_STATE_METHODS,
                            optimum=whole_task is not None, whole_task=whole_task)
    a = analysis_of(ctx, EXPERIMENT_METRICS)
    if ref is not None:  # Figures 11 and 14: the errors over the stable period only
        path = ExperimentContext(smoothed_reference(data, protocol.motion_filter),
                                 Window.parse(protocol.path_window), model, ref,
                                 velocity_filter=protocol.motion_filter, lower_bound=False)
        a = a.with_si(**EXPERIMENT_METRICS.evaluate(path, PATH_KEYS))
    v = a.si
    # Through `_f` (None and non-finite -> NaN) as the bag analysis' figures always went; the
    # experiment-level ones are NaN already where unavailable.
    finite = {k: _f(v[k]) for k in (
        "mean_system_flow", "peak_system_flow", "mean_demand_flow", "peak_demand_flow",
        "peak_demand_before", "mean_theoretical_flow", "energy", "mean_power", "path_speed",
        "max_position_error", "mean_position_error", "max_direction_error",
        "saturated_fraction", "mean_compute_time", "p99_compute_time")}
    plain = {k: _nan(v[k]) for k in (
        "cumulative_flow", "mean_endpoint_speed", "max_velocity_step", "limit_violation",
        "min_limit_margin", "ripple", "ripple_hz", "own_method_flow", "own_pinv_flow",
        "own_bound_flow", "whole_task_optimum_flow", "whole_task_share")}
    speeds = ctx.joints["mean_joint_speeds"]
    assert isinstance(speeds, tuple)
    metrics = RunMetrics(
        protocol=protocol.name, run=run.name, method=run.method,
        q_max=protocol.run_q_max(run), q_f=protocol.q_f, window=protocol.analysis_window,
        **finite, **plain, mean_joint_speeds=speeds,
        lower_bound_flow=_f(v["lower_bound_flow"]) if bound else math.nan,
        ripple_joint=ctx.ripple[1], role=run.role,
        fallback_steps=int(_f(v["fallback_steps"])) if v["fallback_steps"] is not None else 0,
        steps=int(_nan(v["steps"])),
        bag=data.path,
    )
    return metrics, a


@dataclass(frozen=True)
class JobAnalysis:
    """Every run of a job: metrics and bag analyses by protocol then run, loaded runs by
    (protocol, run)."""

    metrics: Mapping[str, Mapping[str, RunMetrics]]
    analyses: Mapping[str, Mapping[str, Analysis]]
    data: Mapping[tuple[str, str], RunData]


def protocol_whole_task(protocol: Protocol, data: Mapping[tuple[str, str], RunData],
                        model: ArmModel, cache: OptimumCache | None = None
                        ) -> tuple[float | None, str] | None:
    """Issue 17's whole-task optimum [m^3/s] along the protocol's reference path over its
    analysis window, when the protocol is its own reference and that run is the
    pseudo-inverse (Section 4.2: the task every method of it is judged on); else None.
    With `cache`, a solve of the same recorded joints and limits is read back, not repeated."""
    ref = protocol.reference
    run = data.get((ref.protocol, ref.run))
    if ref.protocol != protocol.name or run is None or run.method != "pseudo_inverse":
        return None
    window = Window.parse(protocol.analysis_window)
    if cache is None:
        return whole_task_optimum_flow(run, model, window)
    sel = window.mask(run.t_state)
    cyl = model.cylinders
    key = cache.key_of("bag_mean_flow", (run.t_state[sel], run.q[sel], run.endpoint[sel],
                                          model.lower, model.upper, model.velocity_limits,
                                          cyl.area_extend, cyl.area_retract, cyl.b, cyl.c,
                                          cyl.phi),
                       (protocol.analysis_window, model.config.hydraulics))
    def solve() -> dict[str, object]:
        value, note = whole_task_optimum_flow(run, model, window)
        return {"value": value, "note": note}

    hit, _ = cache.solved(key, solve)
    return (None if hit["value"] is None else float(hit["value"])), str(hit["note"])


def analyse_job(planned: Sequence[PlannedRun], model: ArmModel, *, bound: bool = True,
                optimum: bool = True, cache: OptimumCache | None = None,
                log: Callable[[str], None] = print) -> JobAnalysis:
    """RunMetrics and bag analyses of every run, by protocol then run name, and the loaded
    runs by (protocol, run). With `optimum`, issue 17's whole-task optimum is solved once per
    protocol that is its own pseudo-inverse reference and every run's share of its cut given."""
    data: dict[tuple[str, str], RunData] = {}
    for pr in planned:
        data[(pr.protocol.name, pr.run.name)] = load_run(pr.bag_dir, model)
    whole: dict[str, tuple[float | None, str] | None] = {}
    if optimum:
        for p in {pr.protocol.name: pr.protocol for pr in planned}.values():
            t0 = time.monotonic()
            whole[p.name] = protocol_whole_task(p, data, model, cache)
            if whole[p.name] is not None:
                best, why = whole[p.name]  # type: ignore[misc]
                shown = f"{best / LPM:.3f} L/min" if best is not None else why
                log(f"  whole-task optimum along {p.reference.protocol}/{p.reference.run}: "
                    f"{shown} in {time.monotonic() - t0:.1f} s")
    metrics: dict[str, dict[str, RunMetrics]] = {}
    analyses: dict[str, dict[str, Analysis]] = {}
    for pr in planned:
        ref_key = (pr.protocol.reference.protocol, pr.protocol.reference.run)
        ref = data.get(ref_key)
        if ref is None:
            raise BagError(f"{pr.label}: reference run {'/'.join(ref_key)} has no bag")
        t0 = time.monotonic()
        m, a = run_metrics(data[(pr.protocol.name, pr.run.name)], ref, pr.protocol, pr.run,
                           model, bound=bound, whole_task=whole.get(pr.protocol.name))
        metrics.setdefault(pr.protocol.name, {})[pr.run.name] = m
        analyses.setdefault(pr.protocol.name, {})[pr.run.name] = a
        log(f"  analysed {pr.label} in {time.monotonic() - t0:.1f} s")
    return JobAnalysis(metrics, analyses, data)


