"""One bag -> `RunMetrics`: the bag analysis of `hydroarm-bag analyse`, plus the experiment-level
figures (joint-limit excursion, velocity steps, per-joint speeds) from the same loaded arrays.

The bag is read once (`load_run`); `analyse` and the extras work on those arrays. The issue 7
lower bound is averaged over the run's commanded steps (`lower_bound_average`, an exact LP per
sampled step, solved offline).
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
    analyse,
    load_run,
    lower_bound_average,
)
from hydroarm_control.bags.errors import BagError
from hydroarm_control.experiments.job import PlannedRun
from hydroarm_control.experiments.metrics import RunMetrics
from hydroarm_control.experiments.protocol import Protocol, RunSpec
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.model.config import LPM

BOUND_SAMPLES = 600  # sampled steps per run for the lower bound (an LP each, ~1 ms)
OWN_SAMPLES = 300  # sampled steps per run for the share on the run's own states
OWN_STATE_METHODS = ("flow_optimization", "optimal")  # the runs whose own-state share is shown


def own_states_flows(data: RunData, model: ArmModel, window: Window, *,
                     samples: int = OWN_SAMPLES) -> tuple[float, float, float]:
    """(Q_method, Q_pi, Q_bound) averaged over sampled steps of the run's own states [m^3/s].

    At each sampled setpoint step: q the last measured joint state, q_dot the commanded joint
    velocities, x_a = J(q) q_dot the endpoint velocity that command achieves at that pose.
    Q_method = eq 17-19 demand of q_dot; Q_pi = that of the pure eq 14 pseudo-inverse J+ x_a (no
    limit handling); Q_bound = the instantaneous lower bound for x_a (`flow_lower_bound`).
    Judging the method against Q_pi and Q_bound of the same x_a means a method cannot earn a
    share by slowing down, and the bound follows the method's own poses, not the baseline's
    (issue 13). NaN when the bound is unavailable or no step can be sampled."""
    try:
        from hydroarm_control.resolution.optimal import flow_lower_bound
    except Exception:  # noqa: BLE001 (optional solver)
        return math.nan, math.nan, math.nan
    from hydroarm_control.resolution.base import ResolutionParams

    params = ResolutionParams.from_config(model.config)
    idx = np.flatnonzero(window.mask(data.t_setpoint))
    if len(idx) == 0 or len(data.t_state) == 0:
        return math.nan, math.nan, math.nan
    if len(idx) > samples:
        idx = idx[np.linspace(0, len(idx) - 1, samples).round().astype(int)]
    state = np.searchsorted(data.t_state, data.t_setpoint[idx], side="right") - 1
    qm, qp, qb = [], [], []
    for i, j in zip(idx, state, strict=True):
        if j < 0:
            continue
        q, qdot = data.q[j], data.qdot_setpoint[i]
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qdot))):
            continue
        jac = model.position_jacobian(q)
        xa = jac @ qdot
        if float(np.linalg.norm(xa)) < 1e-6:
            continue
        try:
            bound = flow_lower_bound(model, q, xa, params)
        except Exception:  # noqa: BLE001 (a failed LP is skipped, as in the bag analysis)
            continue
        qm.append(model.demand_flow(q, qdot))
        qp.append(model.demand_flow(q, np.linalg.pinv(jac) @ xa))
        qb.append(bound)
    if not qm:
        return math.nan, math.nan, math.nan
    return float(np.mean(qm)), float(np.mean(qp)), float(np.mean(qb))


def _f(value: float | None, factor: float = 1.0) -> float:
    return math.nan if value is None or not math.isfinite(value) else float(value) * factor


def joint_extras(data: RunData, model: ArmModel, window: Window) -> dict[str, object]:
    """Per-joint figures: mean |q_dot_i| in the window [rad/s] (Figure 9), the largest step
    change of a commanded joint velocity in the window [rad/s], and over the whole run the
    largest excursion past a Table 1 limit and the smallest margin to one [rad]."""
    ms = window.mask(data.t_state)
    t, qd = data.t_state[ms], data.qdot[ms]
    speeds = tuple(bm.time_average(t, np.abs(qd[:, j])) if len(t) else math.nan
                   for j in range(qd.shape[1]))
    msp = window.mask(data.t_setpoint)
    v = data.qdot_setpoint[msp]
    step = float(np.nanmax(np.abs(np.diff(v, axis=0)))) if len(v) > 1 else math.nan
    q = data.q[np.all(np.isfinite(data.q), axis=1)]
    if len(q):
        below = model.lower[None, :] - q
        above = q - model.upper[None, :]
        violation = float(max(0.0, np.max(below), np.max(above)))
        margin = float(np.min(np.minimum(-below, -above)))
    else:
        violation = margin = math.nan
    return {"mean_joint_speeds": speeds, "max_velocity_step": step,
            "limit_violation": violation, "min_limit_margin": margin}


PATH_KEYS = ("max_position_error_mm", "avg_position_error_mm", "max_direction_error_deg")
FILTERED_SPEED_KEY = "avg_filtered_speed_mm_s"  # added to the bag analysis' values [mm/s]
RIPPLE_SPAN = 0.25  # [s] joint-velocity ripple = q_dot minus its moving average over this span


def velocity_ripple(data: RunData, window: Window) -> tuple[float, str, float]:
    """The largest joint-velocity ripple in the window: (rms of q_dot_i minus its 0.25 s moving
    average [rad/s], that joint's name, the ripple's dominant frequency [Hz]). A smooth motion
    has almost none; a joint oscillating around its setpoint shows up here."""
    ms = window.mask(data.t_state)
    t, qd = data.t_state[ms], data.qdot[ms]
    if len(t) < 8:
        return math.nan, "", math.nan
    n = bm.samples_for(RIPPLE_SPAN, t)
    hf = qd - bm.mean_filter(qd, n)
    rms = np.sqrt(np.nanmean(hf ** 2, axis=0))
    j = int(np.nanargmax(rms))
    dt = float(np.median(np.diff(t)))
    spectrum = np.abs(np.fft.rfft(np.nan_to_num(hf[:, j])))
    freqs = np.fft.rfftfreq(len(t), dt)
    freq = float(freqs[1:][np.argmax(spectrum[1:])]) if len(freqs) > 1 else math.nan
    return float(rms[j]), data.joint_names[j], freq


def filtered_speed(data: RunData, window: Window, span: float) -> float:
    """Average endpoint speed [m/s] as Figure 13 shows it: the norm of the endpoint velocity
    (central differences of the forward-kinematics path) after a `span` [s] mean filter,
    time-averaged over the window."""
    # The plant re-sends step 0 until the chain answers: keep one sample per stamp (the last).
    t, keep = np.unique(data.t_state[::-1], return_index=True)
    pos = data.endpoint[::-1][keep]
    if len(t) < 3:
        return math.nan
    vel = bm.mean_filter(bm.velocities(t, pos), bm.samples_for(span, t))
    ms = window.mask(t)
    if ms.sum() < 2:
        return math.nan
    return bm.time_average(t[ms], np.linalg.norm(vel[ms], axis=1))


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
                bound_samples: int = BOUND_SAMPLES) -> tuple[RunMetrics, Analysis]:
    """All figures of one run over the protocol's analysis window (SI, NaN when unavailable),
    and the bag analysis they come from (with the lower bound filled in when computed)."""
    window = Window.parse(protocol.analysis_window)
    ref = None if reference is None else smoothed_reference(reference, protocol.motion_filter)
    a = analyse(data, ref, window, model=model, lower_bound=False,
                velocity_filter=protocol.motion_filter)
    if ref is not None:  # Figures 11 and 14: the errors over the stable period only
        path = analyse(smoothed_reference(data, protocol.motion_filter), ref,
                       Window.parse(protocol.path_window), model=model,
                       lower_bound=False, velocity_filter=protocol.motion_filter)
        a = replace(a, values={**a.values, **{k: path.values.get(k) for k in PATH_KEYS}})
    lower = math.nan
    own = (math.nan, math.nan, math.nan)
    if bound and run.method in OWN_STATE_METHODS:
        own = own_states_flows(data, model, window)
    if bound:
        value, note = lower_bound_average(data, model, window, samples=bound_samples)
        lower = _f(value, LPM)
        a = replace(a, values={**a.values, "avg_flow_lower_bound_lpm": value},
                    notes=a.notes + ((note,) if note else ()))
    speed = filtered_speed(data, window, protocol.motion_filter)
    a = replace(a, values={**a.values, FILTERED_SPEED_KEY: speed * 1e3})
    v = a.values
    mh = window.mask(data.t_hps)
    cumulative = bm.integral(data.t_hps[mh], data.pump_flow[mh]) if mh.sum() > 1 else math.nan
    duration = _f(v.get("duration_s"))
    sat = _f(v.get("saturated_time_s"))
    extras = joint_extras(data, model, window)
    ripple, ripple_joint, ripple_hz = velocity_ripple(data, window)
    metrics = RunMetrics(
        protocol=protocol.name, run=run.name, method=run.method,
        q_max=protocol.run_q_max(run), q_f=protocol.q_f, window=protocol.analysis_window,
        mean_system_flow=_f(v.get("avg_system_flow_lpm"), LPM),
        peak_system_flow=_f(v.get("peak_system_flow_lpm"), LPM),
        mean_demand_flow=_f(v.get("avg_demand_flow_lpm"), LPM),
        peak_demand_flow=_f(v.get("peak_demand_flow_lpm"), LPM),
        peak_demand_before=_f(v.get("peak_unsaturated_demand_lpm"), LPM),
        mean_theoretical_flow=_f(v.get("avg_theoretical_joint_flow_lpm"), LPM),
        energy=_f(v.get("energy_kj"), 1e3),
        mean_power=_f(v.get("avg_power_w")),
        cumulative_flow=cumulative,
        mean_endpoint_speed=speed,
        path_speed=_f(v.get("avg_endpoint_speed_mm_s"), 1e-3),
        max_position_error=_f(v.get("max_position_error_mm"), 1e-3),
        mean_position_error=_f(v.get("avg_position_error_mm"), 1e-3),
        max_direction_error=math.radians(_f(v.get("max_direction_error_deg"))),
        saturated_fraction=sat / duration if duration > 0 else math.nan,
        mean_compute_time=_f(v.get("compute_time_mean_ms"), 1e-3),
        p99_compute_time=_f(v.get("compute_time_p99_ms"), 1e-3),
        mean_joint_speeds=extras["mean_joint_speeds"],  # type: ignore[arg-type]
        lower_bound_flow=lower,
        own_method_flow=own[0], own_pinv_flow=own[1], own_bound_flow=own[2],
        max_velocity_step=extras["max_velocity_step"],  # type: ignore[arg-type]
        limit_violation=extras["limit_violation"],  # type: ignore[arg-type]
        min_limit_margin=extras["min_limit_margin"],  # type: ignore[arg-type]
        ripple=ripple, ripple_joint=ripple_joint, ripple_hz=ripple_hz,
        role=run.role,
        fallback_steps=int(_f(v.get("fallback_steps")) if v.get("fallback_steps") is not None
                           else 0),
        steps=int(window.mask(data.t_flow).sum()),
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


def analyse_job(planned: Sequence[PlannedRun], model: ArmModel, *, bound: bool = True,
                log: Callable[[str], None] = print) -> JobAnalysis:
    """RunMetrics and bag analyses of every run, by protocol then run name, and the loaded
    runs by (protocol, run)."""
    data: dict[tuple[str, str], RunData] = {}
    for pr in planned:
        data[(pr.protocol.name, pr.run.name)] = load_run(pr.bag_dir, model)
    metrics: dict[str, dict[str, RunMetrics]] = {}
    analyses: dict[str, dict[str, Analysis]] = {}
    for pr in planned:
        ref_key = (pr.protocol.reference.protocol, pr.protocol.reference.run)
        ref = data.get(ref_key)
        if ref is None:
            raise BagError(f"{pr.label}: reference run {'/'.join(ref_key)} has no bag")
        t0 = time.monotonic()
        m, a = run_metrics(data[(pr.protocol.name, pr.run.name)], ref, pr.protocol, pr.run,
                           model, bound=bound)
        metrics.setdefault(pr.protocol.name, {})[pr.run.name] = m
        analyses.setdefault(pr.protocol.name, {})[pr.run.name] = a
        log(f"  analysed {pr.label} in {time.monotonic() - t0:.1f} s")
    return JobAnalysis(metrics, analyses, data)


