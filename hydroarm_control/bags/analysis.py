"""The paper's Section 4 metrics of one recorded run (and against a reference run).

    from hydroarm_control.bags import analyse
    a = analyse("bags/sat_asfo", reference="bags/nosat_pinv", window="10:40")
    a["avg_endpoint_speed_mm_s"], a["max_direction_error_deg"]

What is measured, and from which topic (times are header stamps, sim time when it runs from 0):

- system flow (pump_flow of hps_state, the flow meter at the HPS outlet, Figures 10 and 12),
  average (time-weighted) and peak [L/min];
- demand flow Q_kn (demand_flow_after of flow_estimate, eq 22) and the unsaturated demand Q_d
  before eqs 20-21 (demand_flow_before, eq 17) [L/min];
- energy E_c = integral p Q dt (eq 38) with p the system pressure setting (pressure_setpoint,
  12 MPa: the paper's 80.128 kJ is 12 MPa x 6677.3 mL) and Q = pump_flow [kJ], the average power
  E_c / T [W], and the same integral at the measured outlet pressure (supply_pressure) [kJ];
- theoretical joint flow, eq 18 summed over joints from the desired joint velocities of
  joint_setpoint (Figure 8; joint_states if no setpoints were recorded) [L/min];
- average endpoint speed: path length of the forward kinematics (eq 3) of the recorded joint
  positions over the elapsed time (Section 4.3) [mm/s];
- with a reference run (the "normal trajectory", Figure 11): in the x = 0 plane, the distance of
  each endpoint point to the reference path curve, max and average [mm] (Figure 14), and the
  largest angle between the endpoint velocity and the reference path tangent at the nearest point
  [deg] (velocity by central differences after a 50 ms mean filter, ignored below 10 mm/s);
- time saturated (saturated flag of flow_estimate) [s]; compute time per step, mean and p99 [ms];
- issue 7: the instantaneous flow lower bound (`resolution.optimal.flow_lower_bound`) at the
  recorded (q, commanded xdot) steps, averaged [L/min]; with a pseudo_inverse reference, the share
  of the possible reduction captured: (D_ref - D) / (D_ref - B_ref) with D the average demand flow
  and B_ref the bound averaged over the reference run's steps [%].
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hydroarm_base.typing import FloatArray
from hydroarm_control.bags import metrics as m
from hydroarm_control.bags.errors import BagError
from hydroarm_control.bags.reader import (
    SIM_TIME_LIMIT_NS,
    Bag,
    DiagnosticSeries,
    JointSeries,
    ProgressFn,
    ValuesSeries,
    decode_stamped_doubles,
)
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.model.config import LPM
from hydroarm_msgs_py import topics as contract

PLANE = (1, 2)  # the x = 0 plane of Figure 11: (y, z) columns


# ---- topics and windows --------------------------------------------------------------------


@dataclass(frozen=True)
class RunTopics:
    """Full names of the topics the analysis reads, under one prefix."""

    joint_states: str
    joint_setpoint: str
    flow_estimate: str
    hps_state: str
    flow_values: str  # numeric twins, preferred when recorded (older bags have only the above)
    hps_values: str
    ee_velocity_cmd: str
    target_point: str

    @classmethod
    def under(cls, prefix: str = contract.DEFAULT_PREFIX) -> RunTopics:
        return cls(
            joint_states=contract.JOINT_STATES.resolve(prefix),
            joint_setpoint=contract.JOINT_SETPOINT.resolve(prefix),
            flow_estimate=contract.FLOW_ESTIMATE.resolve(prefix),
            hps_state=contract.HPS_STATE.resolve(prefix),
            flow_values=contract.FLOW_VALUES.resolve(prefix),
            hps_values=contract.HPS_VALUES.resolve(prefix),
            ee_velocity_cmd=contract.EE_VELOCITY_CMD.resolve(prefix),
            target_point=contract.TARGET_POINT.resolve(prefix),
        )


@dataclass(frozen=True)
class Window:
    """A time window [s] on the run's clock (sim time; else seconds since the first message)."""

    start: float | None = None
    end: float | None = None

    @classmethod
    def parse(cls, text: str | Window | tuple[float, float] | None) -> Window:
        """"10:40", "10:", ":40", "" or None (everything), or a (start, end) pair."""
        if text is None or isinstance(text, Window):
            return text or cls()
        if isinstance(text, (tuple, list)):
            if len(text) != 2:
                raise BagError(f"window must be (start, end), got {text!r}")
            return cls._checked(float(text[0]), float(text[1]))
        s = str(text).strip()
        if not s:
            return cls()
        if ":" not in s:
            raise BagError(f"window {text!r} must look like START:END in seconds, e.g. 10:40")
        a, b = s.split(":", 1)
        try:
            start = float(a) if a.strip() else None
            end = float(b) if b.strip() else None
        except ValueError:
            raise BagError(f"window {text!r} must look like START:END in seconds, "
                           "e.g. 10:40") from None
        return cls._checked(start, end)

    @classmethod
    def _checked(cls, start: float | None, end: float | None) -> Window:
        for v in (start, end):
            if v is not None and not math.isfinite(v):
                raise BagError(f"window bounds must be finite seconds, got {start}:{end}")
        if start is not None and end is not None and end <= start:
            raise BagError(f"window end {end} s must be after its start {start} s")
        return cls(start, end)

    def mask(self, t: FloatArray) -> NDArray[np.bool_]:
        ok = np.ones(len(t), bool)
        if self.start is not None:
            ok &= t >= self.start - 1e-9
        if self.end is not None:
            ok &= t <= self.end + 1e-9
        return ok

    def __str__(self) -> str:
        if self.start is None and self.end is None:
            return "whole run"
        a = "" if self.start is None else f"{self.start:g}"
        b = "" if self.end is None else f"{self.end:g}"
        return f"{a}:{b} s"


# ---- the recorded run as arrays ------------------------------------------------------------


@dataclass(frozen=True)
class RunData:
    """Everything the metrics and plots need from one bag, as numpy arrays (SI, t in s)."""

    path: str
    name: str
    method: str
    run_info: Mapping[str, Any]
    joint_names: tuple[str, ...]
    t_state: FloatArray
    q: FloatArray  # (N, 7) [rad]
    qdot: FloatArray  # (N, 7) [rad/s]
    endpoint: FloatArray  # (N, 3) tool position by forward kinematics [m]
    t_setpoint: FloatArray
    q_setpoint: FloatArray
    qdot_setpoint: FloatArray
    t_hps: FloatArray
    pump_flow: FloatArray  # [m^3/s]
    supply_pressure: FloatArray  # [Pa] measured at the pump outlet
    pressure_setpoint: FloatArray  # [Pa] the system pressure setting (eq 38's p)
    hps_q_max: FloatArray  # [m^3/s]
    hps_energy: FloatArray  # plant's running E_c [J]
    t_flow: FloatArray
    demand_before: FloatArray  # [m^3/s]
    demand_after: FloatArray
    q_f: FloatArray
    q_max: FloatArray
    saturated: NDArray[np.bool_]
    compute_time: FloatArray  # [s]
    fallback: NDArray[np.bool_]
    t_cmd: FloatArray
    xdot_cmd: FloatArray  # (N, 3) [m/s]
    t_target: FloatArray
    target: FloatArray  # (N, 3) [m]
    origin_ns: int = 0
    counts: Mapping[str, int] = field(default_factory=dict)


def _seconds(ns: NDArray[np.int64], origin: int) -> FloatArray:
    return (np.asarray(ns, np.int64) - origin).astype(np.float64) / 1e9


def _fk_positions(model: ArmModel, q: FloatArray) -> FloatArray:
    """Eq 3 at every row of q: tool positions [m] (Pinocchio, one pass per sample)."""
    import pinocchio as pin

    out = np.empty((len(q), 3))
    pm, pd, fid = model.pin_model, model.pin_model.createData(), model.tool_frame_id
    fk = pin.framesForwardKinematics
    for i in range(len(q)):
        fk(pm, pd, q[i])
        out[i] = pd.oMf[fid].translation
    return out


def _majority(values: list[str]) -> str:
    counts: dict[str, int] = {}
    for v in values:
        if v:
            counts[v] = counts.get(v, 0) + 1
    return max(counts, key=counts.__getitem__) if counts else ""


def load_run(path: str | os.PathLike[str] | Bag, model: ArmModel | None = None, *,
             prefix: str | None = None, progress: ProgressFn | None = None) -> RunData:
    """Read a run's topics in one pass and compute the endpoint path (forward kinematics)."""
    if isinstance(path, Bag):
        return _load(path, model, prefix, progress)
    with Bag(path) as bag:
        return _load(bag, model, prefix, progress)


def _load(bag: Bag, model: ArmModel | None, prefix: str | None,
          progress: ProgressFn | None) -> RunData:
    model = model or ArmModel.from_config()
    info = bag.run_info
    tp = RunTopics.under(prefix or str(info.get("prefix", contract.DEFAULT_PREFIX)))
    bag.require(tp.joint_states, "sensor_msgs/msg/JointState")
    wanted = [t for t in vars(tp).values() if bag.has(t)]
    if bag.has(tp.hps_values):
        wanted = [t for t in wanted if t != tp.hps_state]
    if bag.has(tp.flow_values) and info.get("method"):  # else flow_estimate names the method
        wanted = [t for t in wanted if t != tp.flow_estimate]
    raw = bag.collect(wanted, progress)
    names = model.joint_names

    def joints(topic: str) -> JointSeries | None:
        if topic not in raw:
            return None
        return JointSeries.from_raw(*raw[topic]).select(names).last_per_stamp()

    def diag(topic: str) -> DiagnosticSeries | None:
        return DiagnosticSeries.from_raw(*raw[topic]).last_per_stamp() if topic in raw else None

    js = joints(tp.joint_states)
    assert js is not None
    sp = joints(tp.joint_setpoint)
    def values(topic: str) -> ValuesSeries | None:
        return ValuesSeries.from_raw(*raw[topic]).last_per_stamp() if topic in raw else None

    # The numeric topics when recorded, else the DiagnosticArrays of older bags (same numbers).
    hps = values(tp.hps_values) or diag(tp.hps_state)
    fe_diag = diag(tp.flow_estimate)
    fe = values(tp.flow_values) or fe_diag
    cmd = (decode_stamped_doubles(*raw[tp.ee_velocity_cmd], 6) if tp.ee_velocity_cmd in raw
           else None)
    tgt = decode_stamped_doubles(*raw[tp.target_point], 3) if tp.target_point in raw else None

    firsts = [int(s[0]) for s in (js.time_ns, sp.time_ns if sp else None,
                                  hps.time_ns if hps else None, fe.time_ns if fe else None)
              if s is not None and len(s)]
    lasts = [int(s[-1]) for s in (js.time_ns,) if len(s)]
    origin = 0 if max(lasts + firsts) < SIM_TIME_LIMIT_NS else min(firsts)

    def t(ns: NDArray[np.int64] | None) -> FloatArray:
        return np.zeros(0) if ns is None else _seconds(ns, origin)

    empty2 = np.zeros((0, len(names)))
    method = str(info.get("method") or (_majority(fe_diag.strings("method")) if fe_diag else "")
                 or bag.name)
    return RunData(
        path=str(bag.path), name=bag.name, method=method, run_info=info, joint_names=names,
        t_state=t(js.time_ns), q=js.position, qdot=js.velocity,
        endpoint=_fk_positions(model, js.position),
        t_setpoint=t(sp.time_ns if sp else None),
        q_setpoint=sp.position if sp else empty2, qdot_setpoint=sp.velocity if sp else empty2,
        t_hps=t(hps.time_ns if hps else None),
        pump_flow=hps.floats("pump_flow") if hps else np.zeros(0),
        supply_pressure=hps.floats("supply_pressure") if hps else np.zeros(0),
        pressure_setpoint=hps.floats("pressure_setpoint") if hps else np.zeros(0),
        hps_q_max=hps.floats("q_max") if hps else np.zeros(0),
        hps_energy=hps.floats("energy") if hps else np.zeros(0),
        t_flow=t(fe.time_ns if fe else None),
        demand_before=fe.floats("demand_flow_before") if fe else np.zeros(0),
        demand_after=fe.floats("demand_flow_after") if fe else np.zeros(0),
        q_f=fe.floats("q_f") if fe else np.zeros(0),
        q_max=fe.floats("q_max") if fe else np.zeros(0),
        saturated=fe.bools("saturated") if fe else np.zeros(0, bool),
        compute_time=fe.floats("compute_time") if fe else np.zeros(0),
        fallback=fe.bools("fallback") if fe else np.zeros(0, bool),
        t_cmd=t(cmd[0] if cmd else None),
        xdot_cmd=cmd[1][:, :3] if cmd else np.zeros((0, 3)),
        t_target=t(tgt[0] if tgt else None), target=tgt[1] if tgt else np.zeros((0, 3)),
        origin_ns=origin, counts={k: len(v[0]) for k, v in raw.items()},
    )


# ---- metrics -------------------------------------------------------------------------------


@dataclass(frozen=True)
class MetricSpec:
    key: str
    label: str
    unit: str
    digits: int = 2
    relative: bool = True  # a % difference between runs means something (not for shares)


METRICS: tuple[MetricSpec, ...] = (
    MetricSpec("duration_s", "analysed time", "s", 2, relative=False),
    MetricSpec("avg_system_flow_lpm", "average system flow", "L/min", 3),
    MetricSpec("peak_system_flow_lpm", "peak system flow", "L/min", 3),
    MetricSpec("avg_demand_flow_lpm", "average demand flow", "L/min", 3),
    MetricSpec("peak_demand_flow_lpm", "peak demand flow", "L/min", 3),
    MetricSpec("avg_unsaturated_demand_lpm", "average demand before eqs 20-21", "L/min", 3),
    MetricSpec("peak_unsaturated_demand_lpm", "peak demand before eqs 20-21", "L/min", 3),
    MetricSpec("avg_theoretical_joint_flow_lpm", "theoretical joint flow (eq 18)", "L/min", 3),
    MetricSpec("energy_kj", "energy E_c (eq 38)", "kJ", 3),
    MetricSpec("avg_power_w", "average power", "W", 1),
    MetricSpec("energy_measured_kj", "energy at the measured pressure", "kJ", 3),
    MetricSpec("avg_endpoint_speed_mm_s", "average endpoint speed", "mm/s", 2),
    MetricSpec("max_position_error_mm", "max position error", "mm", 2),
    MetricSpec("avg_position_error_mm", "average position error", "mm", 2),
    MetricSpec("max_direction_error_deg", "max velocity direction error", "deg", 2),
    MetricSpec("saturated_time_s", "time saturated", "s", 2),
    MetricSpec("compute_time_mean_ms", "compute time per step, mean", "ms", 3),
    MetricSpec("compute_time_p99_ms", "compute time per step, p99", "ms", 3),
    MetricSpec("fallback_steps", "fallback steps", "", 0, relative=False),
    MetricSpec("avg_flow_lower_bound_lpm", "instantaneous flow lower bound", "L/min", 3),
    MetricSpec("possible_reduction_share_pct", "share of the per-step achievable cut", "%", 1,
               relative=False),
    MetricSpec("whole_task_optimum_lpm", "whole-task flow optimum (hydroarm-optimum)", "L/min",
               3),
    MetricSpec("whole_task_share_pct", "share of the whole-task achievable cut", "%", 1,
               relative=False),
)
METRIC_SPECS: Mapping[str, MetricSpec] = {s.key: s for s in METRICS}


@dataclass(frozen=True)
class Analysis:
    """Metrics of one run over one window; `values[key]` is None when not measurable."""

    bag: str
    name: str
    method: str
    window: Window
    values: Mapping[str, float | None]
    reference: str | None = None
    run_info: Mapping[str, Any] = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    def __getitem__(self, key: str) -> float | None:
        return self.values.get(key)

    def rows(self) -> Iterator[tuple[MetricSpec, float | None]]:
        for spec in METRICS:
            if spec.key in self.values:
                yield spec, self.values[spec.key]

    def format(self) -> str:
        lines = [f"{self.name}  (method {self.method}; window {self.window}"
                 + (f"; reference {self.reference})" if self.reference else ")")]
        width = max(len(f"{s.label} [{s.unit}]") for s in METRICS)
        for spec, value in self.rows():
            label = f"{spec.label} [{spec.unit}]" if spec.unit else spec.label
            lines.append(f"  {label:<{width}}  {format_value(value, spec.digits)}")
        lines.extend(f"  note: {n}" for n in self.notes)
        return "\n".join(lines)


def format_value(value: float | None, digits: int = 2) -> str:
    if value is None or not math.isfinite(value):
        return "n/a"
    return f"{value:.{digits}f}"


def _avg_peak(t: FloatArray, y: FloatArray, mask: NDArray[np.bool_]
              ) -> tuple[float | None, float | None]:
    tt, yy = t[mask], y[mask]
    ok = np.isfinite(yy)
    if ok.sum() == 0:
        return None, None
    return m.time_average(tt, yy) / LPM, float(np.max(yy[ok])) / LPM


@dataclass(frozen=True)
class PathErrors:
    """Endpoint errors against a reference path in the x = 0 plane, per joint-state sample."""

    t: FloatArray
    position: FloatArray  # [m]
    direction: FloatArray  # [rad], NaN where the endpoint is (nearly) still


def path_errors(run: RunData, reference: RunData, window: Window, *,
                velocity_filter: float = 0.05, min_speed: float = 0.01,
                reference_window: Window | None = None) -> PathErrors:
    """Figure 14: distance to the reference path curve and velocity-direction error.

    `velocity_filter` [s] mean-filters the endpoint velocity and the reference path used for the
    tangents (not for the distances, so the filter cannot shrink the circle into an error).
    """
    ref_mask = (reference_window or window).mask(reference.t_state)
    ref_plane = reference.endpoint[:, PLANE]
    ref_smooth = m.mean_filter(ref_plane, m.samples_for(velocity_filter, reference.t_state))
    ref_path = ref_plane[ref_mask]
    mask = window.mask(run.t_state)
    if ref_mask.sum() < 2 or mask.sum() < 2:
        raise BagError("not enough endpoint samples in the window for path errors")
    # Differentiate and filter over the whole run, then cut the window: no artificial edges.
    plane = run.endpoint[:, PLANE]
    vel_all = m.mean_filter(m.velocities(run.t_state, plane),
                            m.samples_for(velocity_filter, run.t_state))
    t = run.t_state[mask]
    try:
        dist, tangent = m.nearest_on_path(plane[mask], ref_path,
                                          tangent_path=ref_smooth[ref_mask])
    except ValueError as err:
        raise BagError(f"reference {reference.name}: {err}") from err
    vel = vel_all[mask]
    return PathErrors(t, dist, m.direction_errors(vel, tangent, min_speed))


def _joint_flow_average(model: ArmModel, t: FloatArray, q: FloatArray, qdot: FloatArray,
                        mask: NDArray[np.bool_]) -> float | None:
    if mask.sum() < 2:
        return None
    qq, vv = q[mask], qdot[mask]
    ok = np.all(np.isfinite(qq), axis=1) & np.all(np.isfinite(vv), axis=1)
    if ok.sum() < 2:
        return None
    flows = model.cylinders.joint_flows(qq[ok], vv[ok]).sum(axis=1)  # eq 18 [m^3/s]
    return m.time_average(t[mask][ok], flows) / LPM


BoundFn = Callable[[ArmModel, FloatArray, FloatArray, Any], float]


def _bound_function() -> tuple[BoundFn | None, str]:
    try:
        from hydroarm_control.resolution.optimal import flow_lower_bound
    except Exception as err:  # noqa: BLE001 (another engineer's module; optional)
        return None, f"flow lower bound unavailable ({type(err).__name__}: {err})"
    return flow_lower_bound, ""


def lower_bound_average(run: RunData, model: ArmModel, window: Window, *, samples: int = 1500,
                        progress: ProgressFn | None = None) -> tuple[float | None, str]:
    """Issue 7's instantaneous bound averaged over the run's steps in the window [L/min]."""
    fn, why = _bound_function()
    if fn is None:
        return None, why
    if len(run.t_cmd) == 0:
        return None, "flow lower bound needs ee_velocity_cmd (not recorded)"
    from hydroarm_control.resolution.base import ResolutionParams

    params = ResolutionParams.from_config(model.config)
    if len(run.q_max) and np.isfinite(run.q_max).any():
        finite = lambda a: float(a[np.isfinite(a)][-1])  # noqa: E731
        params = replace(params, q_max=finite(run.q_max))
    idx = np.flatnonzero(window.mask(run.t_cmd))
    if len(idx) == 0:
        return None, "no commanded endpoint velocity in the window"
    if samples and len(idx) > samples:
        idx = idx[np.linspace(0, len(idx) - 1, samples).round().astype(int)]
    state_idx = np.searchsorted(run.t_state, run.t_cmd[idx], side="right") - 1
    values, times, failures = [], [], 0
    for n, (i, j) in enumerate(zip(idx, state_idx, strict=True)):
        if j < 0:
            continue
        q, xdot = run.q[j], run.xdot_cmd[i]
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(xdot))):
            continue
        try:
            values.append(fn(model, q, xdot, params))
            times.append(run.t_cmd[i])
        except Exception:  # noqa: BLE001 (a failed LP is counted, not fatal)
            failures += 1
        if progress is not None and n % 100 == 0:
            progress(n, len(idx))
    if not values:
        return None, f"flow lower bound failed at every step ({failures})"
    note = f"flow lower bound failed at {failures} steps (skipped)" if failures else ""
    return float(np.mean(values)) / LPM, note


def whole_task_optimum(run: RunData, model: ArmModel, window: Window) -> tuple[float | None, str]:
    """Issue 17: the least mean demand flow any method could have used along this run's
    endpoint path in `window`, at its timing (`hydroarm_control.optimum`) [L/min]."""
    from hydroarm_control.optimum import (
        FlowKinematics,
        OptimumError,
        OptimumSettings,
        TaskPath,
        min_mean_flow,
    )

    t, first = np.unique(run.t_state, return_index=True)
    keep = window.mask(t)
    if keep.sum() < 3:
        return None, "whole-task optimum needs at least 3 joint states in the window"
    q, t = run.q[first][keep], t[keep]
    dts = np.diff(t)
    dt = float(np.median(dts))
    if float(np.max(np.abs(dts - dt))) > 0.05 * dt:
        return None, "whole-task optimum needs evenly stamped joint states (a lock-step run)"
    positions = run.endpoint[first][keep]
    try:
        path = TaskPath(positions=positions, dt=dt, q_guess=q)
        opt = min_mean_flow(FlowKinematics.of(model), path,
                            OptimumSettings(q_leak=model.config.hydraulics.q_leak,
                                            closure_tolerance=0.0))
    except OptimumError as err:
        return None, f"whole-task optimum unavailable: {err}"
    return opt.mean_flow / LPM, ""


def analyse(run: str | os.PathLike[str] | RunData, reference: str | os.PathLike[str] | RunData
            | None = None, window: str | Window | tuple[float, float] | None = None, *,
            model: ArmModel | None = None, lower_bound: bool = True, bound_samples: int = 1500,
            optimum: bool = False, whole_task: tuple[float | None, str] | None = None,
            velocity_filter: float | None = None, min_speed: float = 0.01,
            progress: ProgressFn | None = None) -> Analysis:
    """All metrics of one run (see the module docstring). `window` defaults to the run's
    `run_info["window"]` when the recorder was given one, else the whole run."""
    model = model or ArmModel.from_config()
    data = run if isinstance(run, RunData) else load_run(run, model, progress=progress)
    ref = (reference if isinstance(reference, RunData) or reference is None
           else load_run(reference, model, progress=progress))
    win = Window.parse(window) if window is not None else _default_window(data)
    if velocity_filter is None:
        velocity_filter = _run_number(data, "direction_filter_s", DEFAULT_VELOCITY_FILTER)
    notes: list[str] = []
    v: dict[str, float | None] = {}

    ms = win.mask(data.t_state)
    ts = data.t_state[ms]
    v["duration_s"] = float(ts[-1] - ts[0]) if len(ts) > 1 else 0.0

    mh = win.mask(data.t_hps)
    v["avg_system_flow_lpm"], v["peak_system_flow_lpm"] = _avg_peak(data.t_hps, data.pump_flow, mh)
    if mh.sum() > 1:
        # Eq 38 as the paper evaluates it: the system pressure p (the 12 MPa setting) times the
        # measured flow; the plant's measured outlet pressure sags when the pump saturates.
        p_set = data.pressure_setpoint[mh] if np.isfinite(data.pressure_setpoint[mh]).all() \
            else data.supply_pressure[mh]
        e = m.energy(data.t_hps[mh], p_set, data.pump_flow[mh])
        span = float(data.t_hps[mh][-1] - data.t_hps[mh][0])
        v["energy_kj"] = e / 1e3
        v["avg_power_w"] = e / span if span > 0 else None
        v["energy_measured_kj"] = m.energy(data.t_hps[mh], data.supply_pressure[mh],
                                           data.pump_flow[mh]) / 1e3
    else:
        v["energy_kj"] = v["avg_power_w"] = v["energy_measured_kj"] = None
        notes.append("no hps_state in the window: system flow and energy unavailable")

    mf = win.mask(data.t_flow)
    v["avg_demand_flow_lpm"], v["peak_demand_flow_lpm"] = _avg_peak(
        data.t_flow, data.demand_after, mf)
    v["avg_unsaturated_demand_lpm"], v["peak_unsaturated_demand_lpm"] = _avg_peak(
        data.t_flow, data.demand_before, mf)

    if len(data.t_setpoint):
        v["avg_theoretical_joint_flow_lpm"] = _joint_flow_average(
            model, data.t_setpoint, data.q_setpoint, data.qdot_setpoint,
            win.mask(data.t_setpoint))
    else:
        v["avg_theoretical_joint_flow_lpm"] = _joint_flow_average(
            model, data.t_state, data.q, data.qdot, ms)
        notes.append("theoretical joint flow from joint_states (no joint_setpoint recorded)")

    v["avg_endpoint_speed_mm_s"] = (m.average_speed(ts, data.endpoint[ms]) * 1e3
                                    if len(ts) > 1 else None)

    v["max_position_error_mm"] = v["avg_position_error_mm"] = None
    v["max_direction_error_deg"] = None
    if ref is not None:
        try:
            errs = path_errors(data, ref, win, velocity_filter=velocity_filter,
                               min_speed=min_speed)
        except BagError as err:
            notes.append(f"path errors unavailable: {err}")
        else:
            v["max_position_error_mm"] = float(np.max(errs.position)) * 1e3
            v["avg_position_error_mm"] = m.time_average(errs.t, errs.position) * 1e3
            d = errs.direction[np.isfinite(errs.direction)]
            v["max_direction_error_deg"] = float(np.degrees(d.max())) if len(d) else None

    if mf.sum():
        v["saturated_time_s"] = m.time_true(data.t_flow[mf], data.saturated[mf])
        ct = data.compute_time[mf]
        ct = ct[np.isfinite(ct)]
        v["compute_time_mean_ms"] = float(np.mean(ct)) * 1e3 if len(ct) else None
        v["compute_time_p99_ms"] = float(np.percentile(ct, 99)) * 1e3 if len(ct) else None
        v["fallback_steps"] = float(np.sum(data.fallback[mf]))
    else:
        for k in ("saturated_time_s", "compute_time_mean_ms", "compute_time_p99_ms",
                  "fallback_steps"):
            v[k] = None
        notes.append("no flow_estimate in the window: demand flow, saturation and timing "
                     "unavailable")

    v["avg_flow_lower_bound_lpm"] = v["possible_reduction_share_pct"] = None
    if lower_bound:
        bound, why = lower_bound_average(data, model, win, samples=bound_samples)
        v["avg_flow_lower_bound_lpm"] = bound
        if why:
            notes.append(why)
        if ref is not None and bound is not None and ref.method == "pseudo_inverse":
            ref_bound, why_ref = lower_bound_average(ref, model, win, samples=bound_samples)
            ref_demand, _ = _avg_peak(ref.t_flow, ref.demand_after, win.mask(ref.t_flow))
            v["possible_reduction_share_pct"] = m.share_of_reduction(
                ref_demand, v["avg_demand_flow_lpm"], ref_bound)
            if why_ref:
                notes.append(f"reference: {why_ref}")

    v["whole_task_optimum_lpm"] = v["whole_task_share_pct"] = None
    if optimum:
        # Along the pseudo-inverse reference's path (the task every run is judged on) when there
        # is one, else along the run's own path.
        on_reference = ref is not None and ref.method == "pseudo_inverse"
        best, why = whole_task if whole_task is not None and on_reference else \
            whole_task_optimum(ref if ref is not None and on_reference else data, model, win)
        v["whole_task_optimum_lpm"] = best
        if why:
            notes.append(why)
        elif on_reference and ref is not None:
            ref_demand, _ = _avg_peak(ref.t_flow, ref.demand_after, win.mask(ref.t_flow))
            v["whole_task_share_pct"] = m.share_of_reduction(
                ref_demand, v["avg_demand_flow_lpm"], best)
        else:
            notes.append("whole-task optimum along this run's own path (no pseudo_inverse "
                         "reference given)")

    return Analysis(bag=data.path, name=data.name, method=data.method, window=win,
                    values=v, reference=ref.name if ref is not None else None,
                    run_info=data.run_info, notes=tuple(notes))


DEFAULT_VELOCITY_FILTER = 0.05  # [s] mean filter for Figure 14's directions (run_info may say)


def _run_number(run: RunData, key: str, default: float) -> float:
    try:
        value = float(run.run_info.get(key, default))
    except (TypeError, ValueError):
        return default
    return value if math.isfinite(value) and value >= 0 else default


def _default_window(run: RunData) -> Window:
    w = run.run_info.get("window")
    if isinstance(w, (list, tuple)) and len(w) == 2:
        try:
            return Window.parse((float(w[0]), float(w[1])))
        except (TypeError, ValueError, BagError):
            return Window()
    if isinstance(w, str):
        return Window.parse(w)
    return Window()


def analyse_many(paths: list[str | os.PathLike[str]], *, reference: str | os.PathLike[str]
                 | None = None, window: str | Window | None = None,
                 model: ArmModel | None = None, lower_bound: bool = True,
                 optimum: bool = False, progress: ProgressFn | None = None) -> list[Analysis]:
    """Analyse several runs against one reference, loading the reference and the model once."""
    model = model or ArmModel.from_config()
    ref = load_run(reference, model, progress=progress) if reference is not None else None
    whole_task = None  # along the reference's path: solved once for every run
    if optimum and ref is not None and ref.method == "pseudo_inverse":
        win = Window.parse(window) if window is not None else _default_window(ref)
        whole_task = whole_task_optimum(ref, model, win)
    out = []
    for p in paths:
        same = ref is not None and Path(p).resolve() == Path(ref.path).resolve()
        out.append(analyse(ref if same and ref is not None else p, ref, window, model=model,
                           lower_bound=lower_bound, optimum=optimum, whole_task=whole_task,
                           progress=progress))
    return out
